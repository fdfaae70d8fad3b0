"""Scale-out on Dask (`dask.distributed`): ground-truth frames and sweep settings as tasks.

Every frame is a pure function of the session and the frame index (SPEC §3), so a ground-truth
frame is one task, and so is one whole method run of a sweep setting. Without a scheduler
(`--scheduler` or $WORKBENCH_SCHEDULER) nothing here runs and a run stays in one process.

What travels: a plain session spec (the scene's file data, its file name, the run settings),
never live objects; each worker process parses it once and keeps the Session and its Renderer
(OpenCL context, kernels, Open3D meshes) in `_WORKER` for every later task of that session.

Where results land: every task returns its result to the client, and the client writes the
ground-truth cache (GroundTruth.store: temp file, then os.replace) as each task completes.
Workers write nothing, so they need no shared filesystem. A task that raises is retried
(`RETRIES`); a task whose worker dies is rescheduled by Dask (up to its `allowed-failures`,
3 by default); a finished result is fetched and released at once, so a later worker death
cannot cost a frame that was reported done.
"""

from __future__ import annotations

import gc
import hashlib
import importlib.metadata
import json
import os
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from workbench.core.errors import WorkbenchError
from workbench.engine.devices import SHADER_DIR

ENV_SCHEDULER = "WORKBENCH_SCHEDULER"
CONNECT_TIMEOUT_S = 5.0  # a scheduler that does not answer in this long is reported, not waited for
RETRIES = 2  # re-runs of a task that raised, on any worker
POLL_S = 0.25  # progress refresh


# {{{ connecting


def client_for(scheduler: str | None, timeout: float = CONNECT_TIMEOUT_S):
    """The Dask client for `--scheduler` (or $WORKBENCH_SCHEDULER); None means run in this process.

    "local" starts a LocalCluster sized to this machine (a worker process per core, one thread
    each: every worker has its own OpenCL context and PoCL already uses every core it is given).
    Anything else is a scheduler address (tcp://host:8786); one that does not answer within
    `timeout` seconds is a WorkbenchError naming the option.
    """
    where = "--scheduler"
    if scheduler is None:
        scheduler = os.environ.get(ENV_SCHEDULER) or None
        where = ENV_SCHEDULER
    if scheduler is None:
        return None
    from distributed import Client

    if scheduler == "local":
        return local_client()
    try:
        client = Client(scheduler, timeout=timeout, set_as_default=False)
    except Exception as exc:  # no answer (OSError, TimeoutError), a bad address, or distributed's own assert
        # when its IO-loop thread does not start within 10 s (a loaded machine): one line either way
        why = str(exc).strip() or f"{type(exc).__name__} while starting the client"
    else:
        check_workers(client, where)
        return client
    # The half-built Client lives on in the failed constructor's frames. Left to a later garbage
    # collection, its __del__ may run inside another Client's start, which holds distributed's
    # class-wide, non-reentrant LoopRunner lock that close() takes too: a deadlock (one CI run hung
    # so). The traceback is gone now (outside the except block), so collect it here, lock-free.
    gc.collect()
    raise WorkbenchError(f"cannot reach the Dask scheduler '{scheduler}': {why}", field=where)


def local_client(n_workers: int | None = None, env: dict[str, str] | None = None):
    """A client owning a LocalCluster of worker processes (closed with the client).

    `env` is set in each worker process before it imports anything (e.g. POCL_MAX_PTHREAD_COUNT).
    """
    from distributed import Client

    return Client(n_workers=n_workers or os.cpu_count() or 2, threads_per_worker=1, processes=True,
                  dashboard_address="127.0.0.1:0", env=env or {}, set_as_default=False)  # any free port: no clash


def code_version() -> tuple[str, str]:
    """(package version, digest of every kernel source): workers must match the client's."""
    h = hashlib.sha256()
    for p in sorted(SHADER_DIR.rglob("*.cl")):
        h.update(p.relative_to(SHADER_DIR).as_posix().encode() + b"\0" + p.read_bytes())
    return importlib.metadata.version("amortized-workbench"), h.hexdigest()[:12]


def check_workers(client, where: str = "--scheduler") -> None:
    """Every connected worker runs this package at the same version and kernels (else one clear error)."""
    try:
        seen = client.run(code_version)
    except Exception as exc:  # a worker without the package cannot even unpickle the check
        raise WorkbenchError(f"a Dask worker cannot run the workbench ({type(exc).__name__}: {exc}); "
                             "install this package on every worker", field=where) from None
    mine = code_version()
    bad = {addr: v for addr, v in seen.items() if tuple(v) != mine}
    if bad:
        addr, v = next(iter(bad.items()))
        raise WorkbenchError(f"worker {addr} runs workbench {v[0]} (kernels {v[1]}), this client {mine[0]} "
                             f"(kernels {mine[1]}): install the same version on every worker", field=where)


# }}}

# {{{ what travels: a session as plain data


def session_spec(session) -> dict[str, Any]:
    """The session as plain data a worker rebuilds it from (no OpenCL or Open3D objects)."""
    scene = session.scene
    src = scene.source
    scene_file = str(Path(src).resolve()) if isinstance(src, (str, Path)) and str(src) != "<dict>" else None
    return {
        "scene": scene.raw, "scene_file": scene_file, "scene_digest": scene.digest(),
        "size": list(session.size), "start": session.start, "frames": session.frames,
        "methods": list(session.methods), "params": {k: dict(v) for k, v in session.params.items()},
        "seed": session.seed, "quality_every": session.quality_every, "quality_start": session.quality_start,
        "gt_samples": session.gt_samples, "name": session.name,
        "plugins": [str(p) for p in getattr(session, "plugins", [])],  # user method files (same paths there)
    }


def session_from_spec(spec: dict[str, Any]):
    """Rebuild the Session (scene parsed from its data; mesh files, if any, at the same path)."""
    from workbench.core.scene import Scene
    from workbench.engine.plugins import load_files
    from workbench.engine.session import Session

    plugins = load_files(spec.get("plugins", []), field="plugins")
    f = spec["scene_file"]
    scene = Scene.from_dict(spec["scene"], file=Path(f) if f else "<dict>", base=Path(f).parent if f else None)
    if scene.digest() != spec["scene_digest"]:
        raise RuntimeError(f"the scene rebuilt on this worker differs from the client's ({f}: another mesh "
                           "file or workbench version?)")
    return Session(scene=scene, size=tuple(spec["size"]), start=spec["start"], frames=spec["frames"],
                   methods=list(spec["methods"]), params={k: dict(v) for k, v in spec["params"].items()},
                   seed=spec["seed"], quality_every=spec["quality_every"], quality_start=spec["quality_start"],
                   gt_samples=spec["gt_samples"], source=f, name=spec["name"], plugins=plugins)


def _spec_key(spec: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()


# }}}

# {{{ the worker side: one Session and Renderer per process, reused by every task

_WORKER: dict[str, tuple[Any, Any]] = {}  # spec digest -> (Session, Renderer), most recent last
_WORKER_KEEP = 4  # sessions kept per worker process (each holds device buffers)
_LOCK = threading.Lock()  # one task at a time per process: a Renderer is not thread-safe


def _worker_session(spec: dict[str, Any]):
    from workbench.engine.render import Renderer

    key = _spec_key(spec)
    hit = _WORKER.pop(key, None)
    if hit is None:
        s = session_from_spec(spec)
        hit = (s, Renderer(s.scene, *s.size))
        while len(_WORKER) >= _WORKER_KEEP:
            _WORKER.pop(next(iter(_WORKER)))
    _WORKER[key] = hit
    return hit


def _groundtruth_task(spec: dict[str, Any], t: int, cache_name: str) -> tuple[np.ndarray, float]:
    """Ground truth of frame t on a worker: (image, compute ms). Checks it is the frame the client asked for."""
    from workbench.engine.groundtruth import GroundTruth

    with _LOCK:
        s, r = _worker_session(spec)
        gt = GroundTruth(r, samples=s.gt_samples, seed=s.seed, cache=False)
        if gt.path(t).name != cache_name:  # scene, kernels or sampling differ from the client's
            raise RuntimeError(f"this worker would compute {gt.path(t).name}, the client asked for {cache_name}: "
                               "install the same workbench version on every worker")
        t0 = time.perf_counter()
        img = gt.compute(t)
        return img, (time.perf_counter() - t0) * 1e3


def _setting_task(spec: dict[str, Any], fn: Callable, setting: Any, refs: Any) -> Any:
    with _LOCK:
        s, r = _worker_session(spec)
        return fn(s, r, setting, refs)


# }}}

# {{{ progress: done, running, failed, retried


@dataclass
class TaskCounts:
    total: int
    done: int = 0
    running: int = 0  # executing on a worker (as of its last heartbeat)
    waiting: int = 0  # queued on the scheduler or on a busy worker
    failed: int = 0  # gave up after retries
    retried: int = 0  # re-runs so far: after an exception, or after the worker died
    workers: int = 0

    def line(self) -> str:
        return (f"done {self.done}/{self.total}, running {self.running}, waiting {self.waiting}, "
                f"failed {self.failed}, retried {self.retried}, workers {self.workers}")


def _scheduler_counts(keys: list[str], retries: int, dask_scheduler=None) -> dict[str, Any]:
    """Runs on the scheduler: how many of these keys run or wait, and the re-runs of each so far."""
    out: dict[str, Any] = {"running": 0, "waiting": 0, "retried": {}, "workers": len(dask_scheduler.workers)}
    for k in keys:
        ts = dask_scheduler.tasks.get(k)
        if ts is None:  # released: its result has been handed over
            continue
        ws = ts.processing_on
        if ws is not None and ts in ws.executing:  # as of the worker's last heartbeat
            out["running"] += 1
        elif ts.state in ("processing", "released", "waiting", "queued", "no-worker"):
            out["waiting"] += 1
        n = ts.suspicious + max(0, retries - ts.retries)  # worker deaths + exceptions
        if n:
            out["retried"][k] = n
    return out


def _gather(client, futures: dict, desc: str, progress: bool, on_result: Callable[[Any, Any], None],
            on_progress: Callable[[TaskCounts], None] | None) -> tuple[TaskCounts, list[tuple[Any, str]]]:
    """Wait for every future ({future: item}), handing each result to on_result as it lands.

    A result is released as soon as it is handed over, so Dask never recomputes a finished task
    when a worker dies later. Returns the final counts and the failures (item, one-line reason).
    """
    from distributed import as_completed
    from tqdm import tqdm

    counts = TaskCounts(total=len(futures))
    keys = [f.key for f in futures]
    retried: dict[str, int] = {}
    failures: list[tuple[Any, str]] = []
    ac = as_completed(list(futures), loop=client.loop)
    bar = tqdm(total=len(futures), desc=desc, unit="task", disable=not progress, file=sys.stderr)
    last_poll = 0.0
    try:
        while True:
            ready = ac.has_ready()
            polled = ready or time.monotonic() - last_poll > POLL_S
            if polled:  # before results are released, so their re-runs are still on the scheduler
                last_poll = time.monotonic()
                try:
                    c = client.run_on_scheduler(_scheduler_counts, keys, RETRIES)
                    counts.running, counts.waiting, counts.workers = c["running"], c["waiting"], c["workers"]
                    for k, n in c["retried"].items():
                        retried[k] = max(retried.get(k, 0), n)
                    counts.retried = sum(retried.values())
                except Exception:  # a scheduler that refuses run_on_scheduler: done and failed only
                    pass
            for f in ac.next_batch(block=False) if ready else []:
                item = futures.pop(f)
                try:
                    value = f.result()
                except Exception as exc:  # the task's own error, after its retries, or KilledWorker
                    failures.append((item, f"{type(exc).__name__}: {exc}"))
                    counts.failed += 1
                else:
                    on_result(item, value)
                    counts.done += 1
                f.release()
                bar.update(1)
            finished = ac.is_empty()
            if finished:
                counts.running = counts.waiting = 0
            if polled or finished:
                post = (f"running {counts.running}, waiting {counts.waiting}, failed {counts.failed}, "
                        f"retried {counts.retried}, workers {counts.workers}")
                if post != getattr(bar, "postfix", None):  # redraw on change only: a log gets a line per change
                    bar.set_postfix_str(post)
                if on_progress is not None:
                    on_progress(counts)
            if finished:
                return counts, failures
            time.sleep(0.02)
    finally:
        bar.close()


def _raise_failures(what: str, failures: list[tuple[Any, str]], counts: TaskCounts) -> None:
    if failures:
        item, why = failures[0]
        raise WorkbenchError(f"{len(failures)} of {counts.total} {what} failed on the cluster (first: {item}: {why}); "
                             f"the {counts.done} done are kept", field="--scheduler")


# }}}

# {{{ ground truth


def groundtruth_frames(session, frames, client, gt=None, progress: bool = True,
                       on_progress: Callable[[TaskCounts], None] | None = None) -> dict[int, float]:
    """Compute the frames missing from the ground-truth cache on the cluster, one task per frame,
    and write each into the cache as it arrives. Returns {frame: worker compute ms} of those computed.

    `gt` is the client's GroundTruth for the session (made here when not given): it names the
    cache files and writes them.
    """
    from workbench.engine.groundtruth import GroundTruth
    from workbench.engine.render import Renderer

    if gt is None:
        gt = GroundTruth(Renderer(session.scene, *session.size), samples=session.gt_samples, seed=session.seed)
    todo = [t for t in dict.fromkeys(frames) if not gt.cached(t)]
    if not todo:
        return {}
    spec = session_spec(session)
    futures = {client.submit(_groundtruth_task, spec, t, gt.path(t).name, pure=False, retries=RETRIES): t
               for t in todo}
    ms: dict[int, float] = {}

    def land(t: int, result: tuple[np.ndarray, float]) -> None:
        img, ms[t] = result
        gt.store(t, img)

    counts, failures = _gather(client, futures, "ground truth (dask)", progress, land, on_progress)
    _raise_failures("ground-truth frames", [(f"frame {t}", why) for t, why in failures], counts)
    return ms


# }}}

# {{{ sweeps: one task per setting


def map_settings(session, settings: list[Any], fn: Callable, client, refs: Any = None, progress: bool = True,
                 desc: str = "settings (dask)", on_progress: Callable[[TaskCounts], None] | None = None) -> list[Any]:
    """[fn(session, renderer, setting, refs) for each setting], each call a task on the cluster.

    `fn` must be importable on the workers (a module-level function of this package); the worker
    rebuilds `session` and its renderer once. `refs` (e.g. ground-truth frames) is copied to every
    worker once, not once per task. Results come back in the order of `settings`.
    """
    spec = session_spec(session)
    refs_f = client.scatter([refs], broadcast=True, hash=False)[0] if refs is not None else None
    futures = {client.submit(_setting_task, spec, fn, s, refs_f, pure=False, retries=RETRIES): i
               for i, s in enumerate(settings)}
    out: list[Any] = [None] * len(settings)

    def land(i: int, value: Any) -> None:
        out[i] = value

    try:
        counts, failures = _gather(client, futures, desc, progress, land, on_progress)
    finally:
        if refs_f is not None:
            refs_f.release()
    _raise_failures("settings", [(f"setting {settings[i]!r}", why) for i, why in failures], counts)
    return out


def setting_run(session, renderer, setting: tuple[str, str, dict[str, Any]], refs: dict[int, np.ndarray],
                flicker_pairs: bool = True) -> dict[str, Any]:
    """One bench setting (label, method key, params) over the whole session on a worker, with the
    ground truth it is sent: the parts of its RunResult that merge (workbench.engine.loop.run)."""
    from workbench.engine.loop import run

    res = run(session, progress=False, renderer=renderer, settings=[setting], flicker_pairs=flicker_pairs,
              ground_truth=refs)
    label = setting[0]
    return {"device": res.device, "rows": res.rows, "state_bytes": res.state_bytes, "showcase": res.showcase[label],
            "maps": res.maps.get(label, {}), "device_type": res.device_type, "build_options": res.build_options,
            "lanes": res.lanes}


def _same(values: list[Any]) -> Any:
    """The one value every worker reported, else None (workers that built with different LANES)."""
    return values[0] if values and all(v == values[0] for v in values) else None


def run_settings(session, settings: list[tuple[str, str, dict[str, Any]]], client, flicker_pairs: bool = True,
                 progress: bool = True):
    """workbench.engine.loop.run(session, settings=...) with one task per setting: the same RunResult
    (quality bit for bit; ms per frame measured on whichever worker ran the setting, alone, not
    interleaved with the others). Ground truth first, one task per missing frame."""
    import functools
    import statistics

    from workbench.engine.groundtruth import GroundTruth
    from workbench.engine.loop import quality_frames
    from workbench.engine.render import Renderer
    from workbench.engine.results import RunResult

    qf = quality_frames(session)
    # As run(): temporal error and lag need the ground truth of t - 1 too.
    frames = sorted(set(qf) | {t - 1 for t in qf if t - 1 >= session.start})
    gt = GroundTruth(Renderer(session.scene, *session.size), samples=session.gt_samples, seed=session.seed)
    gt_ms = groundtruth_frames(session, frames, client, gt=gt, progress=progress)
    refs = {t: gt.render(t) for t in frames}
    fn = functools.partial(setting_run, flicker_pairs=flicker_pairs)
    parts = map_settings(session, list(settings), fn, client, refs, progress, "settings (dask)")
    showcase = {"groundtruth": refs[qf[-1]]}
    showcase.update({label: p["showcase"] for (label, _, _), p in zip(settings, parts)})
    # Device type and build options as the device is: the workers' own, joined where they differ
    # (build options: every option any worker used, in first-seen order).
    options = list(dict.fromkeys(o for p in parts for o in p["build_options"] or []))
    return RunResult(session, "; ".join(sorted({p["device"] for p in parts})), [r for p in parts for r in p["rows"]],
                     {k: v for p in parts for k, v in p["state_bytes"].items()}, qf, showcase, qf[-1],
                     statistics.median(gt_ms.values()) if gt_ms else None,
                     {label: p["maps"] for (label, _, _), p in zip(settings, parts)}, None, list(settings),
                     device_type="; ".join(sorted({p["device_type"] or "?" for p in parts})),
                     build_options=options, lanes=_same([p["lanes"] for p in parts]))


def jittered_alpha_psnr(session, renderer, alpha: float, refs: dict[int, np.ndarray]) -> float:
    """One setting of the jittered α sweep: mean PSNR over the quality frames (run.sweep_jittered_alpha)."""
    from workbench.engine.loop import sweep_jittered_alpha

    return sweep_jittered_alpha(session, renderer, refs, alphas=(alpha,))[alpha]


def sweep_jittered(session, refs: dict[int, np.ndarray], client, alphas=None,
                   progress: bool = True) -> dict[float, float]:
    """run.sweep_jittered_alpha with one task per α: {α: mean PSNR}."""
    from workbench.engine.loop import JITTERED_SWEEP

    alphas = tuple(alphas or JITTERED_SWEEP)
    psnrs = map_settings(session, list(alphas), jittered_alpha_psnr, client, refs, progress, "jittered α (dask)")
    return dict(zip(alphas, psnrs))


# }}}


class DaskFarm:
    """workbench.engine.loop.Farm on a Dask client: `run(session, farm=DaskFarm(client))` computes
    the missing ground truth and the jittered α sweep as tasks; the rest runs in this process."""

    def __init__(self, client) -> None:
        self.client = client

    def groundtruth_frames(self, session, frames, gt, progress: bool) -> dict[int, float]:
        return groundtruth_frames(session, frames, self.client, gt=gt, progress=progress)

    def sweep_jittered(self, session, refs: dict[int, np.ndarray], progress: bool) -> dict[float, float]:
        return sweep_jittered(session, refs, self.client, progress=progress)
