"""OpenCL devices (issue 16, item 3): `workbench devices` lists them; a device that is missing, on
which a kernel does not build, or that fails at run time is one line naming the device, exit 2,
nothing written; every command that renders takes `--device`.

All on the real PoCL device; a broken kernel is a real compile of a real (broken) file.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from conftest import BRICK_PAN, REPO
from workbench.cli import main
from workbench.gpu import context

TINY_RUN = ["--size", "32x24", "--frames", "1", "--gt-samples", "4", "--methods", "noaa", "--quiet"]
STRESS = REPO / "sessions" / "stress" / "empty_frame.toml"


def one_line(err: str, *must: str) -> str:
    assert "Traceback" not in err
    lines = err.strip("\n").split("\n")
    assert len(lines) == 1, err
    assert lines[0].startswith("workbench: error: "), lines[0]
    for s in must:
        assert s in lines[0], f"{s!r} not in {lines[0]!r}"
    return lines[0]


def files_under(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_devices_lists_the_default_device(capsys, gpu):
    """`workbench devices` names every device with the string --device takes, and marks the default."""
    assert main(["devices"]) == 0
    out = capsys.readouterr().out
    infos = context.devices()
    assert infos and all(f"--device '{i.spec}'" in out for i in infos)
    assert gpu.info.spec in out and "<- default" in out
    assert len({i.spec for i in infos}) == len(infos), "every listed name is unique"
    line = next(ln for ln in out.splitlines() if gpu.info.spec in ln)
    assert gpu.info.type in line and "compute units" in line


# Every command that renders, with what it needs to get as far as opening the device.
RENDERING = {
    "run": ["run", str(BRICK_PAN), *TINY_RUN],
    "bench": ["bench", str(BRICK_PAN), *TINY_RUN],
    "gui": ["gui", str(BRICK_PAN), "--size", "32x24", "--frames", "1", "--screenshot", "{out}/gui.png"],
    "figures": ["figures", "--only", "fig8", "--quick", "--quiet"],
    "stability": ["stability", str(STRESS), "--size", "32x24", "--frames", "2", "--gt-samples", "4",
                  "--methods", "noaa", "--quiet"],
    "run --verify": ["run", str(BRICK_PAN), *TINY_RUN, "--verify", "{out}/../nothere.zarr"],
}


@pytest.mark.parametrize("command", sorted(RENDERING))
def test_missing_device_flag(tmp_path, capsys, command):
    """--device no-such-device on every rendering command: one line naming it and the flag, exit 2, nothing written."""
    out = tmp_path / "out"
    args = [a.replace("{out}", str(out)) for a in RENDERING[command]]
    if command != "gui":
        args += ["--out", str(out)]
    assert main([*args, "--device", "no-such-device"]) == 2
    one_line(capsys.readouterr().err, "'--device'", "no-such-device", "available:")
    assert not out.exists() and files_under(tmp_path) == []


@pytest.mark.parametrize("command", ["run", "bench", "stability"])
def test_missing_device_environment(tmp_path, capsys, monkeypatch, command):
    """$WORKBENCH_CL_DEVICE naming no device: the same one line, naming the variable and the device."""
    monkeypatch.setenv("WORKBENCH_CL_DEVICE", "no-such-device")
    out = tmp_path / "out"
    assert main([*RENDERING[command], "--out", str(out)]) == 2
    one_line(capsys.readouterr().err, "'WORKBENCH_CL_DEVICE'", "no-such-device")
    assert not out.exists()


def test_missing_device_command_line(tmp_path):
    """The installed command, as a user types it: exit 2, one line, no traceback (it was a GpuError traceback)."""
    exe = Path(sys.executable).parent / "workbench"
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "workbench.cli"]
    env = {**__import__("os").environ, "WORKBENCH_CL_DEVICE": "no-such-device"}
    proc = subprocess.run([*cmd, "run", str(BRICK_PAN), *TINY_RUN, "--out", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    assert proc.returncode == 2, proc.stderr
    one_line(proc.stderr, "no-such-device", "WORKBENCH_CL_DEVICE")
    assert files_under(tmp_path) == []


def test_device_flag_picks_the_device(tmp_path, gpu):
    """--device with the listed name, or a unique part of it, renders on that device (summary.json says so)."""
    import json

    specs = [i.spec.lower() for i in context.devices()]
    parts = [p.upper() for p in gpu.info.name.split("-") if sum(p.lower() in s for s in specs) == 1]
    assert parts, f"no part of {gpu.info.name!r} names it alone among {specs}"
    for spec in (gpu.info.spec, parts[0]):
        out = tmp_path / spec.replace(" ", "_").replace(":", "")
        assert main(["run", str(BRICK_PAN), *TINY_RUN, "--device", spec, "--out", str(out)]) == 0
        assert json.loads((out / "summary.json").read_text())["device"] == gpu.device_name


def test_ambiguous_or_empty_device_names():
    """A part of a name that matches no device, or every device when there are several, is an error naming it;
    an exact name always wins."""
    infos = context.devices()
    assert context._pick(infos[0].spec) == infos[0]
    with pytest.raises(context.GpuError, match="no OpenCL device matches 'zz-no-such'"):
        context._pick("zz-no-such")
    if len(infos) > 1 and all(":" in i.spec for i in infos):
        with pytest.raises(context.GpuError, match=f"matches {len(infos)} OpenCL devices"):
            context._pick(":")


def test_kernel_that_does_not_build(tmp_path, capsys, monkeypatch):
    """A kernel that fails to compile: one line naming the device, the file and the compiler's first error;
    the whole build log stays on the exception. Through the command: exit 2, nothing written."""
    shaders = tmp_path / "shaders"
    shutil.copytree(context.SHADER_DIR, shaders)
    src = (shaders / "surface.cl").read_text()
    (shaders / "surface.cl").write_text(src.replace("__kernel", "__kernel_typo", 1))
    monkeypatch.setattr(context, "SHADER_DIR", shaders)
    g = context.GpuContext()
    with pytest.raises(context.GpuError) as exc:
        g.program("surface.cl")
    msg = str(exc.value)
    assert "\n" not in msg and g.info.spec in msg and "building shaders/surface.cl failed" in msg
    assert "error" in msg and "surface.cl:" in msg and "Build on" in exc.value.log
    monkeypatch.setattr(context, "_DEFAULT", None)  # a fresh process-wide context for the command, restored after
    out = tmp_path / "out"
    assert main(["run", str(BRICK_PAN), *TINY_RUN, "--out", str(out)]) == 2
    one_line(capsys.readouterr().err, g.info.spec, "building shaders/surface.cl failed")
    assert not out.exists()


def test_bad_build_options(tmp_path, capsys, monkeypatch):
    """$WORKBENCH_CL_OPTIONS the compiler refuses: one line naming the device, exit 2."""
    monkeypatch.setenv("WORKBENCH_CL_OPTIONS", "-cl-no-such-option")
    monkeypatch.setattr(context, "_DEFAULT", context._DEFAULT)  # restored after: the command replaces it
    out = tmp_path / "out"
    assert main(["run", str(BRICK_PAN), *TINY_RUN, "--out", str(out)]) == 2
    one_line(capsys.readouterr().err, "OpenCL device '", "building shaders/", "-cl-no-such-option")
    assert not out.exists()


def test_summary_names_device_type_and_build_options(tmp_path, monkeypatch, gpu):
    """summary.json says which OpenCL device type the run used and every build option its kernels got:
    the device's exactness option, then $WORKBENCH_CL_OPTIONS (which `device` names too)."""
    import json

    monkeypatch.setenv("WORKBENCH_CL_OPTIONS", "-cl-mad-enable")
    monkeypatch.setattr(context, "_DEFAULT", context._DEFAULT)  # restored after: the command replaces it
    out = tmp_path / "out"
    assert main(["run", str(BRICK_PAN), *TINY_RUN, "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["device_type"] == gpu.info.type and s["device"].endswith("(-cl-mad-enable)")
    assert s["build_options"] == context.exactness_options(gpu.device) + ["-cl-mad-enable"]
    if "portable" in gpu.info.platform.lower():  # PoCL: a CPU device that rounds division and sqrt correctly
        assert s["device_type"] == "CPU" and s["build_options"][0] == context.CORRECT_DIVIDE_SQRT


def test_failure_at_run_time(gpu):
    """A launch the device refuses (a work-group larger than it allows) is a GpuError naming the device,
    and the command turns any OpenCL error into that one line."""
    from workbench.cli import _device_failure

    k = gpu.kernel("accumulate.cl", "accumulate")
    acc = gpu.zeros((4, 4), np.float32)
    too_big = int(gpu.device.max_work_group_size) * 2
    with pytest.raises(context.GpuError) as exc:
        gpu.run("test", k, (too_big,), acc, np.int32(1), np.float32(1.0), acc, np.int32(4), local_size=(too_big,))
    assert str(exc.value).startswith(f"OpenCL device '{gpu.info.spec}' failed: ") and "\n" not in str(exc.value)
    import pyopencl as cl

    try:  # the same refusal straight from pyopencl, as a method's own call would see it
        k(gpu.queue, (too_big,), (too_big,), acc.data, np.int32(1), np.float32(1.0), acc.data, np.int32(4))
        gpu.queue.finish()
    except cl.Error as raw:
        line = _device_failure(raw)
        assert line is not None and gpu.info.spec in line and "\n" not in line
    else:
        pytest.fail("the device accepted a work-group twice its limit")
    assert _device_failure(ValueError("not OpenCL")) is None


def test_device_flag_reaches_child_processes(gpu, monkeypatch):
    """--device is put into $WORKBENCH_CL_DEVICE (exactly), so processes a command starts open the same device."""
    import os

    monkeypatch.delenv("WORKBENCH_CL_DEVICE", raising=False)
    monkeypatch.setattr(context, "_DEFAULT", context._DEFAULT)
    g = context.use_device(gpu.info.name)
    assert g is gpu, "the same device: the process-wide context is kept (programs stay built)"
    assert os.environ["WORKBENCH_CL_DEVICE"] == gpu.info.spec


DIVIDE_SQRT = """
__kernel void divide_sqrt(__global const float* a, __global const float* b, __global float* q, __global float* r) {
    int i = get_global_id(0);
    q[i] = a[i] / b[i];
    r[i] = sqrt(a[i]);
}
"""


def test_programs_get_correctly_rounded_divide_and_sqrt(gpu):
    """Every program is built with -cl-fp32-correctly-rounded-divide-sqrt where the device reports
    CL_FP_CORRECTLY_ROUNDED_DIVIDE_SQRT (the bit-exact kernel tests assume IEEE division), and
    $WORKBENCH_CL_OPTIONS still follows it. With those options, float32 division and sqrt on the
    device are NumPy's (IEEE) bit for bit on values spread over the whole float range."""
    import pyopencl as cl

    supported = bool(gpu.device.single_fp_config & cl.device_fp_config.CORRECTLY_ROUNDED_DIVIDE_SQRT)
    assert (context.CORRECT_DIVIDE_SQRT in gpu.build_options) == supported
    assert context.exactness_options(gpu.device) == ([context.CORRECT_DIVIDE_SQRT] if supported else [])
    built = gpu.program("accumulate.cl").get_build_info(gpu.device, cl.program_build_info.OPTIONS).split()
    assert (context.CORRECT_DIVIDE_SQRT in built) == supported
    extra = context.GpuContext(gpu.info.spec, options="-cl-mad-enable")
    assert extra.build_options == context.exactness_options(gpu.device) + ["-cl-mad-enable"]
    built = extra.program("accumulate.cl").get_build_info(extra.device, cl.program_build_info.OPTIONS).split()
    assert "-cl-mad-enable" in built and (context.CORRECT_DIVIDE_SQRT in built) == supported
    if not supported:
        pytest.skip(f"{gpu.info.spec} does not offer correctly rounded divide and sqrt")
    rng = np.random.default_rng(18)
    n = 1 << 16
    a = (rng.uniform(0.5, 1.0, n) * 2.0 ** rng.integers(-126, 127, n)).astype(np.float32)
    b = (rng.uniform(0.5, 1.0, n) * 2.0 ** rng.integers(-60, 60, n)).astype(np.float32)
    k = cl.Kernel(cl.Program(gpu.ctx, DIVIDE_SQRT).build(options=gpu.build_options), "divide_sqrt")
    d_a, d_b, d_q, d_r = gpu.to_device(a), gpu.to_device(b), gpu.empty((n,), np.float32), gpu.empty((n,), np.float32)
    k(gpu.queue, (n,), None, d_a.data, d_b.data, d_q.data, d_r.data)
    with np.errstate(over="ignore", under="ignore"):
        want_q, want_r = a / b, np.sqrt(a)
    assert np.array_equal(d_q.get().view(np.uint32), want_q.view(np.uint32))
    assert np.array_equal(d_r.get().view(np.uint32), want_r.view(np.uint32))


def test_a_device_that_builds_nothing_is_listed_with_why_and_not_picked(capsys, monkeypatch, gpu):
    """A device whose compiler fails on every kernel (the pyopencl wheel's PoCL 3.0 on a CPU its
    LLVM 14 does not know) is listed with the reason, and neither the default nor a per-device
    test target; the usable device stays the default even when the broken one comes first."""
    import dataclasses

    import conftest
    from workbench.engine import devices as engine_devices

    assert context.build_problem(gpu.info.device) == "", "the device the tests run on builds kernels"
    broken = dataclasses.replace(gpu.info, spec=gpu.info.spec + " (old LLVM)",
                                 problem="error: unknown target CPU 'generic'")
    infos = [broken, gpu.info]
    assert context.default_device(infos) is gpu.info
    assert context.default_device([broken]) is broken, "with nothing usable the first is opened (and says why)"
    monkeypatch.delenv(context.ENV, raising=False)  # set by earlier tests' --device
    monkeypatch.setattr(engine_devices, "devices", lambda: infos)
    monkeypatch.setattr(context, "devices", lambda: infos)
    assert main(["devices"]) == 0
    out = capsys.readouterr().out
    line = next(ln for ln in out.splitlines() if broken.spec in ln)
    assert "[cannot build kernels: error: unknown target CPU 'generic']" in line and "<- default" not in line
    assert "<- default" in next(ln for ln in out.splitlines() if f"'{gpu.info.spec}'" in ln)
    assert all(spec != broken.spec for spec, _ in conftest.device_lanes())
