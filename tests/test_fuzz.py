"""Fuzzed scene and session input (hypothesis): every malformed file or dict gives a WorkbenchError
(exit code 2, one line naming the file and the field, or the syntax error), never another exception,
never NaN out of a kernel, never a hang (hypothesis deadlines).

Valid scenes and sessions are mutated: a field dropped, a value of the wrong type, an out-of-range
or non-finite number, a garbage string, an unknown field, the text truncated or its bytes changed.
Cheapest paths first: loading and per-frame validation (no rendering); then a few loaded scenes
rendered at 6×4 with the kernel guard on; then a few end-to-end `workbench run` calls."""

from __future__ import annotations

import base64
import copy
import json
import math
import os  # noqa: F401  (the slow set's skipif condition reads os.environ)
import struct
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import open3d  # noqa: F401  (its ~1 s import happens here, not inside the first example's deadline)
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import seed as hyp_seed
from hypothesis import strategies as st

from workbench.cli import main
from workbench.core.errors import WorkbenchError
from workbench.core.scene import Scene
from workbench.engine import session as sessions
from workbench.engine.methods import METHODS, Param, make_method, method_class
from workbench.engine.methods.stratified import Stratified
from workbench.engine.render import Renderer
from workbench.gpu import guard

FUZZ = {"derandomize": True, "database": None,
        "suppress_health_check": [HealthCheck.too_slow, HealthCheck.function_scoped_fixture]}

# A scene touching every part of the format: camera motion, primitives, materials and their
# parameters, object motion, a moving light with a switch-on frame, events.
SCENE: dict[str, Any] = {
    "scene": {"name": "fuzz", "background": [0.1, 0.1, 0.2], "ambient": 0.2,
              "events": [{"frame": 2, "kind": "disocclusion"}]},
    "camera": {"eye": [0, 0, 6], "target": [0, 0, 0], "up": [0, 1, 0], "fov_y": 40,
               "motion": {"type": "cut", "at_frame": 2, "eye": [1, 0, 6], "target": [1, 0, 0],
                          "velocity": [0.01, 0, 0]}},
    "objects": [
        {"name": "wall", "mesh": "plane", "size": [16, 12], "material": "brick", "params": {"scale": 6.0, "ks": 0.0}},
        {"name": "box", "mesh": "box", "size": [1, 1.5, 0.5], "material": "wood", "translate": [-1, 0, 1],
         "rotate_deg": [0, 20, 0], "scale": 1.0, "motion": {"type": "translate", "velocity": [0.1, 0, 0]}},
        {"name": "ball", "mesh": "sphere", "radius": 0.5, "resolution": 12, "material": "voronoi",
         "translate": [1, 0.5, 1], "motion": {"type": "keyframes", "keys": [{"frame": 0, "translate": [0, 0, 0]},
                                                                           {"frame": 3, "translate": [0.5, 0, 0]}]}},
        {"name": "pot", "mesh": "lathe", "profile": [[0, 0], [0.3, 0], [0.2, 0.5], [0, 0.5]], "segments": 8,
         "material": "marble_checker", "translate": [0, -1, 1]},
    ],
    "lights": [{"position": [3, 4, 8], "color": [1, 1, 1], "switch_on_frame": 1,
                "motion": {"type": "orbit", "center": [0, 0, 0], "axis": [0, 1, 0], "degrees_per_frame": 5}}],
}
SESSION: dict[str, Any] = {
    "session": {"version": 1, "name": "fuzz", "scene": "scene.toml", "size": [8, 6], "frames": 2, "start": 0,
                "methods": ["noaa", "amortized"], "seed": 0, "quality_every": 1, "quality_start": 0,
                "gt_samples": 2},
    "params": {"amortized": {"tau_b": 0.2, "order": "irregular"}, "jittered": {"alpha": 0.2}},
}


def paths(o: Any, prefix: tuple = ()) -> list[tuple]:
    """Every key/index path into nested dicts and lists."""
    out = []
    if isinstance(o, dict):
        for k, v in o.items():
            out.append(prefix + (k,))
            out += paths(v, prefix + (k,))
    elif isinstance(o, list):
        for i, v in enumerate(o):
            out.append(prefix + (i,))
            out += paths(v, prefix + (i,))
    return out


BAD_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(min_value=-(2 ** 70), max_value=2 ** 70),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0, -1, 1e-300, 1e308, -1e308, 1e30, 10 ** 400]),
    st.text(max_size=12), st.sampled_from(["", "\x00", "plane", "../../etc/passwd", "cut", "brick", "ss99"]),
    st.lists(st.one_of(st.floats(allow_nan=True), st.integers(-10, 10), st.text(max_size=3)), max_size=5),
    st.dictionaries(st.text(max_size=5), st.integers(-3, 3), max_size=3),
)


@st.composite
def mutated(draw, base: dict[str, Any]) -> dict[str, Any]:
    """base with one to three mutations: drop a field, replace a value, or add an unknown field."""
    d = copy.deepcopy(base)
    for _ in range(draw(st.integers(1, 3))):
        ps = paths(d)
        if not ps:
            break
        p = draw(st.sampled_from(ps))
        parent = d
        for k in p[:-1]:
            parent = parent[k]
        op = draw(st.sampled_from(["drop", "replace", "replace", "unknown"]))
        if op == "drop":
            del parent[p[-1]]
        elif op == "replace":
            parent[p[-1]] = draw(BAD_VALUES)
        elif isinstance(parent, dict):
            parent[draw(st.sampled_from(["colour", "speed", "x", "motion2"]))] = draw(BAD_VALUES)
    return d


def check_error(exc: WorkbenchError) -> str:
    msg = str(exc)
    assert "\n" not in msg, msg
    assert "field '" in msg or "not valid " in msg, f"the message names no field: {msg}"
    return msg


def frames_valid(scene: Scene, frames=range(4)) -> None:
    """What a run computes per frame without rendering: views, lights, transforms, frame records."""
    for t in frames:
        scene.frame_record(t, 8, 6)


# {{{ dicts: loading and per-frame validation


@settings(max_examples=300, deadline=timedelta(seconds=10), **FUZZ)
@given(mutated(SCENE))
def test_fuzzed_scene_dicts(data):
    try:
        frames_valid(Scene.from_dict(data))
    except WorkbenchError as exc:
        check_error(exc)


@settings(max_examples=150, deadline=timedelta(seconds=10), **FUZZ)
@given(mutated(SESSION))
def test_fuzzed_session_files(tmp_path_factory, data):
    folder = tmp_path_factory.mktemp("s")
    (folder / "scene.toml").write_text(tomli_w.dumps(SCENE))
    p = folder / "session.json"  # JSON: it holds what TOML cannot (null, huge integers, NaN)
    p.write_text(json.dumps(data))
    try:
        s = sessions.load(p)
    except WorkbenchError as exc:
        assert str(p) in check_error(exc)
        return
    assert s.frames >= 1 and s.size[0] >= 1 and s.methods


# }}}

# {{{ loaded fuzzed scenes render finite


def test_fuzzed_scenes_that_load_render_finite(gpu):
    """A fuzzed scene that passes validation renders 3 frames of noaa and amortized at 6×4 with the
    kernel guard on (no NaN or Inf written by any pass) or fails with a WorkbenchError on a frame.
    A good share of the examples get that far (a fuzz whose every example is refused at loading
    would test no rendering at all)."""
    seen = {"examples": 0, "rendered": 0}

    @settings(max_examples=80, deadline=timedelta(seconds=30), **FUZZ)
    @given(mutated(SCENE))
    def example(data):
        seen["examples"] += 1
        try:
            sc = Scene.from_dict(data)
        except WorkbenchError:
            return
        try:
            with guard.enabled():
                r = Renderer(sc, 6, 4, gpu)
                for key in ("noaa", "amortized"):
                    m = make_method(key, r)
                    for t in range(3):
                        assert np.all(np.isfinite(m.render(t).color))
        except WorkbenchError as exc:
            check_error(exc)
            return
        seen["rendered"] += 1

    example()
    assert seen["examples"] >= 60 and seen["rendered"] >= 0.1 * seen["examples"], seen


# }}}

# {{{ text: truncated and garbled files through `workbench run`


@st.composite
def garbled(draw, text: str) -> str:
    """The text truncated, a line dropped, or a few characters replaced or inserted."""
    op = draw(st.sampled_from(["truncate", "drop_line", "chars"]))
    if op == "truncate":
        return text[: draw(st.integers(0, len(text) - 1))]
    if op == "drop_line":
        lines = text.splitlines(keepends=True)
        i = draw(st.integers(0, len(lines) - 1))
        return "".join(lines[:i] + lines[i + 1:])
    chars = list(text)
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(chars) - 1))
        c = draw(st.sampled_from(list("[]{}=\"',.#\n0-9ax") + ["\x00", "é", "nan", "inf"]))
        if draw(st.booleans()):
            chars[i] = c
        else:
            chars.insert(i, c)
    return "".join(chars)


SCENE_TOML = tomli_w.dumps(SCENE)
SESSION_TOML = tomli_w.dumps(SESSION)


def test_garbled_files_through_the_cli(tmp_path_factory, capsys):
    """`workbench run` on a garbled scene or session file: exit 0 (it still is valid) or exit 2
    with one stderr line naming the file and a field (or the TOML syntax error), nothing written.
    Some examples still run to the end (so both outcomes are tested)."""
    seen = {"examples": 0, "ran": 0}

    @settings(max_examples=40, deadline=timedelta(seconds=30), **FUZZ)
    @given(st.sampled_from(["scene", "session"]), st.data())
    def example(which, data):
        seen["examples"] += 1
        folder = tmp_path_factory.mktemp("cli")
        scene_text = data.draw(garbled(SCENE_TOML)) if which == "scene" else SCENE_TOML
        session_text = data.draw(garbled(SESSION_TOML)) if which == "session" else SESSION_TOML
        (folder / "scene.toml").write_text(scene_text)
        (folder / "session.toml").write_text(session_text)
        out = folder / "out"
        rc = main(["run", str(folder / "session.toml"), "--out", str(out), "--quiet", "--size", "6x4", "--frames",
                   "2", "--gt-samples", "1", "--methods", "noaa", "--debug"])
        err = capsys.readouterr().err
        assert rc in (0, 2), err
        if rc == 2:
            lines = err.strip().splitlines()
            assert len(lines) == 1 and lines[0].startswith("workbench: error: ") and "Traceback" not in err, err
            assert "field '" in lines[0] or "not valid TOML" in lines[0], lines[0]
            assert which + ".toml" in lines[0], lines[0]
            assert not out.exists()
        else:
            assert_complete_run(out)
            seen["ran"] += 1

    example()
    assert seen["examples"] >= 30 and 0 < seen["ran"] < seen["examples"], seen


# }}}


@pytest.mark.parametrize("value", [10 ** 400, -(10 ** 400)])
def test_huge_json_integers(value):
    """JSON integers beyond float range (TOML's stop at 64 bits) are a field error, not OverflowError."""
    d = copy.deepcopy(SCENE)
    d["camera"]["fov_y"] = value
    with pytest.raises(WorkbenchError, match=r"camera\.fov_y"):
        Scene.from_dict(d)
    d = copy.deepcopy(SCENE)
    d["objects"][0]["translate"] = [value, 0, 0]
    with pytest.raises(WorkbenchError, match=r"objects\[0\]\.translate"):
        Scene.from_dict(d)


def test_base_inputs_are_valid(tmp_path):
    """The unmutated scene and session load and validate (so the fuzz starts from valid input)."""
    frames_valid(Scene.from_dict(copy.deepcopy(SCENE)))
    (tmp_path / "scene.toml").write_text(SCENE_TOML)
    (tmp_path / "session.toml").write_text(SESSION_TOML)
    s = sessions.load(tmp_path / "session.toml")
    assert s.methods == ["noaa", "amortized"] and math.isclose(s.params["amortized"]["tau_b"], 0.2)
    assert Path(s.scene_path).name == "scene.toml"


# {{{ shared by the fuzzers below

RUN_OUTPUTS = ("summary.json", "frames.csv", "side_by_side.png", "psnr.png")

# The slow set: the same fuzzers with many more examples (over 1000 in all). Opt-in, as it takes
# minutes: `pytest -m slow tests/test_fuzz.py` (or WORKBENCH_SLOW_FUZZ=1).
SLOW = [pytest.mark.slow,
        pytest.mark.skipif("not (os.environ.get('WORKBENCH_SLOW_FUZZ') or 'slow' in config.getoption('markexpr'))",
                           reason="the slow fuzz set: pytest -m slow tests/test_fuzz.py")]


def slow(f):
    for mark in reversed(SLOW):
        f = mark(f)
    return f


def fuzz_settings(n: int, seconds: float, seed: int):
    """n examples, each within `seconds` (a hang fails), reproducible from `seed`."""
    def wrap(f):
        return hyp_seed(seed)(settings(max_examples=n, deadline=timedelta(seconds=seconds), database=None,
                                       suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much,
                                                              HealthCheck.data_too_large])(f))
    return wrap


def assert_complete_run(out: Path) -> None:
    """Every report of `workbench run` is there, whole (no partial output)."""
    for name in RUN_OUTPUTS:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    json.loads((out / "summary.json").read_text())


def one_line(err: str) -> str:
    assert "Traceback" not in err, err
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1 and lines[0].startswith("workbench: error: "), err
    return lines[0]


# }}}

# {{{ method parameters: [params.X] of every method, run or not


def param_value(spec: Param) -> st.SearchStrategy:
    """A value for one parameter: in range (often), at or just past its bounds, non-finite, or of another type."""
    if spec.choices is not None:
        good = st.sampled_from(spec.choices)
    elif isinstance(spec.default, int):
        good = st.integers(spec.lo, spec.hi)
    else:
        good = st.floats(spec.lo, spec.hi)
    edges = [math.nan, math.inf, -math.inf, -0.0, 1e308, 10 ** 400, 2 ** 63, True, "0.5", None, [0.5]]
    if spec.lo is not None:
        edges += [spec.lo, spec.lo - 1e-9, spec.lo - 1, float(spec.lo) + 0.5]
    if spec.hi is not None:
        edges += [spec.hi, spec.hi + 1e-9, spec.hi * 2 + 1]
    return st.one_of(good, good, good, st.sampled_from(edges), BAD_VALUES)


def method_names() -> list[str]:
    return sorted(METHODS) + ["ss1", "ss2", "ss4"]


@st.composite
def params_tables(draw) -> tuple[list[str], dict[str, Any]]:
    """(session methods, [params] tables): parameters of listed and unlisted methods, unknown
    names of methods and of parameters now and then."""
    keys = method_names()
    methods = draw(st.lists(st.sampled_from(keys), min_size=1, max_size=3, unique=True))
    tables: dict[str, Any] = {}
    for key in draw(st.lists(st.sampled_from(keys + ["fxaa", "ss0", "ss17", "NOAA", ""]), max_size=3, unique=True)):
        cls = METHODS.get(key) or (Stratified if key in ("ss1", "ss2", "ss4") else None)
        if cls is None or draw(st.integers(0, 9)) == 0:
            tables[key] = draw(st.one_of(st.dictionaries(st.text(max_size=4), BAD_VALUES, max_size=2), BAD_VALUES))
            continue
        names = [n for n in cls.PARAMS if not (cls is Stratified and n == "n")] or list(cls.PARAMS)
        chosen = draw(st.lists(st.sampled_from(names), max_size=len(names), unique=True)) if names else []
        table = {n: draw(param_value(cls.PARAMS[n])) for n in chosen}
        if draw(st.integers(0, 9)) == 0:
            table[draw(st.sampled_from(["beta", "Alpha", "n", "seed"]))] = draw(BAD_VALUES)
        tables[key] = table
    return methods, tables


def params_fuzz(gpu, tmp_path_factory, n: int, seed: int) -> None:
    """A session file (JSON: it holds NaN, the infinities and integers beyond 64 bits) with fuzzed
    [params]: it loads, and every method renders 2 frames at 6×4 with them (finite, kernel guard
    on); or loading fails with one line naming the session file and the parameter's field."""
    folder = tmp_path_factory.mktemp("params")
    (folder / "scene.toml").write_text(tomli_w.dumps(SCENE))
    renderer = Renderer(Scene.load(folder / "scene.toml"), 6, 4, gpu)
    seen = {"examples": 0, "rendered": 0, "refused": 0}

    @fuzz_settings(n, 30, seed)
    @given(params_tables())
    def example(drawn):
        methods, tables = drawn
        seen["examples"] += 1
        path = folder / "session.json"
        path.write_text(json.dumps({"session": dict(SESSION["session"], methods=methods), "params": tables}))
        try:
            s = sessions.load(path)
        except WorkbenchError as exc:
            msg = check_error(exc)
            assert str(path) in msg and ("field 'params" in msg or "field 'session.methods'" in msg), msg
            seen["refused"] += 1
            return
        with guard.enabled():
            for key in sorted(set(s.methods) | set(s.params)):
                m = make_method(key, renderer, s.params.get(key), seed=s.seed)
                for t in range(2):
                    assert np.all(np.isfinite(m.render(t).color)), (key, s.params.get(key))
        seen["rendered"] += 1

    example()
    assert seen["examples"] >= 0.8 * n, seen
    assert seen["rendered"] >= 0.15 * seen["examples"] and seen["refused"] >= 0.3 * seen["examples"], seen


def test_fuzzed_method_params(gpu, tmp_path_factory):
    params_fuzz(gpu, tmp_path_factory, 150, 1)


@slow
def test_fuzzed_method_params_slow(gpu, tmp_path_factory):
    params_fuzz(gpu, tmp_path_factory, 600, 2)


def test_every_parameter_refuses_non_finite():
    """Each numeric parameter of every method refuses NaN and ±Inf (a comparison with NaN is False,
    so a range check alone lets it through), in the session and in the GUI's set_params alike."""
    checked = 0
    for key in method_names():
        cls, fixed = method_class(key)
        for name, spec in cls.PARAMS.items():
            if spec.choices is not None or name in fixed:
                continue
            for bad in (math.nan, math.inf, -math.inf):
                with pytest.raises(WorkbenchError, match=rf"params\.{key}\.{name}'.*(finite|an integer)"):
                    sessions.check_methods(["noaa"], {key: {name: bad}}, "s.toml", "session.methods")
            checked += 1
    assert checked >= 8, checked


# }}}

# {{{ mesh files: OBJ, PLY, OFF, glTF, GLB


def grid_mesh(nx: int = 4, ny: int = 3) -> tuple[list[list[float]], list[list[int]]]:
    """A bumped 3×2 sheet of quads plus a hexagon beside it (0-based indices)."""
    v = [[-1.5 + 3 * i / nx, -1 + 2 * j / ny, 0.4 * math.exp(-((-1.5 + 3 * i / nx) ** 2 + (-1 + 2 * j / ny) ** 2))]
         for j in range(ny + 1) for i in range(nx + 1)]
    faces = [[j * (nx + 1) + i, j * (nx + 1) + i + 1, (j + 1) * (nx + 1) + i + 1, (j + 1) * (nx + 1) + i]
             for j in range(ny) for i in range(nx)]
    base = len(v)
    v += [[2.2 + 0.6 * math.cos(k * math.pi / 3), 0.6 * math.sin(k * math.pi / 3), 0.0] for k in range(6)]
    faces.append(list(range(base, base + 6)))
    return v, faces


COORDS = st.one_of(st.floats(-3, 3), st.sampled_from([math.nan, math.inf, -math.inf, 1e30, 1e300, -0.0, 1e-300]))
INDICES = st.one_of(st.integers(-3, 40), st.sampled_from([10 ** 6, 2 ** 31, -(2 ** 31), 2 ** 64]))


@st.composite
def mesh_data(draw) -> tuple[list, list]:
    """grid_mesh with a few vertices and faces changed: coordinates, vertex counts, indices."""
    v, faces = grid_mesh()
    for _ in range(draw(st.integers(0, 3))):
        op = draw(st.sampled_from(["coord", "drop_corner", "add_corner", "index", "face", "drop_face", "dup"]))
        if op == "coord":
            v[draw(st.integers(0, len(v) - 1))][draw(st.integers(0, 2))] = draw(COORDS)
        elif op == "drop_corner" and faces:
            f = draw(st.sampled_from(faces))
            if f:
                f.pop(draw(st.integers(0, len(f) - 1)))
        elif op == "add_corner" and faces:
            draw(st.sampled_from(faces)).append(draw(st.integers(0, len(v) - 1)))
        elif op == "index" and faces:
            f = draw(st.sampled_from(faces))
            if f:
                f[draw(st.integers(0, len(f) - 1))] = draw(INDICES)
        elif op == "face":
            faces.append(draw(st.lists(st.integers(0, len(v) - 1), min_size=0, max_size=8)))
        elif op == "drop_face" and faces:
            faces.pop(draw(st.integers(0, len(faces) - 1)))
        elif op == "dup" and faces:
            f = draw(st.sampled_from(faces))
            if f:
                f[draw(st.integers(0, len(f) - 1))] = f[0]
    return v, faces


def obj_text(v, faces, extra: list[str]) -> str:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in v] + extra
    return "\n".join(lines + ["f " + " ".join(str(i + 1 if i >= 0 else i) for i in f) for f in faces]) + "\n"


def ply_text(v, faces, n_v: int, n_f: int) -> str:
    return (f"ply\nformat ascii 1.0\nelement vertex {n_v}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element face {n_f}\nproperty list uchar int vertex_indices\nend_header\n"
            + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in v)
            + "".join(f"{len(f)} " + " ".join(map(str, f)) + "\n" for f in faces))


def ply_binary(v, faces, n_v: int, n_f: int) -> bytes:
    head = (f"ply\nformat binary_little_endian 1.0\nelement vertex {n_v}\nproperty float x\nproperty float y\n"
            f"property float z\nelement face {n_f}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    with np.errstate(over="ignore"):
        body = np.asarray(v, "<f4").tobytes()
    for f in faces:  # an index beyond int32 as the int32 it would be written as
        body += struct.pack(f"<B{len(f)}i", len(f) % 256, *[(i + 2 ** 31) % 2 ** 32 - 2 ** 31 for i in f])
    return head + body


def off_text(v, faces, n_v: int, n_f: int) -> str:
    return (f"OFF\n{n_v} {n_f} 0\n" + "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in v)
            + "".join(f"{len(f)} " + " ".join(map(str, f)) + "\n" for f in faces))


def gltf_bytes(v, faces, glb: bool, tweak: dict[str, Any]) -> bytes:
    """Faces fanned into triangles, in two meshes (the second shown by two nodes); `tweak` changes
    the document (a mode, a count, a node, the scene)."""
    tris = [[f[0], f[k], f[k + 1]] for f in faces for k in range(1, len(f) - 1)]
    half = len(tris) // 2
    blob, views, accessors, meshes = b"", [], [], []
    with np.errstate(over="ignore"):  # 1e300 becomes inf in float32, as a writer would store it
        pos = np.asarray(v, "<f4")
    for part in (tris[:half], tris[half:]):
        idx = np.array([i % 2 ** 32 for t in part for i in t], "<u4")  # a negative index as the uint32 it would be
        prim = {"mode": 4}
        for name, arr, kind, ctype in (("POSITION", pos, "VEC3", 5126), ("indices", idx, "SCALAR", 5125)):
            views.append({"buffer": 0, "byteOffset": len(blob), "byteLength": arr.nbytes})
            blob += arr.tobytes()
            accessors.append({"bufferView": len(views) - 1, "componentType": ctype, "count": int(len(arr)),
                              "type": kind})
            if name == "POSITION":
                with np.errstate(invalid="ignore"):
                    accessors[-1].update(min=np.nan_to_num(arr.min(0)).tolist(), max=np.nan_to_num(arr.max(0)).tolist())
                prim["attributes"] = {"POSITION": len(accessors) - 1}
            else:
                prim["indices"] = len(accessors) - 1
        meshes.append({"primitives": [prim]})
    doc: dict[str, Any] = {"asset": {"version": "2.0"}, "scene": 0, "scenes": [{"nodes": [0, 1, 2]}],
                           "nodes": [{"mesh": 0}, {"mesh": 1}, {"mesh": 1, "translation": [0, 0, 1]}],
                           "meshes": meshes, "accessors": accessors, "bufferViews": views}
    for path, value in tweak.items():
        target = doc
        keys = path.split(".")
        for k in keys[:-1]:
            target = target[int(k)] if isinstance(target, list) else target.setdefault(k, {})
        if isinstance(target, list):
            target[int(keys[-1]) % len(target)] = value
        else:
            target[keys[-1]] = value
    if glb:
        doc["buffers"] = [{"byteLength": len(blob)}]
        js = json.dumps(doc).encode()
        js += b" " * (-len(js) % 4)
        blob += b"\0" * (-len(blob) % 4)
        head = struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(js) + 8 + len(blob))
        return head + struct.pack("<I4s", len(js), b"JSON") + js + struct.pack("<I4s", len(blob), b"BIN\0") + blob
    doc["buffers"] = [{"byteLength": len(blob),
                       "uri": "data:application/octet-stream;base64," + base64.b64encode(blob).decode()}]
    return json.dumps(doc).encode()


GLTF_TWEAKS = st.dictionaries(
    st.sampled_from(["meshes.0.primitives.0.mode", "accessors.1.count", "accessors.0.count", "nodes.2.translation",
                     "nodes.1.children", "scene", "nodes.0.mesh", "accessors.1.componentType"]),
    st.one_of(st.integers(-1, 8), st.sampled_from([[0], [1], [math.nan, 0, 0], [1e30, 0, 0], 5123, 5121, 10 ** 6]),
              BAD_VALUES),
    max_size=2)


@st.composite
def mesh_files(draw) -> tuple[str, bytes]:
    """(file name, bytes): a mesh in one of the formats, changed in its data, its header or its text."""
    v, faces = draw(mesh_data())
    fmt = draw(st.sampled_from(["obj", "obj", "ply", "ply", "binary.ply", "off", "gltf", "glb"]))
    n_v = max(len(v) + draw(st.sampled_from([0] * 8 + [-1, 1, 5])), 0)  # the counts a PLY or OFF header declares
    n_f = max(len(faces) + draw(st.sampled_from([0] * 8 + [-1, 1, 5])), 0)
    if fmt == "binary.ply":
        data = ply_binary(v, faces, n_v, n_f)
        if draw(st.integers(0, 4)) == 0:
            data = data[: draw(st.integers(0, len(data)))]
        return "m.ply", data
    if fmt == "obj":
        extra = draw(st.lists(st.sampled_from(["vn 0 0 1", "vt 0.5 0.5", "l 1 2", "p 3", "o part", "g g1", "s 1",
                                               "usemtl none", "# comment", "f", "f 1", "v 1 2"]), max_size=3))
        text = obj_text(v, faces, extra)
    elif fmt == "ply":
        text = ply_text(v, faces, n_v, n_f)
    elif fmt == "off":
        text = off_text(v, faces, n_v, n_f)
    else:
        return f"m.{fmt}", gltf_bytes(v, [f for f in faces if len(f) >= 3 and all(isinstance(i, int) for i in f)],
                                      fmt == "glb", draw(GLTF_TWEAKS))
    if draw(st.integers(0, 4)) == 0:
        text = draw(garbled(text))
    return f"m.{fmt}", text.encode("utf-8", errors="replace")


def mesh_fuzz(gpu, tmp_path_factory, n: int, seed: int) -> None:
    """A mesh file read into a scene: it loads (finite vertices, indices in range, at least as many
    triangles as its intact n-gons make) and renders a frame of noaa at 6×4 with the kernel guard
    on; or loading fails with one line naming the scene, 'objects[0].mesh' and the mesh file."""
    folder = tmp_path_factory.mktemp("meshes")
    seen = {"examples": 0, "rendered": 0, "refused": 0}

    @fuzz_settings(n, 30, seed)
    @given(mesh_files())
    def example(drawn):
        name, data = drawn
        seen["examples"] += 1
        path = folder / name
        path.write_bytes(data)
        d = copy.deepcopy(SCENE)
        d["objects"] = [dict(SCENE["objects"][0], translate=[0, 0, -2]),
                        {"name": "mesh", "mesh": str(path), "material": "wood", "rotate_deg": [20, 10, 0]}]
        try:
            sc = Scene.from_dict(d, file="scene.toml")
        except WorkbenchError as exc:
            msg = check_error(exc)
            assert "scene.toml: field 'objects[1].mesh'" in msg and (name in msg or "world units" in msg), msg
            seen["refused"] += 1
            return
        mesh = sc.objects[1].mesh
        assert len(mesh.triangles) > 0 and np.isfinite(mesh.vertices).all() and np.isfinite(mesh.normals).all()
        assert mesh.triangles.min() >= 0 and mesh.triangles.max() < len(mesh.vertices)
        with guard.enabled():
            m = make_method("noaa", Renderer(sc, 6, 4, gpu))
            assert np.all(np.isfinite(m.render(0).color))
        seen["rendered"] += 1
        seen[name] = seen.get(name, 0) + 1

    example()
    assert seen["examples"] >= 0.8 * n, seen
    assert seen["rendered"] >= 0.15 * seen["examples"] and seen["refused"] >= 0.15 * seen["examples"], seen
    assert all(seen.get(f"m.{ext}", 0) >= 3 for ext in ("obj", "ply", "off", "gltf", "glb")), sorted(seen.items())


def test_fuzzed_mesh_files(gpu, tmp_path_factory):
    mesh_fuzz(gpu, tmp_path_factory, 300, 3)


@slow
def test_fuzzed_mesh_files_slow(gpu, tmp_path_factory):
    mesh_fuzz(gpu, tmp_path_factory, 1000, 4)


def test_intact_mesh_files_keep_every_face(tmp_path):
    """The unchanged mesh in every format loads with all its triangles (the fuzz starts from valid files)."""
    v, faces = grid_mesh()
    want = sum(len(f) - 2 for f in faces)
    files = {"m.obj": obj_text(v, faces, []).encode(), "m.ply": ply_text(v, faces, len(v), len(faces)).encode(),
             "b.ply": ply_binary(v, faces, len(v), len(faces)),
             "m.off": off_text(v, faces, len(v), len(faces)).encode(), "m.gltf": gltf_bytes(v, faces, False, {}),
             "m.glb": gltf_bytes(v, faces, True, {})}
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
        sc = Scene.from_dict(dict(copy.deepcopy(SCENE), objects=[{"mesh": str(tmp_path / name), "material": "wood"}]))
        tris = len(sc.objects[0].mesh.triangles)
        # glTF: the second mesh is shown twice
        assert tris == (want + (want - want // 2) if name.startswith("m.gl") else want), (name, tris)


# }}}

# {{{ command-line options


SMALL_OK = {"--size": ["6x4", "1x1", "3x7", "8X6"], "--frames": ["1", "2", "3"], "--gt-samples": ["1", "2"],
            "--quality-every": ["1", "2", "7"], "--quality-start": ["0", "1", "2"],
            "--methods": ["noaa", "noaa,ss1", "ss1", " noaa , ss1 "]}
BAD = {"--size": ["0x4", "6x0", "-6x4", "nanx4", "1e3x4", "6x", "x4", "6x4x2", "", "big", "99999x99999", "8193x1",
                  "6.5x4", "infxinf", "6 4"],
       "--frames": ["0", "-1", "100001", "9" * 30, "nan", "inf", "1.5", "", "two", "0x1"],
       "--gt-samples": ["0", "-3", "65537", "nan", "1e3", ""],
       "--quality-every": ["0", "-1", "nan", "", "1.0"],
       "--quality-start": ["-1", "nan", "inf", "", "-0.5"],
       "--methods": ["", ",", "foo", "ss0", "ss17", "ss99", "noaa,foo", "NOAA", "noaa;ss1"],
       "--repeats": ["0", "-1", "101", "nan", "", "10" * 20]}
ODD = st.one_of(st.text(max_size=6), st.sampled_from(["--", "-", "--frames=", "--size=", "--nope", "\x00"]))


@st.composite
def run_argv(draw) -> list[str]:
    """Options of `workbench run` after tiny defaults (later ones win): each absent, small and valid, or bad."""
    argv = []
    for opt in draw(st.lists(st.sampled_from(sorted(SMALL_OK)), max_size=4, unique=True)):
        choice = draw(st.integers(0, 3))
        value = draw(st.sampled_from(BAD[opt])) if choice == 0 else draw(st.sampled_from(SMALL_OK[opt]))
        argv += [f"{opt}={value}"] if value.startswith("-") or draw(st.booleans()) else [opt, value]
    if draw(st.integers(0, 9)) == 0:
        argv.append(draw(ODD))
    return argv


def cli_run_fuzz(tmp_path_factory, capsys, n: int, seed: int) -> None:
    """`workbench run` with fuzzed options: exit 0 with every report written whole, or exit 2 with one
    stderr line naming the option (or its field) and nothing written; never a traceback or a hang."""
    folder = tmp_path_factory.mktemp("cli-options")
    (folder / "scene.toml").write_text(SCENE_TOML)
    seen = {"examples": 0, "ran": 0, "refused": 0, "i": 0}

    @fuzz_settings(n, 60, seed)
    @given(run_argv())
    def example(argv):
        seen["examples"] += 1
        seen["i"] += 1
        out = folder / f"out{seen['i']}"
        rc = main(["run", str(folder / "scene.toml"), "--out", str(out), "--quiet", "--size", "6x4", "--frames", "2",
                   "--gt-samples", "1", "--methods", "noaa", *argv])
        err = capsys.readouterr().err
        assert rc in (0, 2), (argv, rc, err)
        if rc == 0:
            assert_complete_run(out)
            seen["ran"] += 1
        else:
            line = one_line(err)
            assert "field '" in line or "argument" in line, (argv, line)  # argparse: "argument --x", "arguments: y"
            assert not out.exists(), argv
            seen["refused"] += 1

    example()
    assert seen["examples"] >= 0.8 * n, seen
    assert seen["ran"] >= 0.15 * seen["examples"] and seen["refused"] >= 0.15 * seen["examples"], seen


def test_fuzzed_run_options(tmp_path_factory, capsys):
    cli_run_fuzz(tmp_path_factory, capsys, 30, 5)


@slow
def test_fuzzed_run_options_slow(tmp_path_factory, capsys):
    cli_run_fuzz(tmp_path_factory, capsys, 150, 6)


COMMANDS = {  # command: (arguments before the options, the options it has, what it would write)
    "run": (["{scene}", "--out", "{out}", "--methods", "noaa"], ["--size", "--frames", "--gt-samples",
                                                                  "--quality-every", "--quality-start", "--methods"]),
    "bench": (["{scene}", "--out", "{out}", "--methods", "noaa", "--no-sweep"],
              ["--size", "--frames", "--gt-samples", "--quality-every", "--quality-start", "--methods", "--repeats"]),
    "stability": (["{session}", "--out", "{out}", "--methods", "noaa"], ["--size", "--frames", "--gt-samples",
                                                                         "--methods"]),
    "gui": (["{scene}", "--screenshot", "{out}/shot.png"], ["--size", "--frames", "--gt-samples", "--methods"]),
    "figures": (["--out", "{out}", "--quick", "--only", "fig8"], ["--size"]),
    "precompute-alpha": (["--out", "{out}/alpha.npz"], ["--size"]),
}


@st.composite
def refused_argv(draw) -> tuple[str, list[str], str]:
    """(command, its arguments with at least one bad option, that option): every rendering command checks
    its options before it renders or writes anything."""
    cmd = draw(st.sampled_from(sorted(COMMANDS)))
    head, opts = COMMANDS[cmd]
    argv = list(head) + ["--size", "6x4", "--frames", "1", "--gt-samples", "1"] * (cmd not in ("figures",
                                                                                                  "precompute-alpha"))
    bad = draw(st.sampled_from(opts))
    values = BAD[bad] if cmd != "precompute-alpha" else ["0", "1", "-5", "1025", "x", "nan", "", "9" * 25]
    if bad == "--size" and cmd == "figures":
        values = [x for x in values if "x" in x.lower() or x == ""] + ["big"]
    value = draw(st.sampled_from(values))
    others = [o for o in opts if o != bad and o in SMALL_OK]
    for opt in draw(st.lists(st.sampled_from(others), max_size=2, unique=True)) if others else []:
        argv += [opt, draw(st.sampled_from(SMALL_OK[opt]))]
    argv += [f"{bad}={value}"]
    return cmd, argv, bad


def cli_refused_fuzz(tmp_path_factory, capsys, n: int, seed: int) -> None:
    folder = tmp_path_factory.mktemp("cli-refused")
    (folder / "scene.toml").write_text(SCENE_TOML)
    (folder / "session.toml").write_text(SESSION_TOML)
    seen = {"examples": 0, "i": 0}

    @fuzz_settings(n, 60, seed)
    @given(refused_argv())
    def example(drawn):
        cmd, argv, bad = drawn
        seen["examples"] += 1
        seen["i"] += 1
        out = folder / f"out{seen['i']}"
        argv = [a.format(scene=folder / "scene.toml", session=folder / "session.toml", out=out) for a in argv]
        rc = main([cmd, *argv, "--quiet"] if cmd not in ("gui", "precompute-alpha") else [cmd, *argv])
        cap = capsys.readouterr()
        assert rc == 2, (cmd, argv, rc, cap.err)
        line = one_line(cap.err)
        assert bad in line, (cmd, argv, line)
        assert not out.exists(), (cmd, argv)
        assert cap.out == "", (cmd, argv, cap.out)

    example()
    assert seen["examples"] >= 0.8 * n, seen


def test_fuzzed_refused_options(tmp_path_factory, capsys):
    cli_refused_fuzz(tmp_path_factory, capsys, 100, 7)


@slow
def test_fuzzed_refused_options_slow(tmp_path_factory, capsys):
    cli_refused_fuzz(tmp_path_factory, capsys, 550, 8)


# }}}

# {{{ the slow set of the older fuzzers


@slow
@settings(max_examples=300, deadline=timedelta(seconds=10), **FUZZ)
@given(mutated(SCENE))
def test_fuzzed_scene_dicts_slow(data):
    test_fuzzed_scene_dicts.hypothesis.inner_test(data)


# }}}
