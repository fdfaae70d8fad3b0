"""Bad input through `workbench run` (SPEC §3, §10): one line on stderr naming the file and the
field, exit code 2, no traceback, nothing written in the --out folder."""

from __future__ import annotations

import hashlib
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import REPO
from workbench.cli import main
from workbench.engine.methods import METHODS

SCENE = """\
[scene]
name = "bad"
{scene_extra}

[camera]
eye = [0, 0, 6]
target = [0, 0, 0]
fov_y = {fov_y}
{camera_extra}

[[objects]]
name = "wall"
mesh = "{mesh}"
size = [16, 12]
material = "{material}"
{object_extra}

[[lights]]
position = [3, 4, 8]
"""

SESSION = """\
[session]
version = {version}
scene = "{scene}"
size = {size}
frames = 2
methods = ["noaa"]
gt_samples = 4
{extra}
"""


def scene_text(scene_extra="", fov_y="40", camera_extra="", mesh="plane", material="brick", object_extra=""):
    return SCENE.format(scene_extra=scene_extra, fov_y=fov_y, camera_extra=camera_extra, mesh=mesh,
                        material=material, object_extra=object_extra)


def session_text(version=1, scene="scene.toml", size="[32, 24]", extra=""):
    return SESSION.format(version=version, scene=scene, size=size, extra=extra)


# id: (files to write {name: text}, target, extra CLI args, substrings the message must contain)
CASES = {
    "toml_syntax": ({"scene.toml": "[scene\nname = 'x'\n"}, "scene.toml", [], ["scene.toml", "TOML", "line 1"]),
    "json_syntax": ({"scene.json": '{"scene": {"name": "x",}}'}, "scene.json", [], ["scene.json", "JSON"]),
    "wrong_type": ({"scene.toml": scene_text(fov_y='"wide"')}, "scene.toml", [],
                   ["scene.toml", "'camera.fov_y'", "number"]),
    "wrong_type_vector": ({"scene.toml": scene_text(object_extra='translate = [1, "a", 0]')}, "scene.toml", [],
                          ["scene.toml", "'objects[0].translate'"]),
    "wrong_type_json": ({"scene.json": '{"camera": {"eye": [0, 0, 6], "target": [0, 0, 0], "fov_y": true},'
                                       ' "objects": [{"mesh": "plane", "material": "brick"}]}'},
                        "scene.json", [], ["scene.json", "'camera.fov_y'"]),
    "unknown_field": ({"scene.toml": scene_text(scene_extra="colour = [1, 0, 0]")}, "scene.toml", [],
                      ["scene.toml", "'scene.colour'", "unknown field"]),
    "unknown_object_field": ({"scene.toml": scene_text(object_extra="shininess = 3")}, "scene.toml", [],
                             ["scene.toml", "'objects[0].shininess'"]),
    "unknown_motion_field": ({"scene.toml": scene_text(camera_extra='motion = { type = "pan", velocity = [1, 0, 0],'
                                                                   ' speed = 2 }')},
                             "scene.toml", [], ["scene.toml", "'camera.motion.speed'"]),
    "unknown_motion_type": ({"scene.toml": scene_text(camera_extra='motion = { type = "dolly" }')}, "scene.toml", [],
                            ["scene.toml", "'camera.motion.type'", "dolly"]),
    "unknown_shader": ({"scene.toml": scene_text(material="chrome")}, "scene.toml", [],
                       ["scene.toml", "'objects[0].material'", "chrome"]),
    "unknown_shader_param": ({"scene.toml": scene_text(object_extra="params = { roughness = 1.0 }")},
                             "scene.toml", [], ["scene.toml", "'objects[0].params.roughness'"]),
    "missing_mesh": ({"scene.toml": scene_text(mesh="missing.obj")}, "scene.toml", [],
                     ["scene.toml", "'objects[0].mesh'", "missing.obj"]),
    "unreadable_mesh": ({"scene.toml": scene_text(mesh="garbage.obj"), "garbage.obj": "this is not a mesh\n"},
                        "scene.toml", [], ["scene.toml", "'objects[0].mesh'", "garbage.obj"]),
    "degenerate_mesh": ({"scene.toml": scene_text(mesh="flat.obj"),
                         "flat.obj": "v 0 0 0\nv 1 1 1\nv 2 2 2\nv 0 1 0\nf 1 2 3\nf 1 4 1\n"},
                        "scene.toml", [], ["scene.toml", "'objects[0].mesh'", "degenerate"]),
    "no_objects": ({"scene.toml": "objects = []\n[camera]\neye = [0, 0, 6]\ntarget = [0, 0, 0]\n"},
                   "scene.toml", [], ["scene.toml", "'objects'", "at least 1"]),
    "misplaced_key": ({"scene.toml": "[camera]\neye = [0, 0, 6]\ntarget = [0, 0, 0]\nobjects = []\n"},
                      "scene.toml", [], ["scene.toml", "'camera.objects'"]),
    "size_zero": ({"scene.toml": scene_text()}, "scene.toml", ["--size", "0x10"], ["'--size'", "0x10"]),
    "size_absurd": ({"scene.toml": scene_text()}, "scene.toml", ["--size", "100000x100000"],
                    ["'--size'", "too large"]),
    "size_not_wxh": ({"scene.toml": scene_text()}, "scene.toml", ["--size", "big"], ["'--size'", "big"]),
    "frames_zero": ({"scene.toml": scene_text()}, "scene.toml", ["--frames", "0"], ["'--frames'"]),
    "bad_method": ({"scene.toml": scene_text()}, "scene.toml", ["--methods", "noaa,foo"], ["'--methods'", "'foo'"]),
    "session_version": ({"scene.toml": scene_text(), "session.toml": session_text(version=99)}, "session.toml", [],
                        ["session.toml", "'session.version'", "99"]),
    "session_missing_scene": ({"session.toml": session_text(scene="nothere.toml")}, "session.toml", [],
                              ["session.toml", "'session.scene'", "nothere.toml"]),
    "session_bad_size": ({"scene.toml": scene_text(), "session.toml": session_text(size="[0, 24]")}, "session.toml",
                         [], ["session.toml", "'session.size'"]),
    "session_unknown_method": ({"scene.toml": scene_text(),
                                "session.toml": session_text().replace('["noaa"]', '["noaa", "fxaa"]')},
                               "session.toml", [], ["session.toml", "'session.methods'", "fxaa"]),
    "session_method_param": ({"scene.toml": scene_text(),
                              "session.toml": session_text(extra="[params.jittered]\nbeta = 0.5").replace(
                                  '["noaa"]', '["noaa", "jittered"]')},
                             "session.toml", [], ["session.toml", "'params.jittered.beta'"]),
    "session_param_range": ({"scene.toml": scene_text(),
                             "session.toml": session_text(extra="[params.jittered]\nalpha = 7").replace(
                                 '["noaa"]', '["noaa", "jittered"]')},
                            "session.toml", [], ["session.toml", "'params.jittered.alpha'"]),
    # Parameters of a known method the session does not list are still checked (a typo must not lie
    # dormant until someone adds the method with --methods).
    "session_param_unlisted_method": ({"scene.toml": scene_text(),
                                       "session.toml": session_text(extra="[params.jittered]\nbeta = 0.5")},
                                      "session.toml", [], ["session.toml", "'params.jittered.beta'"]),
    "session_params_unknown_method": ({"scene.toml": scene_text(),
                                       "session.toml": session_text(extra="[params.fxaa]\nalpha = 0.5")},
                                      "session.toml", [], ["session.toml", "'params.fxaa'"]),
    "session_scene_broken": ({"scene.toml": scene_text(material="chrome"), "session.toml": session_text()},
                             "session.toml", [], ["scene.toml", "'objects[0].material'"]),
    "missing_target": ({}, "nothere.toml", [], ["nothere.toml", "not found"]),
    "bad_device": ({"scene.toml": scene_text()}, "scene.toml", ["--device", "no-such-device"],
                   ["'--device'", "no-such-device"]),
}

# Non-finite and out-of-range numbers (issue 16): in a method's parameters (of any known method,
# run or not), a scene, a session, a mesh file or the command line.
PARAMS_SESSION = '[session]\nversion = 1\nscene = "scene.toml"\nsize = [16, 12]\nframes = 1\nmethods = {methods}\n' \
                 "gt_samples = 4\n{extra}\n"


def params_case(table: str, line: str, methods: str = '["noaa"]') -> tuple:
    field = f"'params.{table}.{line.split(' = ')[0]}'"
    return ({"scene.toml": scene_text(), "session.toml": PARAMS_SESSION.format(
        methods=methods, extra=f"[params.{table}]\n{line}")}, "session.toml", [], ["session.toml", field])


def session_case(line: str, field: str) -> tuple:
    """The session above with `line` in place of its own setting of that key."""
    key = line.split(" = ")[0]
    kept = [x for x in PARAMS_SESSION.format(methods='["noaa"]', extra="").splitlines() if not x.startswith(key + " ")]
    return ({"scene.toml": scene_text(), "session.toml": "\n".join(kept + [line]) + "\n"}, "session.toml", [],
            ["session.toml", f"'{field}'"])


# A parameter with choices (of whichever method has one), given a number.
CHOICE = next((k, n) for k, cls in sorted(METHODS.items()) for n, p in cls.PARAMS.items() if p.choices)


def mesh_case(name: str, text: str, *must: str) -> tuple:
    return ({"scene.toml": scene_text(mesh=name), name: text}, "scene.toml", [],
            ["scene.toml", "'objects[0].mesh'", name, *must])


QUAD_OBJ = "v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\n"
PLY_HEAD = ("ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
            "element face {n}\nproperty list uchar int vertex_indices\nend_header\n0 0 0\n1 0 0\n1 1 0\n0 1 0\n")
NUMBER_CASES = {
    "param_nan_amortized": params_case("amortized", "tau_b = nan", '["noaa", "amortized"]'),
    "param_nan_jittered": params_case("jittered", "alpha = nan", '["noaa", "jittered"]'),
    "param_inf_taa_unlisted": params_case("taa", "gamma = inf"),
    "param_nan_unlisted": params_case("jittered", "depth_tol = -nan"),
    "param_range_unlisted": params_case("amortized", "tau_e = 2.5"),
    "param_int_fraction": params_case("taa", "halton_period = 8.5"),
    "param_int_inf": params_case("taa", "halton_period = inf"),
    "param_int_huge": params_case("taa", "halton_period = 9223372036854775807"),
    "param_bool": params_case("jittered", "alpha = true"),
    "param_choice_number": params_case(CHOICE[0], f"{CHOICE[1]} = nan"),
    "param_fixed_by_name": params_case("ss4", "n = 3"),
    "param_stratified_nan": params_case("ss2", "n = nan"),
    "params_json_nan": ({"scene.toml": scene_text(),
                         "session.json": '{"session": {"version": 1, "scene": "scene.toml", "methods": ["noaa"]},'
                                         ' "params": {"jittered": {"alpha": NaN}}}'},
                        "session.json", [], ["session.json", "'params.jittered.alpha'", "finite"]),
    "params_json_huge": ({"scene.toml": scene_text(),
                          "session.json": '{"session": {"version": 1, "scene": "scene.toml", "methods": ["noaa"]},'
                                          ' "params": {"taa": {"gamma": 1' + "0" * 400 + '}}}'},
                         "session.json", [], ["session.json", "'params.taa.gamma'", "finite"]),
    "session_frames_inf": session_case("frames = inf", "session.frames"),
    "session_frames_too_many": session_case("frames = 100001", "session.frames"),
    "session_size_nan": session_case("size = [nan, 12]", "session.size"),
    "session_seed_negative": session_case("seed = -1", "session.seed"),
    "session_start_far": session_case("start = 4000000000", "session.start"),
    "session_gt_samples_nan": session_case("gt_samples = nan", "session.gt_samples"),
    "scene_fov_nan": ({"scene.toml": scene_text(fov_y="nan")}, "scene.toml", [], ["scene.toml", "'camera.fov_y'"]),
    "scene_translate_inf": ({"scene.toml": scene_text(object_extra="translate = [inf, 0, 0]")}, "scene.toml", [],
                            ["scene.toml", "'objects[0].translate'", "finite"]),
    "scene_material_nan": ({"scene.toml": scene_text(object_extra="params = { scale = nan }")}, "scene.toml", [],
                           ["scene.toml", "'objects[0].params.scale'", "finite"]),
    "scene_size_huge": ({"scene.toml": scene_text().replace("size = [16, 12]", "size = [1e300, 12]")}, "scene.toml",
                        [], ["scene.toml", "'objects[0].size'"]),
    "scene_ambient_nan": ({"scene.toml": scene_text(scene_extra="ambient = nan")}, "scene.toml", [],
                          ["scene.toml", "'scene.ambient'"]),
    "scene_motion_nan": ({"scene.toml": scene_text(camera_extra='motion = { type = "pan", velocity = [nan, 0, 0] }')},
                         "scene.toml", [], ["scene.toml", "'camera.motion.velocity'"]),
    "scene_light_overflows": ({"scene.toml": scene_text() + 'motion = { type = "translate", velocity = [1e307, 0, 0] }'
                                                            '\n'}, "scene.toml", ["--frames", "3"],
                              ["scene.toml", "'lights[0].position'"]),
    "mesh_nan_vertex": mesh_case("nan.obj", QUAD_OBJ.replace("v 1 1 0", "v nan 1 0") + "f 1 2 3 4\n", "non-finite"),
    "mesh_huge_vertex": mesh_case("huge.obj", QUAD_OBJ.replace("v 1 1 0", "v 1e30 1 0") + "f 1 2 3 4\n", "reach"),
    "mesh_face_two_vertices": mesh_case("two.obj", QUAD_OBJ + "f 1 2 3 4\nf 1 2\n", "face 2 has 2 vertices"),
    "mesh_polygon_lost": mesh_case("star.obj", "v 1 0 0\nv -0.809 0.588 0\nv 0.309 -0.951 0\nv 0.309 0.951 0\n"
                                   "v -0.809 -0.588 0\nf 1 2 3 4 5\n", "1 of the 3 triangles its 1 face make"),
    "mesh_ply_polygon": mesh_case("bad.ply", PLY_HEAD.format(n=2) + "4 0 1 2 3\n4 0 1 1 2\n",
                                  "none of its 2 faces could be read"),
    "mesh_ply_index": mesh_case("index.ply", PLY_HEAD.format(n=1) + "4 0 1 2 9\n", "refers to vertex 9"),
    "mesh_ply_short": mesh_case("short.ply", PLY_HEAD.format(n=3) + "4 0 1 2 3\n", "declares 3 faces but holds 1"),
    "mesh_folder": ({"scene.toml": scene_text(mesh="dir.obj"), "dir.obj/keep": ""}, "scene.toml", [],
                    ["scene.toml", "'objects[0].mesh'", "is a folder"]),
    "cli_frames_nan": ({"scene.toml": scene_text()}, "scene.toml", ["--frames", "nan"], ["--frames", "'nan'"]),
    "cli_frames_too_many": ({"scene.toml": scene_text()}, "scene.toml", ["--frames", "100001"], ["'--frames'"]),
    "cli_frames_huge": ({"scene.toml": scene_text()}, "scene.toml", ["--frames", "9" * 40], ["'--frames'"]),
    "cli_gt_samples": ({"scene.toml": scene_text()}, "scene.toml", ["--gt-samples", "70000"], ["'--gt-samples'"]),
    "cli_gt_samples_inf": ({"scene.toml": scene_text()}, "scene.toml", ["--gt-samples", "inf"], ["--gt-samples"]),
    "cli_quality_start": ({"scene.toml": scene_text()}, "scene.toml", ["--quality-start", "-1"],
                          ["'--quality-start'"]),
    "cli_quality_every": ({"scene.toml": scene_text()}, "scene.toml", ["--quality-every", "0"],
                          ["'--quality-every'"]),
    "cli_size_nan": ({"scene.toml": scene_text()}, "scene.toml", ["--size", "nanx12"], ["'--size'", "nanx12"]),
    "cli_size_float": ({"scene.toml": scene_text()}, "scene.toml", ["--size", "1e3x12"], ["'--size'"]),
    "cli_size_negative": ({"scene.toml": scene_text()}, "scene.toml", ["--size=-16x12"], ["'--size'", "-16x12"]),
    "cli_size_dash": ({"scene.toml": scene_text()}, "scene.toml", ["--size", "-16x12"], ["--size"]),
}


CASES.update(NUMBER_CASES)


def write_files(folder: Path, files: dict[str, str]) -> None:
    for name, text in files.items():
        (folder / name).parent.mkdir(parents=True, exist_ok=True)
        (folder / name).write_text(text)


def check_one_line(err: str, must: list[str]) -> str:
    assert "Traceback" not in err
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, err
    line = lines[0]
    assert line.startswith("workbench: error: "), line
    for s in must:
        assert s in line, f"{s!r} missing from: {line}"
    return line


def snapshot(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_in_process(tmp_path, capsys, case):
    """workbench.cli.main: exit 2, one stderr line naming file and field, no --out folder created."""
    files, target, args, must = CASES[case]
    write_files(tmp_path, files)
    out = tmp_path / "out"
    # Tiny defaults first (a case's own options come later and win), so a run that wrongly goes ahead is short.
    rc = main(["run", str(tmp_path / target), "--out", str(out), "--quiet", "--size", "16x12", "--frames", "1",
               "--gt-samples", "16", *args])
    cap = capsys.readouterr()
    assert rc == 2
    check_one_line(cap.err, must)
    assert cap.out == ""
    assert not out.exists()


BENCH_CASES = {
    "frames_zero": (["--frames", "0"], ["'--frames'"]),
    "frames_negative": (["--frames", "-3"], ["'--frames'"]),
    "quality_every_zero": (["--quality-every", "0"], ["'--quality-every'"]),
    "size_zero": (["--size", "0x5"], ["'--size'"]),
    "bad_method": (["--methods", "noaa,foo"], ["'--methods'", "'foo'"]),
}


@pytest.mark.parametrize("case", sorted(BENCH_CASES))
def test_bench_bad_options(tmp_path, capsys, case):
    """`workbench bench` checks its options like `run` does: exit 2, one line, nothing written."""
    write_files(tmp_path, {"scene.toml": scene_text()})
    args, must = BENCH_CASES[case]
    out = tmp_path / "bench"
    rc = main(["bench", str(tmp_path / "scene.toml"), "--out", str(out), "--quiet", "--size", "16x12",
               "--methods", "noaa", "--frames", "1", *args])
    assert rc == 2
    check_one_line(capsys.readouterr().err, must)
    assert not out.exists()


def test_bad_input_keeps_existing_out(tmp_path, capsys):
    """An --out folder that already holds results is left byte for byte as it was."""
    write_files(tmp_path, {"scene.toml": scene_text(material="chrome")})
    out = tmp_path / "out"
    out.mkdir()
    (out / "summary.json").write_text('{"old": true}')
    (out / "frames.csv").write_text("method,frame\n")
    before = snapshot(out)
    rc = main(["run", str(tmp_path / "scene.toml"), "--out", str(out), "--quiet"])
    assert rc == 2
    check_one_line(capsys.readouterr().err, ["'objects[0].material'"])
    assert snapshot(out) == before


def test_out_is_a_file(tmp_path, capsys):
    """--out naming an existing file is refused before any work, and the file is untouched."""
    write_files(tmp_path, {"scene.toml": scene_text()})
    out = tmp_path / "out"
    out.write_text("keep me")
    rc = main(["run", str(tmp_path / "scene.toml"), "--out", str(out), "--quiet", "--size", "8x6"])
    assert rc == 2
    check_one_line(capsys.readouterr().err, ["'--out'"])
    assert out.read_text() == "keep me"


def test_degenerate_camera_mid_run(tmp_path, capsys):
    """A camera path that looks along its up vector at frame 2 fails with exit 2 after frames 0–1, writing nothing."""
    cam = 'motion = { type = "orbit", axis = [1, 0, 0], degrees_per_frame = 45 }'
    write_files(tmp_path, {"scene.toml": scene_text(camera_extra=cam)})
    out = tmp_path / "out"
    rc = main(["run", str(tmp_path / "scene.toml"), "--out", str(out), "--quiet", "--size", "16x12",
               "--frames", "3", "--gt-samples", "16", "--methods", "noaa"])
    assert rc == 2
    check_one_line(capsys.readouterr().err, ["scene.toml", "'camera.up'", "frame 2"])
    assert not out.exists()


WORKBENCH = Path(sys.executable).parent / "workbench"


@pytest.mark.skipif(not WORKBENCH.exists(), reason="the workbench command is not installed beside this Python")
@pytest.mark.parametrize("case", ["toml_syntax", "missing_mesh", "bad_method", "param_nan_amortized",
                                  "mesh_ply_polygon"])
def test_bad_input_subprocess(tmp_path, case):
    """The installed `workbench` command: exit code 2, a single stderr line, no traceback, no --out folder."""
    files, target, args, must = CASES[case]
    write_files(tmp_path, files)
    out = tmp_path / "out"
    proc = subprocess.run([str(WORKBENCH), "run", str(tmp_path / target), "--out", str(out), *args],
                          capture_output=True, text=True, timeout=120, cwd=REPO)
    assert proc.returncode == 2, proc.stderr
    check_one_line(proc.stderr, must)
    assert proc.stdout == ""  # nor anything from the libraries (Open3D's reader warnings print on their own)
    assert not out.exists()
