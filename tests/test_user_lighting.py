"""A user shader's own dynamic layer (user_lighting, workbench/core/user_shaders.py) and helper
names shared by two user files of one scene.

- the example toon.cl (a checker lit by banded diffuse) against its NumPy reference on random
  points, through the one-sample (material_static + material_lighting) and the 8-lane forms
  (lighting_x8 + mt_user_lighting_x8), lanes mixed with a built-in and a user shader without a
  lighting (those keep the shared lighting); tolerance 1e-6 (the same bits expected);
- pass "shade" lights the toon ball's samples with it, amortized's relit and native forms light
  their buffers with it (their output is near the toon ground truth, far from the same static
  layer under the shared lighting); --debug names the material whose lighting makes NaN;
- a user_lighting with a wrong signature: one line naming file:line, exit 2, nothing written;
- two user files that both define `float hash(float3 p)` build, each material's samples come from
  its own helper, and a build error in the second names that file and line."""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
import sys

import numpy as np
import pyopencl as cl
import pytest
from reference import materials as ref
from reference.toon import TOON_PARAMS, toon_lighting, toon_static
from test_bad_input import check_one_line

from conftest import REPO
from workbench.cli import main
from workbench.core import user_shaders
from workbench.core.errors import WorkbenchError
from workbench.core.materials import material_defines
from workbench.core.scene import Scene
from workbench.gpu.context import default_device, devices, exactness_options

EXAMPLES = REPO / "examples" / "scenes"
SHADERS = REPO / "shaders"
TINY = ["--size", "32x24", "--frames", "2", "--gt-samples", "4", "--quiet"]
EYE, LIGHT, LIGHT_COLOR, AMBIENT = (0.5, -1.0, 12.0), (-3.0, 4.0, 6.0), (1.0, 0.9, 0.8), 0.25
TOL = 1e-6
F = np.float32


@pytest.fixture(autouse=True)
def own_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path / "cache"))


@pytest.fixture
def copy(tmp_path):
    dst = tmp_path / "scenes"
    shutil.copytree(EXAMPLES, dst)
    return dst


# {{{ the toon shader against its NumPy reference

HARNESS = r"""
#include "materials.cl"
__kernel void eval_one(__global const float* P, __global const float* N, __global const int* kind,
                       __global const int* obj, __global const float* prm, __global const float* sc,
                       __global float* out)
{
    int i = get_global_id(0);
    float3 p = (float3)(P[3 * i], P[3 * i + 1], P[3 * i + 2]), n = (float3)(N[3 * i], N[3 * i + 1], N[3 * i + 2]);
    Material m;
    material_static(kind[i], p, n, prm + 8 * obj[i], &m);
    float3 c = material_lighting(kind[i], m, m.normal, p, (float3)(sc[0], sc[1], sc[2]), (float3)(sc[3], sc[4], sc[5]),
                                 (float3)(sc[6], sc[7], sc[8]), sc[9], prm + 8 * obj[i]);
    __global float* o = out + 7 * i;
    o[0] = m.albedo.x; o[1] = m.albedo.y; o[2] = m.albedo.z; o[3] = m.ks;
    o[4] = c.x; o[5] = c.y; o[6] = c.z;
}
__kernel void eval_x8(__global const float* P, __global const float* N, __global const int* kind,
                      __global const int* obj, __global const float* prm, __global const float* sc,
                      __global float* out)
{
    int i0 = 8 * get_global_id(0);
    float8 px, py, pz, nx, ny, nz;
    int8 k, off;
    for (int l = 0; l < 8; ++l) {
        int i = i0 + l;
        px[l] = P[3 * i]; py[l] = P[3 * i + 1]; pz[l] = P[3 * i + 2];
        nx[l] = N[3 * i]; ny[l] = N[3 * i + 1]; nz[l] = N[3 * i + 2];
        k[l] = kind[i]; off[l] = 8 * obj[i];
    }
    Material_x8 m;
    material_static_x8(k, px, py, pz, nx, ny, nz, prm, off, &m);
    float3 eye = (float3)(sc[0], sc[1], sc[2]), lp = (float3)(sc[3], sc[4], sc[5]), lc = (float3)(sc[6], sc[7], sc[8]);
    float8 r, g, b;
    lighting_x8(&m, m.nx, m.ny, m.nz, px, py, pz, eye, lp, lc, sc[9], &r, &g, &b);
    mt_user_lighting_x8(k, &m, m.nx, m.ny, m.nz, px, py, pz, eye, lp, lc, sc[9], prm, off, 0xFFu, &r, &g, &b);
    for (int l = 0; l < 8; ++l) {
        __global float* o = out + 7 * (i0 + l);
        o[0] = m.ar[l]; o[1] = m.ag[l]; o[2] = m.ab[l]; o[3] = m.ks[l];
        o[4] = r[l]; o[5] = g[l]; o[6] = b[l];
    }
}
"""

@pytest.fixture(scope="module")
def toon_program(tmp_path_factory):
    """The harness built with the toon and stripes shaders (kinds 16 and 17) as a scene builds them."""
    import os

    os.environ["WORKBENCH_CACHE"] = str(tmp_path_factory.mktemp("cache"))
    shaders = [user_shaders.load(f, EXAMPLES, "t.toml", "m") for f in ("toon.cl", "stripes.cl")]
    assert shaders[0].lighting and not shaders[1].lighting
    ctx = cl.Context([default_device(devices()).device])  # the device the tests run on
    opts = [f"-D{k}={v}" for k, v in {**material_defines(), **user_shaders.define(shaders)}.items()]
    prg = cl.Program(ctx, HARNESS).build(options=["-I", str(SHADERS), *opts, *exactness_options(ctx.devices[0])])
    return ctx, prg


def _evaluate(toon_program, kernel, p, n, kind, obj, prm):
    ctx, prg = toon_program
    q = cl.CommandQueue(ctx)
    mf = cl.mem_flags

    def buf(a):
        return cl.Buffer(ctx, mf.READ_ONLY | mf.COPY_HOST_PTR, hostbuf=np.ascontiguousarray(a))

    out = np.empty((len(p), 7), F)
    d_out = cl.Buffer(ctx, mf.WRITE_ONLY, out.nbytes)
    sc = np.array([*EYE, *LIGHT, *LIGHT_COLOR, AMBIENT], F)
    per = 8 if kernel == "eval_x8" else 1
    cl.Kernel(prg, kernel)(q, (len(p) // per,), (8,), buf(p.astype(F)), buf(n.astype(F)), buf(kind.astype(np.int32)),
                         buf(obj.astype(np.int32)), buf(np.asarray(prm, F).reshape(-1)), buf(sc), d_out)
    cl.enqueue_copy(q, out, d_out)
    return out


@pytest.mark.parametrize("kernel", ["eval_one", "eval_x8"])
def test_toon_kernel_matches_numpy_reference(toon_program, kernel):
    rng = np.random.default_rng(21)
    count = 4096
    p = rng.uniform(-3, 3, (count, 3)).astype(F)
    n = rng.normal(size=(count, 3))
    n = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(F)
    # objects: 0 toon (defaults), 1 toon (random bands and edge), 2 brick, 3 stripes (the shared lighting)
    prm = np.zeros((4, 8), F)
    prm[0, :4] = TOON_PARAMS
    prm[1, :4] = [2.5, 5.0, 0.8, 0.9]
    prm[2] = [10, 0.5, 0.08, 0.3, 1, 0, 1, 0.25]
    prm[3, :6] = [8.0, 0.5, 0.3, 1.0, 0.5, 0.4]
    obj = rng.integers(0, 4, count)
    kind = np.array([16, 16, 0, 17])[obj]
    got = _evaluate(toon_program, kernel, p, n, kind, obj, prm)
    for o in (0, 1):
        sel = obj == o
        m = toon_static(p[sel], prm[o])
        np.testing.assert_allclose(got[sel, :3], m["albedo"], atol=TOL, rtol=0)
        np.testing.assert_allclose(got[sel, 3], m["ks"], atol=TOL, rtol=0)
        want = toon_lighting(m, n[sel], p[sel], EYE, LIGHT, LIGHT_COLOR, AMBIENT, prm[o])
        np.testing.assert_allclose(got[sel, 4:], want, atol=TOL, rtol=0)
        assert len(np.unique(np.round(want[:, 0] / np.maximum(m["albedo"][:, 0], 1e-6), 3))) > 3  # banded
    # The brick lanes keep the shared lighting (stripes' lanes: the agreement test below).
    sel = obj == 2
    m = ref.material("brick", p[sel], n[sel], prm[2])
    want = ref.lighting(m, m["normal"], p[sel], EYE, LIGHT, LIGHT_COLOR, AMBIENT)
    np.testing.assert_allclose(got[sel, 4:], want, atol=TOL, rtol=0)


def test_one_sample_and_eight_lane_forms_agree(toon_program):
    rng = np.random.default_rng(5)
    p = rng.uniform(-2, 2, (512, 3)).astype(F)
    n = rng.normal(size=(512, 3))
    n = (n / np.linalg.norm(n, axis=1, keepdims=True)).astype(F)
    obj = rng.integers(0, 2, 512)
    kind = np.array([16, 17])[obj]
    prm = np.zeros((2, 8), F)
    prm[0, :4] = TOON_PARAMS
    prm[1, :6] = [8.0, 0.5, 0.3, 1.0, 0.5, 0.4]
    a = _evaluate(toon_program, "eval_one", p, n, kind, obj, prm)
    b = _evaluate(toon_program, "eval_x8", p, n, kind, obj, prm)
    np.testing.assert_array_equal(a, b)


def test_header_without_a_user_lighting_has_none(tmp_path):
    s = user_shaders.load("stripes.cl", EXAMPLES, "t.toml", "m")
    text = user_shaders.header_source([s], "h.cl")
    assert "MT_USER_LIGHTING" not in text and "user_lighting" not in text
    assert "#define stripes_height stripes_height__user0" in text


# }}}

# {{{ the passes: shade, ground truth, amortized relit and native


def test_shade_pass_lights_the_ball_with_its_own_lighting():
    """The ball's samples (pass "shade" at pixel centers, frame 0) against the toon reference at
    their points (the ball has no transform: object = world, its front faces the camera)."""
    from workbench.engine.render import Renderer

    scene = Scene.load(EXAMPLES / "toon.toml")
    r = Renderer(scene, 64, 48)
    surf, col = r.sample(0, r.pixel_centers())
    p, n_obj, c = surf.p_obj.get(), surf.n_obj.get()[:, :3], col.get()[:, :3]
    ball = p[:, 3] == 0
    assert ball.sum() > 300 and (p[:, 3] == 1).sum() > 300
    pw = p[ball, :3]
    nw = (n_obj[ball] / np.linalg.norm(n_obj[ball], axis=1, keepdims=True)).astype(F)
    prm = scene.objects[0].params
    m = toon_static(pw, prm)
    lp, lc = scene.light_at(0)
    want = toon_lighting(m, nw, pw, scene.view(0)[1], lp, lc, scene.ambient, prm)
    close = np.abs(c[ball] - want).max(axis=1) <= 1e-5
    assert close.mean() > 0.98, close.mean()  # (a band edge may flip on the normal's last bits)


def _shared_copy(copy):
    """The toon scene with toon.cl's user_lighting removed: the same static layer, shared lighting."""
    cl_file = copy / "toon.cl"
    src = cl_file.read_text()
    cut = src.index("// The dynamic layer:")
    (copy / "toon_shared.cl").write_text(src[:cut])
    (copy / "toon_shared.toml").write_text((copy / "toon.toml").read_text().replace('"toon.cl"', '"toon_shared.cl"'))
    return copy / "toon_shared.toml"


@pytest.mark.parametrize("shading", ["relight", "native"])
def test_ground_truth_and_relit_amortized_use_the_user_lighting(copy, shading):
    """On the toon scene (the light orbits: amortized relights) the ground truth and amortized
    (relit / native) are finite, and gather's relit reconstruction f~/w on the ball (each buffer's
    static layer lit at frame t) is the toon colour at the pixel centers, not the shared lighting's
    of the same static layer."""
    from workbench.engine.groundtruth import GroundTruth
    from workbench.engine.methods import make_method
    from workbench.engine.render import Renderer

    w, h, t_last = 48, 36, 3
    toml = copy / "toon.toml"  # large checks: the reconstruction's blur leaves the colours alone
    toml.write_text(toml.read_text().replace("scale = 3.0, bands = 3", "scale = 0.1, bands = 3"))
    scene = Scene.load(toml)
    assert scene.dynamic_shading
    r = Renderer(scene, w, h)
    m = make_method("amortized", r, {"shading": shading}, seed=1)
    assert m.relight and m.native == (shading == "native")
    for t in range(t_last + 1):
        img = m.render(t).color
    gt = GroundTruth(r, samples=4, seed=1).render(t_last)
    assert np.isfinite(gt).all() and np.isfinite(img).all()
    f = m.f_tilde.get()
    surf, toon = r.sample(t_last, r.pixel_centers())
    shared = Renderer(Scene.load(_shared_copy(copy)), w, h).sample(t_last, r.pixel_centers())[1].get()[:, :3]
    ball = (surf.p_obj.get()[:, 3] == 0) & (f[:, 3] > 0)
    assert ball.sum() > 200
    recon = f[ball, :3] / f[ball, 3:]
    d_toon = np.abs(recon - toon.get()[ball, :3]).max(axis=1)
    d_shared = np.abs(recon - shared[ball]).max(axis=1)
    assert np.median(d_toon) < 0.02 and np.median(d_shared) > 0.05, (np.median(d_toon), np.median(d_shared))


def test_debug_names_the_material_whose_lighting_makes_nan(copy, capfd, monkeypatch):
    from workbench.gpu import guard

    monkeypatch.setattr(guard, "ACTIVE", guard.ACTIVE)
    cl_file = copy / "toon.cl"
    src = cl_file.read_text()
    assert "    float s = (ndl > 0.0f" in src
    cl_file.write_text(src.replace("    float s = (ndl > 0.0f", "    d = d / (ndl - ndl);\n    float s = (ndl > 0.0f"))
    out = copy / "out"
    assert main(["run", str(copy / "toon.toml"), "--debug", *TINY, "--out", str(out)]) == 3
    text = capfd.readouterr().err
    err = [ln for ln in text.splitlines() if ln.startswith("workbench:")]
    assert len(err) == 1 and "Traceback" not in text, text
    assert "pass 'shade'" in err[0] and "object 'ball', material 'toon.cl' (user shader " in err[0], err[0]
    assert not out.exists()


PRM_ARG = "                     __global const float* prm)\n{"


@pytest.mark.parametrize("old, new", [
    ("float ambient,", "float3 ambient,"),
    (PRM_ARG, PRM_ARG.replace("__global const float* prm", "int prm")),
    ("float3 user_lighting(Material m,", "float user_lighting(Material m,"),
    (PRM_ARG, PRM_ARG.replace("prm)", "prm, int x)")),
])
def test_user_lighting_with_a_wrong_signature_is_one_line(copy, capfd, old, new):
    cl_file = copy / "toon.cl"
    src = cl_file.read_text()
    assert old in src
    cl_file.write_text(src.replace(old, new))
    line_no = next(i for i, ln in enumerate(cl_file.read_text().splitlines(), 1) if "user_lighting(" in ln
                   and not ln.lstrip().startswith("//"))
    out = copy / "out"
    assert main(["run", str(copy / "toon.toml"), *TINY, "--out", str(out)]) == 2
    check_one_line(capfd.readouterr().err, [f"toon.cl:{line_no}: ", "'user_lighting' must be 'float3 user_lighting("])
    assert not out.exists()


# }}}

def test_readme_toon_command_runs_from_a_copy(tmp_path):
    """examples/README.md's `run toon` block, as written, in a copy of examples/ outside the repository."""
    text = (REPO / "examples" / "README.md").read_text()
    lines = [ln.strip() for b in re.findall(r"<!-- run toon -->\s*```sh\n(.*?)```", text, re.S)
             for ln in b.splitlines() if ln.strip()]
    assert lines and all(ln.startswith("workbench run scenes/toon.toml") for ln in lines)
    study = tmp_path / "study"
    shutil.copytree(REPO / "examples", study, ignore=shutil.ignore_patterns("out", "__pycache__", ".pytest_cache"))
    for line in lines:
        p = subprocess.run([sys.executable, "-m", "workbench.cli", *shlex.split(line)[1:]], cwd=study,
                           capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, f"{line}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    summary = json.loads((study / "out" / "toon" / "summary.json").read_text())
    assert summary["scene"] == "example_toon" and list(summary["methods"]) == ["noaa", "ss4", "amortized"]
    assert all(np.isfinite(v["psnr_mean"]) and 5 < v["psnr_mean"] < 80 for v in summary["methods"].values())


def test_parse_source_finds_top_level_functions_and_macros():
    src = """// float fake(float x) { } and user_lighting( in a comment
#define K 2.0f
#define twice(x) \\
    ((x) * K)
#define body(x) { return x; }
typedef struct { float a; } Cell;
static const char* s = "float nope(int y) {";
float hash(float3 p) { if (p.x > 0.0f) { return 1.0f; } return twice(p.y); }
inline float3 tint(float3 c,
                   float k)
{
    return c * k;
}
void user_material(float3 p, float3 n, __global const float* prm, Material* m) { m->albedo = tint(p, hash(p)); }
"""
    assert user_shaders.parse_source(src, "f.cl") == (("hash", "tint"), ("K", "twice", "body"), False)
    with pytest.raises(WorkbenchError, match=r"^f\.cl:2: declares 'user_lighting' but does not define it"):
        user_shaders.parse_source("// a prototype only\nfloat3 user_lighting(Material m);\n", "f.cl")


# {{{ two user files with helpers of the same name

HASH_A = """// a.cl: albedo from its own hash()
// @param level 0.2 [0, 1] grey level
#define GAIN 1.0f
float hash(float3 p) { return 0.25f; }
void user_material(float3 p, float3 n, __global const float* prm, Material* m)
{
    m->albedo = (float3)(hash(p) * GAIN, PRM_level, 0.0f); m->normal = n; m->ks = 0.0f;
}
"""
HASH_B = """// b.cl: the same helper names, other values
#define GAIN 2.0f
float hash(float3 p) { return 0.375f; }
float level(void) { return 0.5f; }
void user_material(float3 p, float3 n, __global const float* prm, Material* m)
{
    m->albedo = (float3)(hash(p) * GAIN, level(), 1.0f); m->normal = n; m->ks = 0.0f;
}
"""


def _two_files_scene(folder) -> Scene:
    (folder / "a.cl").write_text(HASH_A)
    (folder / "b.cl").write_text(HASH_B)
    data = {"camera": {"eye": [0, 0, 6], "target": [0, 0, 0]},
            "objects": [{"name": "left", "mesh": "plane", "size": [4, 6], "material": "a.cl", "translate": [-2, 0, 0]},
                        {"name": "right", "mesh": "plane", "size": [4, 6], "material": "b.cl", "translate": [2, 0, 0]}],
            "lights": [{"position": [0, 0, 6]}]}
    (folder / "two.toml").write_text(
        '[camera]\neye = [0, 0, 6]\ntarget = [0, 0, 0]\n\n'
        '[[objects]]\nname = "left"\nmesh = "plane"\nsize = [4, 6]\nmaterial = "a.cl"\ntranslate = [-2, 0, 0]\n\n'
        '[[objects]]\nname = "right"\nmesh = "plane"\nsize = [4, 6]\nmaterial = "b.cl"\ntranslate = [2, 0, 0]\n\n'
        '[[lights]]\nposition = [0, 0, 6]\n')
    return Scene.from_dict(data, file="two.toml", base=folder)


def test_two_user_files_with_the_same_helper_names(tmp_path):
    """Each material's samples come from its own hash(), GAIN and (b) level(); a's PRM_level
    and b's level() do not meet."""
    from workbench.engine.render import Renderer

    scene = _two_files_scene(tmp_path)
    assert scene.user_shaders[0].helpers == ("hash",) and scene.user_shaders[1].helpers == ("hash", "level")
    r = Renderer(scene, 32, 24)
    surf, _ = r.sample(0, r.pixel_centers())
    st = r.gpu.empty((2 * surf.n, 4), np.float32)
    r.shade(0, surf, static=st)
    albedo, obj = st.get()[0::2, :3], surf.p_obj.get()[:, 3]
    a, b = albedo[obj == 0], albedo[obj == 1]
    assert len(a) > 50 and len(b) > 50
    np.testing.assert_array_equal(a, np.tile(np.array([0.25, 0.2, 0.0], F), (len(a), 1)))
    np.testing.assert_array_equal(b, np.tile(np.array([0.75, 0.5, 1.0], F), (len(b), 1)))


def test_build_error_in_the_second_file_names_it(tmp_path, capfd):
    _two_files_scene(tmp_path)
    (tmp_path / "b.cl").write_text(HASH_B.replace("return 0.375f;", "return 0.375f + undefined_thing;"))
    line_no = next(i for i, ln in enumerate(HASH_B.splitlines(), 1) if "return 0.375f;" in ln)
    out = tmp_path / "out"
    assert main(["run", str(tmp_path / "two.toml"), *TINY, "--out", str(out)]) == 2
    check_one_line(capfd.readouterr().err, [f"b.cl: line {line_no}:", "undefined_thing", "full build log: "])
    assert not out.exists()

# }}}
