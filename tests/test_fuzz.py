"""Fuzzed scene and session input (hypothesis): every malformed file or dict gives a WorkbenchError
(exit code 2, one line naming the file and the field, or the syntax error), never another exception,
never NaN out of a kernel, never a hang (hypothesis deadlines).

Valid scenes and sessions are mutated: a field dropped, a value of the wrong type, an out-of-range
or non-finite number, a garbage string, an unknown field, the text truncated or its bytes changed.
Cheapest paths first: loading and per-frame validation (no rendering); then a few loaded scenes
rendered at 6×4 with the kernel guard on; then a few end-to-end `workbench run` calls."""

from __future__ import annotations

import copy
import json
import math
from datetime import timedelta
from pathlib import Path
from typing import Any

import numpy as np
import open3d  # noqa: F401  (its ~1 s import happens here, not inside the first example's deadline)
import pytest
import tomli_w
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gpu import guard
from workbench import session as sessions
from workbench.cli import main
from workbench.errors import WorkbenchError
from workbench.methods import make_method
from workbench.render import Renderer
from workbench.scene import Scene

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


@settings(max_examples=80, deadline=timedelta(seconds=30), **FUZZ)
@given(mutated(SCENE))
def test_fuzzed_scenes_that_load_render_finite(gpu, data):
    """A fuzzed scene that passes validation renders 3 frames of noaa and amortized at 6×4 with the
    kernel guard on (no NaN or Inf written by any pass) or fails with a WorkbenchError on a frame."""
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


@settings(max_examples=40, deadline=timedelta(seconds=30), **FUZZ)
@given(st.sampled_from(["scene", "session"]), st.data())
def test_garbled_files_through_the_cli(tmp_path_factory, capsys, which, data):
    """`workbench run` on a garbled scene or session file: exit 0 (it still is valid) or exit 2
    with one stderr line naming the file and a field (or the TOML syntax error), nothing written."""
    folder = tmp_path_factory.mktemp("cli")
    scene_text = data.draw(garbled(SCENE_TOML)) if which == "scene" else SCENE_TOML
    session_text = data.draw(garbled(SESSION_TOML)) if which == "session" else SESSION_TOML
    (folder / "scene.toml").write_text(scene_text)
    (folder / "session.toml").write_text(session_text)
    out = folder / "out"
    rc = main(["run", str(folder / "session.toml"), "--out", str(out), "--quiet", "--size", "6x4", "--frames", "2",
               "--gt-samples", "1", "--methods", "noaa", "--debug"])
    err = capsys.readouterr().err
    assert rc in (0, 2), err
    if rc == 2:
        lines = err.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("workbench: error: ") and "Traceback" not in err, err
        assert "field '" in lines[0] or "not valid TOML" in lines[0], lines[0]
        assert which + ".toml" in lines[0], lines[0]
        assert not out.exists()
    else:
        assert (out / "summary.json").exists()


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
