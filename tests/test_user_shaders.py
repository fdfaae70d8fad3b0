"""User shaders (workbench/core/user_shaders.py): the example scene with its user shader runs from a copy
of examples/ outside the repository, as examples/README.md section 4 says; every method and the
ground truth run it; a shader that does not build and a scene whose parameters do not fit the
shader's declarations are one line each, exit 2, nothing written; the built-in materials' output
is the same bits whether or not a user shader is in the build; the source is in the scene digest."""

from __future__ import annotations

import json
import re
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_bad_input import check_one_line

from conftest import REPO, run_on_xvfb
from workbench.cli import main
from workbench.core.errors import WorkbenchError
from workbench.core.scene import Scene

EXAMPLES = REPO / "examples"
WORKBENCH = [sys.executable, "-m", "workbench.cli"]
TINY = ["--size", "32x24", "--frames", "1", "--gt-samples", "4", "--quiet"]


@pytest.fixture(autouse=True)
def own_cache(tmp_path, monkeypatch):
    """Generated headers, build logs and ground truth in this test's folder."""
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path / "cache"))


@pytest.fixture
def copy(tmp_path) -> Path:
    dst = tmp_path / "study"
    shutil.copytree(EXAMPLES, dst, ignore=shutil.ignore_patterns("out", "__pycache__", ".pytest_cache"))
    assert REPO not in dst.resolve().parents
    return dst


def shader_commands() -> list[str]:
    text = (EXAMPLES / "README.md").read_text()
    blocks = re.findall(r"<!-- run shader -->\s*```sh\n(.*?)```", text, re.S)
    return [ln.strip() for b in blocks for ln in b.splitlines() if ln.strip()]


def test_readme_section_runs_the_example_shader_from_a_copy(copy):
    lines = shader_commands()
    assert lines and all(line.startswith("workbench run scenes/stripes.toml") for line in lines)
    for line in lines:
        p = subprocess.run(WORKBENCH + shlex.split(line)[1:], cwd=copy, capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, f"{line}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
    summary = json.loads((copy / "out" / "stripes" / "summary.json").read_text())
    assert summary["scene"] == "example_stripes" and summary["size"] == [32, 24]
    assert list(summary["methods"]) == ["noaa", "ss4", "taa", "amortized"]
    psnr = {m: v["psnr_mean"] for m, v in summary["methods"].items()}
    assert all(np.isfinite(v) and 5 < v < 80 for v in psnr.values()), psnr
    assert psnr["ss4"] > psnr["noaa"]  # the shader's stripes alias: supersampling helps


def test_every_method_and_the_ground_truth_run_the_user_shader():
    from workbench import api
    s = api.from_scene(EXAMPLES / "scenes" / "stripes.toml", size=(32, 24), frames=2, gt_samples=4)
    keys = ["noaa", "jittered", "amortized", "taa", "ss2"]
    res = api.run(s, keys)
    for k in keys:
        img = res.image(k)
        assert img.shape == (24, 32, 3) and np.isfinite(img).all()
        assert 5 < res.psnr(k) < 80, (k, res.psnr(k))
        # Not the magenta of an unknown material: the stripes' blue paint and pale primer are there.
        assert img[..., 2].max() > img[..., 1].max() * 0.9 and img[..., 1].mean() > 0.1


def test_the_user_shader_is_what_renders():
    """Its parameters reach the kernel: another stripe width gives another image; the built-in
    magenta (unknown kind) is nowhere."""
    from workbench.engine.render import Renderer

    def image(width: float) -> np.ndarray:
        data = {"camera": {"eye": [0, 0, 6], "target": [0, 0, 0]},
                "objects": [{"mesh": "plane", "size": [16, 12], "material": "stripes.cl",
                             "params": {"width": width, "scale": 3.0}}]}
        r = Renderer(Scene.from_dict(data, file="s.toml", base=EXAMPLES / "scenes"), 32, 24)
        _, col = r.sample(0, r.pixel_centers())
        return col.get()[:, :3]

    a, b = image(0.5), image(0.2)
    assert not np.array_equal(a, b)
    magenta = (a[:, 0] > 0.9) & (a[:, 1] < 0.05) & (a[:, 2] > 0.9)
    assert not magenta.any()


def _syntax_error(copy: Path) -> Path:
    src = (copy / "scenes" / "stripes.cl").read_text()
    assert "float r = nz_rsqrt(" in src
    (copy / "scenes" / "stripes.cl").write_text(src.replace("float r = nz_rsqrt(", "float r = nz_rsqrt_typo("))
    return copy / "scenes" / "stripes.toml"


def test_shader_that_does_not_build_is_one_line(copy, capfd, tmp_path):
    scene = _syntax_error(copy)
    line_no = next(i for i, ln in enumerate((copy / "scenes" / "stripes.cl").read_text().splitlines(), 1)
                   if "nz_rsqrt_typo" in ln)
    out = tmp_path / "out"
    assert main(["run", str(scene), *TINY, "--out", str(out)]) == 2
    line = check_one_line(capfd.readouterr().err,
                          [f"stripes.cl: line {line_no}:", "nz_rsqrt_typo", "full build log: "])
    log = Path(line.rsplit("full build log: ", 1)[1].rstrip(")"))
    assert log.is_file() and "nz_rsqrt_typo" in log.read_text()
    assert tmp_path / "cache" in log.parents  # the cache folder, not the user's
    assert not out.exists()


def test_shader_that_does_not_build_from_the_command_line(copy):
    """The same in a process of its own: nothing else on stderr (not the compiler's "1 error generated.")."""
    _syntax_error(copy)
    p = subprocess.run(WORKBENCH + ["run", "scenes/stripes.toml", *TINY, "--out", "out/bad"], cwd=copy,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 2
    line = check_one_line(p.stderr, ["scenes/stripes.cl: line ", "error: ", "full build log: "])
    assert "Traceback" not in p.stdout + p.stderr and line.count("\n") == 0
    assert not (copy / "out").exists()


@pytest.mark.parametrize("params, field, words", [
    ("{ tlit = 0.4 }", "'objects[0].params.tlit'", ["unknown parameter of 'stripes.cl'", "tilt"]),
    ("{ tilt = 40 }", "'objects[0].params.tilt'", ["must lie in [-4, 4]", "stripes.cl", "got 40"]),
    ("{ scale = 0.01 }", "'objects[0].params.scale'", ["must lie in [0.1, 100]", "got 0.01"]),
    ("{ tilt = nan }", "'objects[0].params.tilt'", ["finite"]),
    ("{ tilt = inf }", "'objects[0].params.tilt'", ["finite"]),
    ("{ tilt = \"x\" }", "'objects[0].params.tilt'", ["number"]),
])
def test_bad_parameter_is_one_line(copy, capfd, tmp_path, params, field, words):
    scene = copy / "scenes" / "stripes.toml"
    text = scene.read_text()
    scene.write_text(re.sub(r"params = \{[^}]*\}", f"params = {params}", text))
    out = tmp_path / "out"
    assert main(["run", str(scene), *TINY, "--out", str(out)]) == 2
    check_one_line(capfd.readouterr().err, ["stripes.toml", field, *words])
    assert not out.exists()


@pytest.mark.parametrize("decl, words", [
    ("// @param scale 200 [0.1, 100]", ["default 200 of 'scale' is outside [0.1, 100]"]),
    ("// @param scale 8", ["expected '// @param NAME DEFAULT [LO, HI]'"]),
    ("// @param scale 8 [0, 1e30]", ["within ±1e+06"]),
    ("// @param 2x 8 [0, 10]", ["not an identifier"]),
    ("// @param scale 8 [0.1, 100]\n// @param scale 8 [0.1, 100]", ["declared twice"]),
    ("// @shininess -3", ["shininess"]),
    ("// @colour red", ["unknown declaration '@colour'"]),
    ("\n".join(f"// @param p{i} 0 [0, 1]" for i in range(9)), ["at most 8 parameters"]),
])
def test_bad_declaration_names_the_shader_and_line(copy, capfd, decl, words):
    cl = copy / "scenes" / "stripes.cl"
    src = cl.read_text()
    src = re.sub(r"^// @param scale .*$", decl.replace("\\", "\\\\"), src, count=1, flags=re.M)
    cl.write_text(src)
    assert main(["run", str(copy / "scenes" / "stripes.toml"), *TINY, "--out", str(copy / "out")]) == 2
    line = check_one_line(capfd.readouterr().err, ["stripes.cl:", *words])
    assert re.search(r"stripes\.cl:\d+: ", line), line
    assert not (copy / "out").exists()


def test_missing_shader_and_missing_function(copy, capfd):
    scene = copy / "scenes" / "stripes.toml"
    scene.write_text(scene.read_text().replace('"stripes.cl"', '"nowhere.cl"'))
    assert main(["run", str(scene), *TINY, "--out", str(copy / "out")]) == 2
    check_one_line(capfd.readouterr().err, ["stripes.toml", "'objects[0].material'", "'nowhere.cl' not found"])
    scene.write_text(scene.read_text().replace('"nowhere.cl"', '"stripes.cl"'))
    cl = copy / "scenes" / "stripes.cl"
    cl.write_text(cl.read_text().replace("void user_material(", "void my_material("))
    assert main(["run", str(scene), *TINY, "--out", str(copy / "out")]) == 2
    check_one_line(capfd.readouterr().err, ["stripes.cl", "defines no 'void user_material("])


def test_source_is_in_the_scene_digest_and_the_ground_truth_key(copy):
    from workbench.engine.groundtruth import scene_digest

    scene_file = copy / "scenes" / "stripes.toml"
    a = Scene.load(scene_file)
    cl = copy / "scenes" / "stripes.cl"
    cl.write_text(cl.read_text().replace("(0.10f, 0.32f, 0.70f)", "(0.70f, 0.32f, 0.10f)"))
    b = Scene.load(scene_file)
    assert a.digest() != b.digest() and scene_digest(a) != scene_digest(b)
    assert a.user_shaders[0].source != b.user_shaders[0].source
    assert Scene.load(scene_file).digest() == b.digest()  # stable


def _mixed_scene(with_user: bool) -> Scene:
    """The brick wall, and (with_user) a user-shaded panel in front of its left part."""
    objects = [{"name": "wall", "mesh": "plane", "size": [8, 6], "material": "brick", "params": {"scale": 4.0}},
               {"name": "sphere", "mesh": "sphere", "radius": 0.8, "material": "voronoi", "translate": [1.5, 0, 1]}]
    if with_user:
        objects.append({"name": "panel", "mesh": "plane", "size": [2.0, 2.5], "material": "stripes.cl",
                        "translate": [-1.6, 0.3, 0.5]})
    data = {"camera": {"eye": [0, 0, 6], "target": [0, 0, 0]}, "objects": objects,
            "lights": [{"position": [2, 3, 6]}]}
    return Scene.from_dict(data, file="mixed.toml", base=EXAMPLES / "scenes")


def test_built_in_materials_are_the_same_bits_beside_a_user_shader():
    """A program built with a user shader shades the built-in materials' samples exactly as the
    program built without one: also in 8-lane groups that mix them with the user's lanes."""
    from workbench.engine.render import Renderer

    plain, mixed = Renderer(_mixed_scene(False), 48, 36), Renderer(_mixed_scene(True), 48, 36)
    assert "USER_MATERIALS_H" not in plain.defines and "USER_MATERIALS_H" in mixed.defines
    px = plain.pixel_centers()
    sp, cp = plain.sample(0, px)
    sm, cm = mixed.sample(0, px)
    obj_p, obj_m = sp.p_obj.get()[:, 3], sm.p_obj.get()[:, 3]
    same = obj_m == obj_p  # not behind the panel
    user = obj_m == 2
    assert user.sum() > 50 and same.sum() > 500 and {0, 1} <= set(obj_m[same].astype(int))
    mixed_groups = [g for g in range(len(obj_m) // 8)
                    if user[8 * g: 8 * g + 8].any() and not user[8 * g: 8 * g + 8].all()]
    assert mixed_groups  # lanes of both kinds in one 8-lane evaluation
    np.testing.assert_array_equal(cm.get()[same], cp.get()[same])
    # The relit modes' static layer (STATIC_OUT) too.
    n = sp.n
    st_p, st_m = plain.gpu.empty((2 * n, 4), np.float32), mixed.gpu.empty((2 * n, 4), np.float32)
    plain.shade(0, sp, static=st_p)
    mixed.shade(0, sm, static=st_m)
    both = np.repeat(same, 2)
    np.testing.assert_array_equal(st_m.get()[both], st_p.get()[both])
    assert mixed.d_shininess.get()[2] == 40.0  # stripes.cl's @shininess, for the relit modes


def test_dict_scene_resolves_against_the_working_folder(copy, monkeypatch):
    monkeypatch.chdir(copy / "scenes")
    data = {"camera": {"eye": [0, 0, 6], "target": [0, 0, 0]},
            "objects": [{"mesh": "plane", "size": [4, 3], "material": "stripes.cl"}]}
    s = Scene.from_dict(data)
    assert s.objects[0].info.id == 16 and s.objects[0].info.shininess == 40.0
    assert list(s.objects[0].params[:6]) == pytest.approx([8.0, 0.5, 0.3, 1.0, 0.5, 0.4])
    monkeypatch.chdir(copy)
    with pytest.raises(WorkbenchError, match="'stripes.cl' not found"):
        Scene.from_dict(data)


def test_debug_names_the_user_shader_that_makes_nan(copy, capfd, monkeypatch):
    """--debug (the kernel guard) stops at the shade pass and names the object and its user shader."""
    from workbench.gpu import guard

    monkeypatch.setattr(guard, "ACTIVE", guard.ACTIVE)  # --debug turns it on for the process: restored after
    cl = copy / "scenes" / "stripes.cl"
    src = cl.read_text()
    assert "    m->ks = PRM_ks" in src
    cl.write_text(src.replace("    m->ks = PRM_ks", "    m->albedo.y = (p.x - p.x) / (p.x - p.x);\n    m->ks = PRM_ks"))
    out = copy / "out"
    assert main(["run", str(copy / "scenes" / "stripes.toml"), "--debug", *TINY, "--out", str(out)]) == 3
    text = capfd.readouterr().err
    assert "Traceback" not in text
    err = [ln for ln in text.splitlines() if ln.startswith("workbench:")]  # PoCL's "N warnings generated." aside
    assert len(err) == 1, text
    assert "pass 'shade'" in err[0] and "NaN" in err[0]
    assert "object 'painted_wall', material 'stripes.cl' (user shader " in err[0] and "stripes.cl)" in err[0]
    assert not out.exists()


def test_a_dask_workers_rebuilt_session_has_the_user_shader(copy):
    """What travels to a worker (the scene's data and file) rebuilds the user shader there, and the
    digest check refuses a worker whose shader file differs."""
    from workbench import api
    from workbench.scale.distributed import session_from_spec, session_spec

    spec = session_spec(api.from_scene(copy / "scenes" / "stripes.toml", size=(32, 24), frames=1))
    s = session_from_spec(spec)
    assert s.scene.user_shaders[0].path == (copy / "scenes" / "stripes.cl").resolve()
    assert s.scene.objects[0].info.id == 16
    cl = copy / "scenes" / "stripes.cl"
    cl.write_text(cl.read_text() + "\n// changed on the worker\n")
    with pytest.raises(RuntimeError, match="differs"):
        session_from_spec(spec)


def test_window_shows_the_user_shaders_params(copy, tmp_path):
    """The real window (Xvfb) on the example stripes scene: the panel has a group for the user shader
    with each declared parameter at the scene's value and its declared range."""
    import textwrap

    script = textwrap.dedent(f"""
        import json
        from PySide6 import QtWidgets
        from workbench.engine import session as sessions
        from workbench.gui.window import WorkbenchWindow

        app = QtWidgets.QApplication([])
        s = sessions.load({str(copy / 'scenes' / 'stripes.toml')!r})
        s.size, s.frames, s.gt_samples, s.methods = (32, 24), 2, 4, ["noaa"]
        w = WorkbenchWindow(s)
        w.show()
        app.processEvents()
        labels = {{f"{{t}}|{{n}}": lab.text() for (t, n), lab in w.panel.material_labels.items()}}
        params = {{o.name: [float(v) for v in o.params] for o in s.scene.objects if o.user is not None}}
        decl = {{o.name: [list(r) for r in o.user.ranges] for o in s.scene.objects if o.user is not None}}
        names = {{o.name: [n for n, _ in o.user.params] for o in s.scene.objects if o.user is not None}}
        print(json.dumps({{"labels": labels, "params": params, "ranges": decl, "names": names}}))
        w.close()
    """)
    out = run_on_xvfb(script, tmp_path)
    got = json.loads(out.strip().splitlines()[-1])
    assert got["names"], "the example scene has a user shader"
    for obj, names in got["names"].items():
        title = f"stripes.cl ({obj})"
        for i, name in enumerate(names):
            lo, hi = got["ranges"][obj][i]
            assert got["labels"][f"{title}|{name}"] == f"{got['params'][obj][i]:g}  [{lo:g}, {hi:g}]"
