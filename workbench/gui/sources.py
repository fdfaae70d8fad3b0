"""Where the workbench's frames come from: rendered in this process, in render processes, or a recording.

Every source has the same small interface, used only by `WorkbenchModel`:

    request(t)                    frames up to t are wanted (temporal methods render every frame before it)
    set_method(key, params, gen)  (re)start one method with these parameters; its outputs carry `gen`
    poll() -> messages            ("frame", gen, key, t, FrameOutput) | ("gt", t, image) | ("error", text)
    close()

`RenderProcesses` keeps the UI thread free: Open3D holds the GIL for a whole ray cast
(../shared/PLATFORM.md), so a render *thread* would still freeze the UI for the length of one cast.
One process renders the methods, one the ground truth (256 samples per pixel, the slow part), so
method frames never wait for the ground truth; both post into one queue the UI polls.
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import traceback
from typing import Any

import numpy as np

from workbench.engine.methods import FrameOutput, method_class
from workbench.engine.session import Session


class Scheduler:
    """Which (method, frame) to render next: the lowest frame any method still needs, so all methods
    advance together; a temporal method renders its frames in order, a stateless one (noaa, ssN)
    renders the wanted frame first and fills in the frames before it afterwards."""

    def __init__(self, start: int) -> None:
        self.start = start
        self.target = start
        self.done: dict[str, set[int]] = {}
        self.temporal: dict[str, bool] = {}

    def add(self, key: str) -> None:
        self.done[key] = set()
        self.temporal[key] = method_class(key)[0].TEMPORAL

    def next(self) -> tuple[str, int] | None:
        best: tuple[int, str] | None = None
        for key, done in self.done.items():
            if self.temporal[key]:
                t = self.start + len(done)  # temporal: frames start.. in order
                if t > self.target:
                    continue
            elif self.target not in done:
                t = self.target
            else:
                missing = [f for f in range(self.start, self.target) if f not in done]
                if not missing:
                    continue
                t = missing[0]
            if best is None or (t, key) < best:
                best = (t, key)
        return None if best is None else (best[1], best[0])


# {{{ the render processes (entry points must be importable top-level functions for "spawn")


def _drain(cmds: Any, block: bool) -> list[tuple]:
    out = []
    try:
        out.append(cmds.get(block=block))
        while True:
            out.append(cmds.get_nowait())
    except queue.Empty:
        pass
    return out


def methods_loop(session: Session, cmds: Any, results: Any) -> None:
    """Render process: the session's methods, one (method, frame) at a time, commands read in between."""
    try:
        from workbench.engine.loop import frames
        from workbench.engine.methods import make_method
        from workbench.engine.plugins import load_session_plugins
        from workbench.engine.render import Renderer

        load_session_plugins(session)  # a spawned process: the session's user methods are imported here again
        r = Renderer(session.scene, *session.size)
        sched = Scheduler(session.start)
        methods: dict[str, Any] = {}
        gens: dict[str, int] = {}

        def jobs():  # (method, frame) as the scheduler picks them, commands read in between
            while True:
                job = sched.next()
                for cmd in _drain(cmds, block=job is None):
                    if cmd[0] == "stop":
                        return
                    if cmd[0] == "target":
                        sched.target = cmd[1]
                    elif cmd[0] == "method":
                        _, key, params, gen = cmd
                        methods[key] = make_method(key, r, params, seed=session.seed)
                        gens[key] = gen
                        sched.add(key)
                    elif cmd[0] == "drop":
                        methods.pop(cmd[1], None)
                        sched.done.pop(cmd[1], None)
                job = sched.next()
                if job is not None:
                    yield job

        for done in frames(methods, jobs()):  # the engine's frame loop (workbench/engine/loop.py)
            sched.done[done.label].add(done.frame)
            results.put(("frame", gens[done.label], done.label, done.frame, done.out))
    except Exception:  # reported to the UI, which shows it; the process then ends
        results.put(("error", "render process: " + traceback.format_exc(limit=4)))


def groundtruth_loop(session: Session, frames: list[int], cmds: Any, results: Any) -> None:
    """Ground-truth process: the quality frames from the wanted frame on, then the ones before it."""
    try:
        from workbench.engine.groundtruth import GroundTruth
        from workbench.engine.render import Renderer

        gt = GroundTruth(Renderer(session.scene, *session.size), samples=session.gt_samples, seed=session.seed)
        left, focus, shown, done = sorted(frames), session.start, None, set()
        while True:
            for cmd in _drain(cmds, block=not left and shown is None):
                if cmd[0] == "stop":
                    return
                if cmd[0] == "target":
                    focus = cmd[1]
                elif cmd[0] == "show":  # an unmeasured frame on screen: its ground truth next
                    shown = cmd[1] if cmd[1] not in done else None
            if shown is not None:
                t, shown = shown, None
            elif left:
                t = min(left, key=lambda f: (f < focus, f))
            else:
                continue
            if t in left:
                left.remove(t)
            done.add(t)
            results.put(("gt", t, gt.render(t)))
    except Exception:
        results.put(("error", "ground-truth process: " + traceback.format_exc(limit=4)))


# }}}


class RenderProcesses:
    """Methods and ground truth rendered in two child processes (spawned: no forked OpenCL state)."""

    def __init__(self, session: Session, gt_frames: list[int]) -> None:
        ctx = mp.get_context("spawn")
        self.results = ctx.Queue()
        self.cmds = ctx.Queue()
        self.gt_cmds = ctx.Queue()
        self.procs = [ctx.Process(target=methods_loop, args=(session, self.cmds, self.results), daemon=True,
                                  name="workbench-methods")]
        if gt_frames:
            self.procs.append(ctx.Process(target=groundtruth_loop, args=(session, gt_frames, self.gt_cmds,
                                                                         self.results), daemon=True,
                                          name="workbench-groundtruth"))
        for p in self.procs:
            p.start()

    def request(self, t: int) -> None:
        self.cmds.put(("target", t))
        self.gt_cmds.put(("target", t))

    def want_groundtruth(self, t: int) -> None:
        """The ground truth of a frame that is not measured (shown when paused on it)."""
        self.gt_cmds.put(("show", t))

    def set_method(self, key: str, params: dict[str, Any], gen: int) -> None:
        self.cmds.put(("method", key, dict(params), gen))

    def drop_method(self, key: str) -> None:
        self.cmds.put(("drop", key))

    def poll(self) -> list[tuple]:
        out = []
        try:
            while True:
                out.append(self.results.get_nowait())
        except queue.Empty:
            pass
        return out

    def close(self) -> None:
        """Stop both processes; one still inside a long render is terminated (nothing of it is kept)."""
        for q in (self.cmds, self.gt_cmds):
            q.put(("stop",))
        for p in self.procs:
            p.join(timeout=1.0)
            if p.is_alive():
                p.terminate()
                p.join(timeout=2.0)
        for q in (self.results, self.cmds, self.gt_cmds):
            q.cancel_join_thread()
            q.close()


class LocalSource:
    """Everything rendered in this process when polled (headless screenshots and tests)."""

    def __init__(self, session: Session, gt_frames: list[int]) -> None:
        from workbench.engine.groundtruth import GroundTruth
        from workbench.engine.render import Renderer

        self.session = session
        self.r = Renderer(session.scene, *session.size)
        self.gt = GroundTruth(self.r, samples=session.gt_samples, seed=session.seed)
        self.gt_frames = set(gt_frames)
        self.gt_done: set[int] = set()
        self.sched = Scheduler(session.start)
        self.methods: dict[str, Any] = {}
        self.gens: dict[str, int] = {}
        self.with_groundtruth = True

    def request(self, t: int) -> None:
        self.sched.target = t

    def set_method(self, key: str, params: dict[str, Any], gen: int) -> None:
        from workbench.engine.methods import make_method

        self.methods[key] = make_method(key, self.r, params, seed=self.session.seed)
        self.gens[key] = gen
        self.sched.add(key)

    def drop_method(self, key: str) -> None:
        self.methods.pop(key, None)
        self.sched.done.pop(key, None)

    def poll(self) -> list[tuple]:
        out = []
        while (job := self.sched.next()) is not None:
            key, t = job
            out.append(("frame", self.gens[key], key, t, self.methods[key].render(t)))
            self.sched.done[key].add(t)
        if self.with_groundtruth:
            for t in sorted(self.gt_frames - self.gt_done):
                if t <= self.sched.target:
                    out.append(("gt", t, self.gt.render(t)))
                    self.gt_done.add(t)
        return out

    def groundtruth(self, t: int) -> np.ndarray:
        """Any frame's ground truth, measured or not (a screenshot shows its frame's)."""
        return self.gt.render(t)

    def close(self) -> None:
        pass


class RecordingSource:
    """A recording's frames, ground truth and metrics; nothing is rendered (`workbench replay`)."""

    def __init__(self, recording: Any) -> None:
        self.rec = recording
        self.target = recording.start
        self.sent: dict[str, set[int]] = {m: set() for m in recording.methods}
        self.gens: dict[str, int] = {}
        self.gt_sent: set[int] = set()
        self.gt_frames = [int(t) for t in recording.attrs["quality_frames"]]

    def request(self, t: int) -> None:
        # Frames beyond what a stopped recording holds stay "computing" (never arrive).
        self.target = min(t, self.rec.start + min(self.rec.frames_done.values()) - 1)

    def set_method(self, key: str, params: dict[str, Any], gen: int) -> None:
        self.gens[key] = gen  # a recording's parameters are fixed: the same frames come back
        self.sent[key] = set()

    def drop_method(self, key: str) -> None:
        pass

    def poll(self) -> list[tuple]:
        out = []
        for key, sent in self.sent.items():
            if key not in self.gens:
                continue
            for t in range(self.rec.start, self.target + 1):
                if t in sent:
                    continue
                v = self.rec.metrics(key, t)
                maps = self.rec.maps(key, t)
                color = self.rec.color(key, t)
                evals = maps.get("eval", np.full(color.shape[:2], v["evals_mean"], np.float32))
                mem = [self.rec.attrs.get(k, {}).get(key) for k in ("state_bytes", "device_bytes")]
                out.append(("frame", self.gens[key], key, t,
                            FrameOutput(color, evals, v["rays_per_pixel"], self.rec.passes(key, t), maps, *mem)))
                sent.add(t)
        for t in self.gt_frames:
            if t <= self.target and t not in self.gt_sent:
                out.append(("gt", t, np.asarray(self.rec.root["groundtruth/color"][t - self.rec.start])))
                self.gt_sent.add(t)
        return out

    def close(self) -> None:
        pass
