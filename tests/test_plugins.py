"""User methods (workbench/engine/plugins.py): the examples run from a copy outside the repository
(`workbench run --plugin`, a recording of the user method, `pytest` on the example test file with
the installed pytest plugin); a session's `plugins`; entry points; the GUI window showing a user
method's parameters and maps from its render processes; and every broken plugin as one line
naming it, exit 2, nothing written."""

from __future__ import annotations

import json
import os
import re
import shlex
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from conftest import REPO, run_on_xvfb
from workbench.cli import main

EXAMPLES = REPO / "examples"
WORKBENCH = [sys.executable, "-m", "workbench.cli"]
TINY = ["--size", "32x24", "--frames", "3", "--gt-samples", "8", "--quiet"]


@pytest.fixture(autouse=True)
def fresh_plugins():
    """Every test starts and ends with no plugin method registered (the registry is process-wide)."""
    from workbench.engine import plugins
    plugins.unload_all()
    yield
    plugins.unload_all()


@pytest.fixture(scope="module")
def copy(tmp_path_factory) -> Path:
    """examples/ copied to a temporary folder outside the repository."""
    dst = tmp_path_factory.mktemp("user") / "examples"
    shutil.copytree(EXAMPLES, dst, ignore=shutil.ignore_patterns("out", "__pycache__", ".pytest_cache"))  # as shipped
    assert REPO not in dst.resolve().parents
    return dst


def tutorial_commands() -> list[str]:
    """The command lines of examples/README.md's `<!-- run -->` blocks, in order."""
    text = (EXAMPLES / "README.md").read_text()
    blocks = re.findall(r"<!-- run -->\s*```sh\n(.*?)```", text, re.S)
    return [ln.strip() for b in blocks for ln in b.splitlines() if ln.strip()]


@pytest.fixture(scope="module")
def tutorial(copy: Path) -> dict[str, subprocess.CompletedProcess]:
    """examples/README.md followed as written, in the copy: each command line by its first words."""
    done = {}
    for line in tutorial_commands():
        argv = shlex.split(line)
        exe = {"workbench": WORKBENCH, "pytest": [sys.executable, "-m", "pytest", "-p", "no:cacheprovider"]}[argv[0]]
        p = subprocess.run(exe + argv[1:], cwd=copy, capture_output=True, text=True, timeout=600)
        assert p.returncode == 0, f"{line}\n{p.stdout[-3000:]}\n{p.stderr[-3000:]}"
        done[argv[0]] = p
    return done


def test_tutorial_steps(tutorial):
    assert [line.split()[0] for line in tutorial_commands()] == ["workbench", "workbench", "pytest"]


def test_compare_runs_the_session_with_its_plugin(copy, tutorial):
    summary = json.loads((copy / "out" / "compare" / "summary.json").read_text())
    assert list(summary["methods"]) == ["noaa", "ss4", "taa", "taa_wide", "amortized"]
    assert summary["size"] == [32, 24]


def test_run_plugin_from_a_copy_of_the_examples(copy, tutorial):
    summary = json.loads((copy / "out" / "mine" / "summary.json").read_text())
    assert list(summary["methods"]) == ["taa", "taa_wide"]
    assert summary["methods"]["taa_wide"]["psnr_mean"] != summary["methods"]["taa"]["psnr_mean"]  # its own gamma
    import zarr

    root = zarr.open_group(str(copy / "out" / "mine.zarr"), mode="r")
    assert root.attrs["session"]["session"]["plugins"] == ["../taa_wide.py"]  # travels, relative to the recording
    assert root["taa_wide/maps/change"].shape == (4, 24, 32)  # the user map is recorded like any other


def test_replay_loads_the_recorded_plugin(copy, tutorial):
    """A recording of a user method finds it again (the GUI replay reads its PARAMS and MAPS)."""
    from workbench.gui.model import view_names
    from workbench.io.recording import Recording, replay_session

    s = replay_session(Recording(copy / "out" / "mine.zarr"))
    assert s.plugins == [(copy / "taa_wide.py").resolve()]
    assert "taa_wide change" in view_names(s.methods)


def test_pytest_on_the_example_test_file(copy, tutorial):
    """The user's test file passes with the installed pytest plugin alone (no conftest in the copy)."""
    assert not (copy / "conftest.py").exists()
    out = tutorial["pytest"].stdout
    assert "3 passed" in out and "skipped" not in out, out[-2000:]


def test_requires_opencl_skips_cleanly_without_a_device(tmp_path):
    (tmp_path / "test_x.py").write_text(textwrap.dedent("""
        import pytest

        @pytest.mark.requires_opencl
        def test_needs_a_device(workbench_run):
            raise AssertionError("ran without a device")

        def test_fixture_skips_too(workbench_device):
            raise AssertionError("ran without a device")
    """))
    env = dict(os.environ, WORKBENCH_CL_DEVICE="no such device anywhere")
    p = subprocess.run([sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", "test_x.py"],
                       cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stdout[-2000:]
    assert "2 skipped" in p.stdout and "no OpenCL device" in p.stdout, p.stdout[-2000:]


def test_session_plugins_and_save(tmp_path):
    """`plugins = [...]` in a session loads the file relative to it; saving writes it back relative."""
    from workbench.engine import session as sessions
    shutil.copy(EXAMPLES / "taa_wide.py", tmp_path / "mine.py")
    shutil.copytree(EXAMPLES / "scenes", tmp_path / "scenes")
    (tmp_path / "s.toml").write_text('[session]\nversion = 1\nscene = "scenes/wall.toml"\nmethods = ["taa_wide"]\n'
                                     'plugins = ["mine.py"]\n[params.taa_wide]\ngamma = 3.0\n')
    s = sessions.load(tmp_path / "s.toml")
    assert s.plugins == [(tmp_path / "mine.py").resolve()] and s.params["taa_wide"]["gamma"] == 3.0
    (tmp_path / "sub").mkdir()
    s.save(tmp_path / "sub" / "again.toml")
    assert 'plugins = [\n    "../mine.py",\n]' in (tmp_path / "sub" / "again.toml").read_text()


def _plugin(tmp_path: Path, name: str, body: str) -> Path:
    p = tmp_path / name
    p.write_text(textwrap.dedent(body))
    return p


RENDERS = """
    import numpy as np
    from workbench.engine.methods import Method

    class Wrong(Method):
        key = "wrong"
        MAPS = ("m",)

        def _render(self, t):
            h, w = self.r.height, self.r.width
            {body}
"""
BROKEN = {
    "import error": ("import numpy\nimport not_a_module_anywhere\n", "import failed: ModuleNotFoundError: No module "
                     "named 'not_a_module_anywhere' (line 2)"),
    "syntax error": ("x = 1\ndef f(:\n", "import failed: SyntaxError: invalid syntax (line 2)"),
    "raises on import": ("raise RuntimeError('no licence')\n", "import failed: RuntimeError: no licence (line 1)"),
    "no method": ("x = 1\n", "defines no subclass of workbench.engine.methods.Method"),
    "missing key": ("from workbench.engine.methods.taa import TemporalAA\nclass Mine(TemporalAA):\n    pass\n",
                    "class Mine sets no key of its own"),
    "built-in key": ("from workbench.engine.methods.taa import TemporalAA\nclass Mine(TemporalAA):\n    key = 'noaa'\n",
                     "class Mine: key 'noaa' is a built-in method's"),
    "bad key": ("from workbench.engine.methods.taa import TemporalAA\nclass Mine(TemporalAA):\n    key = 'my method'\n",
                "key 'my method' must be"),
    "bad PARAMS": ("from workbench.engine.methods.taa import TemporalAA\nclass Mine(TemporalAA):\n    key = 'mine'\n"
                   "    PARAMS = {'a': 1}\n", "PARAMS must be a dict of name -> workbench.engine.methods.Param"),
    "no _render": ("from workbench.engine.methods import Method\nclass Mine(Method):\n    key = 'mine'\n",
                   "class Mine does not implement _render"),
}


@pytest.mark.parametrize("case", sorted(BROKEN))
def test_broken_plugin_is_one_line_naming_it(tmp_path, capsys, case):
    body, want = BROKEN[case]
    p = _plugin(tmp_path, "broken.py", body)
    out = tmp_path / "out"
    rc = main(["run", str(EXAMPLES / "scenes" / "wall.toml"), "--plugin", str(p), "--out", str(out), *TINY])
    err = capsys.readouterr().err
    assert rc == 2
    assert err.count("\n") == 1 and "Traceback" not in err, err
    assert err.startswith(f"workbench: error: {p.resolve()}: ") and want in err, err
    assert not out.exists()


@pytest.mark.parametrize("body, want", [
    ("return np.zeros((h, w, 4), np.float32), np.ones((h, w)), {}",
     "method 'wrong' frame 0: colour has shape (24, 32, 4), expected (24, 32, 3)"),
    ("return np.full((h, w, 3), np.nan, np.float32), np.ones((h, w)), {}",
     "method 'wrong' frame 0: colour holds NaN or infinite values"),
    ("return np.zeros((h, w, 3)), np.ones((h, w)), {'other': np.zeros((h, w))}",
     "method 'wrong' frame 0: map 'other' is not in the class's MAPS ('m',)"),
    ("return np.zeros((h, w, 3)), np.ones((h, w)), {'m': np.zeros(h * w)}",
     f"method 'wrong' frame 0: map 'm' has shape ({24 * 32},), expected (24, 32)"),
    ("return {}[t]", "method 'wrong' frame 0 raised KeyError: 0 (line 11)"),
])
def test_wrong_outputs_are_one_line_and_nothing_is_written(tmp_path, capsys, body, want):
    p = _plugin(tmp_path, "wrong.py", RENDERS.format(body=body))
    out, rec = tmp_path / "out", tmp_path / "rec.zarr"
    rc = main(["run", str(EXAMPLES / "scenes" / "wall.toml"), "--plugin", str(p), "--methods", "noaa,wrong",
               "--out", str(out), "--record", str(rec), *TINY])
    err = capsys.readouterr().err
    assert rc == 2, err
    assert err == f"workbench: error: {p.resolve()}: {want}\n"
    assert not out.exists() and not rec.exists()  # the recording it broke is removed


def test_missing_plugin_files_name_the_option_or_the_session(tmp_path, capsys):
    rc = main(["devices", "--plugin", str(tmp_path / "nope.py")])
    assert rc == 2 and capsys.readouterr().err == (f"workbench: error: field '--plugin': plugin file "
                                                   f"'{tmp_path / 'nope.py'}' not found\n")
    shutil.copytree(EXAMPLES / "scenes", tmp_path / "scenes")
    (tmp_path / "s.toml").write_text('[session]\nversion = 1\nscene = "scenes/wall.toml"\nplugins = ["gone.py"]\n')
    rc = main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"), *TINY])
    assert rc == 2 and capsys.readouterr().err == (f"workbench: error: {tmp_path / 's.toml'}: field "
                                                   f"'session.plugins': plugin file '{tmp_path / 'gone.py'}' not "
                                                   f"found\n")
    (tmp_path / "s.toml").write_text('[session]\nversion = 1\nscene = "scenes/wall.toml"\nplugins = "x.py"\n')
    rc = main(["run", str(tmp_path / "s.toml"), "--out", str(tmp_path / "o"), *TINY])
    assert rc == 2 and "field 'session.plugins': must be a list of Python file paths" in capsys.readouterr().err


def test_two_plugins_with_one_key(tmp_path, capsys):
    a = _plugin(tmp_path, "a.py", "from workbench.engine.methods.noaa import NoAA\nclass A(NoAA):\n    key = 'same'\n")
    b = _plugin(tmp_path, "b.py", "from workbench.engine.methods.noaa import NoAA\nclass B(NoAA):\n    key = 'same'\n")
    rc = main(["devices", "--plugin", str(a), "--plugin", str(b)])
    assert rc == 2
    assert capsys.readouterr().err == (f"workbench: error: {b.resolve()}: class B: key 'same' is already defined by "
                                       f"{a.resolve()}\n")


def _dist(site: Path, value: str, module: str) -> None:
    """An installed distribution (as pip leaves it) with one entry point in our group."""
    (site / "userpkg").mkdir(parents=True)
    (site / "userpkg" / "__init__.py").write_text(module)
    info = site / "userpkg-0.1.dist-info"
    info.mkdir()
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: userpkg\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(f"[amortized_workbench.methods]\nmine = {value}\n")


def test_entry_point_method_is_found_by_key(tmp_path, monkeypatch):
    from workbench.core.scene import Scene
    from workbench.engine.loop import run
    from workbench.engine.methods import method_class
    from workbench.engine.session import Session

    _dist(tmp_path, "userpkg:Half", textwrap.dedent("""
        from workbench.engine.methods.noaa import NoAA

        class Half(NoAA):
            key = "half"

            def _render(self, t):
                color, evals, maps = super()._render(t)
                return color * 0.5, evals, maps
    """))
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "userpkg", raising=False)
    cls, _ = method_class("half")  # loaded on first need
    assert cls.__name__ == "Half"
    s = Session(scene=Scene.load(EXAMPLES / "scenes" / "wall.toml"), size=(32, 24), frames=1, gt_samples=4,
                methods=["noaa", "half"])
    res = run(s, progress=False)
    import numpy as np

    assert np.allclose(res.showcase["half"], res.showcase["noaa"] * 0.5)


def test_broken_entry_point_names_it(tmp_path, monkeypatch, capsys):
    _dist(tmp_path, "userpkg:Nothing", "raise ImportError('missing CUDA')\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, "userpkg", raising=False)
    rc = main(["run", str(EXAMPLES / "scenes" / "wall.toml"), "--out", str(tmp_path / "o"), *TINY])
    assert rc == 2
    assert capsys.readouterr().err == ("workbench: error: plugin entry point 'mine = userpkg:Nothing' of 'userpkg': "
                                       "import failed: ImportError: missing CUDA (__init__.py:1)\n")


def test_window_shows_the_user_methods_params_and_maps(copy, tmp_path):
    """The real window (Xvfb) on the example session: the panel has taa_wide's gamma at its
    default, and its render process (spawned: it loads the plugin itself) fills the change view."""
    script = textwrap.dedent(f"""
        import json, sys
        from PySide6 import QtWidgets
        from workbench.engine import session as sessions
        from workbench.gui.window import WorkbenchWindow

        app = QtWidgets.QApplication([])
        s = sessions.load({str(copy / 'session.toml')!r})
        s.size, s.frames, s.gt_samples, s.methods = (32, 24), 3, 4, ["noaa", "taa_wide"]
        w = WorkbenchWindow(s)
        w.show()
        import time
        t0 = time.time()
        while not w.model.ready(0) and not w.model.errors and time.time() - t0 < 120:
            app.processEvents()
            time.sleep(0.02)
        img = w.model.images(0)
        gamma = w.panel.widgets[("taa_wide", "gamma")].value()
        print(json.dumps({{"views": w.model.view_names(), "gamma": gamma,
                           "change": img["taa_wide change"][0] is not None, "errors": w.model.errors}}))
        w.close()
    """)
    out = run_on_xvfb(script, tmp_path)
    got = json.loads(out.strip().splitlines()[-1])
    assert got["errors"] == []
    assert "taa_wide change" in got["views"] and "taa_wide fail" in got["views"]
    assert got["gamma"] == 2.5 and got["change"]


def test_bench_and_dask_specs_carry_the_plugin(tmp_path, capsys):
    """The bench table has the user method's row; a Dask worker's session (rebuilt from the spec
    the client sends) imports the plugin file itself."""
    from workbench.engine import plugins
    from workbench.engine.session import load
    from workbench.scale.distributed import session_from_spec, session_spec

    out = tmp_path / "bench"
    rc = main(["bench", str(EXAMPLES / "session.toml"), "--methods", "noaa,taa_wide", "--repeats", "1", "--no-sweep",
               "--size", "32x24", "--frames", "2", "--gt-samples", "4", "--out", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert any(line.startswith("session,taa_wide,") or ",taa_wide," in line
               for line in (out / "bench.csv").read_text().splitlines())
    spec = session_spec(load(EXAMPLES / "session.toml"))
    plugins.unload_all()  # as a fresh worker process
    s = session_from_spec(spec)
    assert s.plugins == [(EXAMPLES / "taa_wide.py").resolve()] and "taa_wide" in plugins.SOURCES


def test_replay_without_the_plugin_file(copy, tutorial, tmp_path, capsys):
    """Moved away from its plugin file, a recording still replays headless (nothing re-rendered);
    the GUI replay, which needs the method's MAPS, says which file is missing."""
    shutil.copytree(copy / "out" / "mine.zarr", tmp_path / "out" / "mine.zarr")
    rc = main(["replay", str(tmp_path / "out" / "mine.zarr"), "--out", str(tmp_path / "rep"), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert json.loads((tmp_path / "rep" / "summary.json").read_text())["methods"]["taa_wide"]["psnr_mean"] > 0
    rc = main(["replay", str(tmp_path / "out" / "mine.zarr"), "--screenshot", str(tmp_path / "s.png")])
    err = capsys.readouterr().err
    assert rc == 2 and err.count("\n") == 1 and not (tmp_path / "s.png").exists(), err
    assert "unknown method 'taa_wide'" in err and f"the recording's plugin file '{tmp_path / 'taa_wide.py'}' is not " \
        "there (give it with --plugin)" in err, err
