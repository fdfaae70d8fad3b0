"""Scale-out on Dask (issue 8): a 2-worker LocalCluster (worker processes, each with its own PoCL
context) gives the same ground truth and the same run as one process, survives a worker killed
mid-run, and a scheduler that does not answer is a one-line error within seconds."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import BRICK_PAN, SMALL, renderer
from workbench.core.errors import WorkbenchError
from workbench.engine.groundtruth import GroundTruth
from workbench.scale import distributed

GT_SAMPLES = 16


@pytest.fixture(scope="module")
def cluster():
    """Two worker processes, one thread each (what `--scheduler local` starts on this 2-core machine)."""
    client = distributed.local_client(2)
    client.wait_for_workers(2, timeout=120)
    yield client
    client.close()


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh ground-truth cache per test (the client writes it; workers write nothing)."""
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path / "cache"))
    return tmp_path / "cache"


def small_session(samples: int = GT_SAMPLES):
    from workbench.engine import session as sessions
    s = sessions.load(BRICK_PAN)
    s.size, s.gt_samples = SMALL, samples
    return s


def local_groundtruth(s, gpu, frames) -> dict[int, np.ndarray]:
    r = renderer(s.scene, s.size, gpu)
    return {t: GroundTruth(r, samples=s.gt_samples, seed=s.seed, cache=False).compute(t) for t in frames}


def test_groundtruth_on_cluster_is_identical(cluster, cache, gpu):
    """Ground truth computed by 2 worker processes is bit-identical to one process, lands in the cache."""
    s = small_session()
    frames = [0, 1, 2, 3]
    ms = distributed.groundtruth_frames(s, frames, cluster, progress=False)
    assert sorted(ms) == frames and all(v > 0 for v in ms.values())
    built = cluster.run(lambda: len(__import__("workbench.scale.distributed", fromlist=["_"])._WORKER))
    assert len(built) == 2 and all(n >= 1 for n in built.values()), built  # both processes took frames
    gt = GroundTruth(renderer(s.scene, s.size, gpu), samples=s.gt_samples, seed=s.seed)
    local = local_groundtruth(s, gpu, frames)
    for t in frames:
        assert gt.path(t).parent == cache / "groundtruth"
        remote = np.load(gt.path(t))
        assert remote.shape == (SMALL[1], SMALL[0], 3) and remote.dtype == np.float32
        assert np.array_equal(remote, local[t]), f"frame {t} differs"
    assert not np.array_equal(local[0], local[1])  # the frames differ: the comparison can fail
    assert distributed.groundtruth_frames(s, frames, cluster, progress=False) == {}  # cached: nothing sent


def test_run_with_cluster_matches_local(cluster, cache, gpu, monkeypatch, tmp_path):
    """run(farm=DaskFarm(client)) (ground truth and the jittered α sweep as tasks) reports what the local run does."""
    from workbench.engine.loop import run
    from workbench.scale.distributed import DaskFarm

    def session():
        s = small_session()
        s.frames, s.quality_every, s.methods = 4, 2, ["noaa", "jittered"]
        return s

    remote = run(session(), progress=False, sweep_jittered=True, farm=DaskFarm(cluster)).summary()
    monkeypatch.setenv("WORKBENCH_CACHE", str(tmp_path / "other-cache"))  # the local run computes its own
    local = run(session(), progress=False, sweep_jittered=True).summary()
    assert remote["jittered_sweep"] == local["jittered_sweep"]
    for key in ("noaa", "jittered"):
        assert remote["methods"][key]["psnr_mean"] == local["methods"][key]["psnr_mean"]
        assert remote["methods"][key]["params"] == local["methods"][key]["params"]


def test_farmed_out_settings_match_interleaved(cluster, cache):
    """distributed.run_settings (one task per bench setting) gives the quality of the interleaved local run."""
    from workbench.engine.loop import run

    s = small_session()
    s.frames, s.quality_every = 4, 2
    sets = [("noaa", "noaa", {}), ("amortized", "amortized", {}), ("amortized tau_b=0.3", "amortized", {"tau_b": 0.3})]
    remote = distributed.run_settings(s, sets, cluster, progress=False)
    local = run(s, progress=False, settings=sets, flicker_pairs=True)
    assert [(r.method, r.frame) for r in remote.rows] == [(r.method, r.frame) for r in local.rows]
    for a, b in zip(remote.rows, local.rows):
        assert (a.psnr, a.ssim, a.flicker, a.evals_mean) == (b.psnr, b.ssim, b.flicker, b.evals_mean), a.method
    assert remote.state_bytes == local.state_bytes
    assert (remote.device_type, remote.build_options, remote.lanes) == (local.device_type, local.build_options,
                                                                         local.lanes)
    assert remote.lanes in (1, 8)
    assert remote.build_options is not None and remote.device_type in {"CPU", "GPU", "accelerator", "custom"}
    m = remote.summary()["methods"]
    assert m.keys() == local.summary()["methods"].keys()
    assert m["noaa"]["psnr_mean"] != m["amortized"]["psnr_mean"]  # settings differ: the comparison can fail


def test_workers_of_another_version_are_refused(cluster, monkeypatch):
    """Connecting to workers whose package or kernels differ from the client's is a clear error."""
    distributed.check_workers(cluster)  # same checkout: accepted
    import importlib.metadata

    monkeypatch.setattr(importlib.metadata, "version", lambda name: "0.0.0")  # this process only, not the workers
    with pytest.raises(WorkbenchError, match="install the same version"):
        distributed.check_workers(cluster)


def test_cli_uses_an_existing_scheduler(cluster, cache, tmp_path, capsys):
    """`workbench run --scheduler ADDRESS` connects, checks the workers' version, writes the same files."""
    from workbench.cli import main

    out = tmp_path / "out"
    rc = main(["run", str(BRICK_PAN), "--size", "64x48", "--frames", "2", "--methods", "noaa", "--quality-every", "1",
               "--gt-samples", str(GT_SAMPLES), "--scheduler", cluster.scheduler.address, "--out", str(out), "--quiet"])
    assert rc == 0, capsys.readouterr().err
    assert (out / "summary.json").exists() and (out / "frames.csv").exists()
    assert len(list((cache / "groundtruth").glob("*.npy"))) == 2


def test_bad_scheduler_address_fails_fast(tmp_path):
    """An address nobody listens on: exit 2, one line naming --scheduler, nothing written, in seconds."""
    out = tmp_path / "out"
    t0 = time.monotonic()
    p = subprocess.run([sys.executable, "-m", "workbench.cli", "run", str(BRICK_PAN), "--size", "64x48",
                        "--scheduler", "tcp://127.0.0.1:1", "--out", str(out), "--quiet"],
                       capture_output=True, text=True, timeout=60, check=False)
    took = time.monotonic() - t0
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "--scheduler" in lines[0] and "tcp://127.0.0.1:1" in lines[0], p.stderr
    assert not out.exists()
    assert took < distributed.CONNECT_TIMEOUT_S + 15, took


def test_scheduler_from_environment(monkeypatch):
    """$WORKBENCH_SCHEDULER is used when --scheduler is not given, and named in the error; unset: no client."""
    monkeypatch.delenv(distributed.ENV_SCHEDULER, raising=False)
    assert distributed.client_for(None) is None
    monkeypatch.setenv(distributed.ENV_SCHEDULER, "no-port-here")
    with pytest.raises(WorkbenchError, match=distributed.ENV_SCHEDULER):
        distributed.client_for(None, timeout=1)
    t0 = time.monotonic()
    monkeypatch.setenv(distributed.ENV_SCHEDULER, "tcp://127.0.0.1:1")
    with pytest.raises(WorkbenchError, match="cannot reach"):
        distributed.client_for(None, timeout=1)
    # Fails fast, not after distributed's default timeouts; not a timing bar: on a loaded machine
    # the client's IO loop alone may take its full 10 s to start.
    assert time.monotonic() - t0 < 30


def test_a_failed_client_is_freed_at_once(monkeypatch):
    """A Client whose connection failed is freed inside client_for, not by some later garbage
    collection: its __del__ closes it, and run inside another Client's start (which holds
    distributed's class-wide LoopRunner lock that close() takes too) that deadlocks."""
    import gc

    from distributed import Client

    def alive() -> int:
        return sum(isinstance(o, Client) for o in gc.get_objects())

    gc.collect()
    before = alive()
    gc.disable()  # no collection but client_for's own between the failure and the count
    try:
        for address in ("no-port-here", "tcp://127.0.0.1:1"):
            with pytest.raises(WorkbenchError, match="cannot reach"):
                distributed.client_for(address, timeout=1)
            assert alive() == before, address
    finally:
        gc.enable()


def test_worker_killed_mid_run(cluster, cache, gpu):
    """SIGKILL a worker while it runs a frame: its task is rerun elsewhere, the frames reported done
    are kept, and every frame ends complete and identical to one process."""
    # 512 samples: about a second a frame even on an idle machine (64 took ~0.1 s idle, and then
    # every frame could finish between two progress reports, leaving no busy worker to kill).
    s = small_session(samples=512)
    frames = list(range(8))
    gt = GroundTruth(renderer(s.scene, s.size, gpu), samples=s.gt_samples, seed=s.seed)
    pids = cluster.run(os.getpid)
    killed: dict[str, object] = {}
    seen: list[distributed.TaskCounts] = []

    def on_progress(c: distributed.TaskCounts) -> None:
        seen.append(distributed.TaskCounts(**vars(c)))
        if killed or c.done < 1 or c.running < 1:
            return
        busy = [addr for addr, keys in cluster.processing().items() if keys and addr in pids]
        if busy:
            killed["done"] = {t: gt.path(t).read_bytes() for t in frames if gt.cached(t)}
            killed["busy"] = len(cluster.processing()[busy[0]])
            os.kill(pids[busy[0]], signal.SIGKILL)

    ms = distributed.groundtruth_frames(s, frames, cluster, progress=False, on_progress=on_progress)
    assert killed, "no worker was busy to kill"
    assert sorted(ms) == frames
    final = seen[-1]
    assert (final.done, final.failed, final.total) == (8, 0, 8)
    assert final.retried >= 1, "the killed worker's task was not rerun"
    for t, data in killed["done"].items():  # reported done before the kill: untouched
        assert gt.path(t).read_bytes() == data
    local = local_groundtruth(s, gpu, frames)
    for t in frames:
        assert np.array_equal(np.load(gt.path(t)), local[t]), f"frame {t} differs"
