"""The `workbench` command (SPEC §10). Bad input: one line on stderr, exit code 2, nothing written."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from workbench.core.errors import WorkbenchError
from workbench.core.files import SESSIONS_DIR
from workbench.core.schema import parse_size

DEFAULT_SESSION = SESSIONS_DIR / "brick_pan.toml"  # what `run` and `gui` open when given no session


class _Parser(argparse.ArgumentParser):
    """argparse's own errors (an option that is not a number, a missing argument) as one line, exit 2."""

    def error(self, message: str):  # noqa: ANN201 (argparse's signature)
        self.exit(2, f"workbench: error: {message} (see {self.prog} --help)\n")


def _apply_overrides(s, args: argparse.Namespace) -> None:
    """Command-line options over a session's settings, each checked like the session file's field."""
    from workbench.core.schema import check_size
    from workbench.engine import session as sessions

    if args.size is not None:  # --size= (empty) is not WxH either
        s.size = parse_size(args.size)
        check_size(*s.size, field="--size")
    for opt, attr in (("frames", "frames"), ("quality_every", "quality_every"), ("gt_samples", "gt_samples"),
                      ("quality_start", "quality_start")):
        v = getattr(args, opt, None)
        if v is not None:
            setattr(s, attr, sessions.check_setting(opt, v, field="--" + opt.replace("_", "-")))
    from workbench.engine import plugins
    plugins.attach(s, getattr(args, "plugin_paths", []))  # --plugin files travel with the session
    if args.methods is not None:
        s.methods = [m.strip() for m in args.methods.split(",") if m.strip()]
        sessions.check_methods(s.methods, s.params, None, "--methods")


def _open_device(args: argparse.Namespace):
    """Open the OpenCL device of --device (else $WORKBENCH_CL_DEVICE, else PoCL) before anything
    renders or is written: a missing device is a one-line error naming it, exit 2."""
    import os

    from workbench.engine.devices import ENV, GpuError, use_device

    spec = getattr(args, "device", None)
    try:
        return use_device(spec)
    except GpuError as exc:
        field = "--device" if spec is not None else ENV if os.environ.get(ENV) else None
        raise WorkbenchError(str(exc), field=field) from None


def _check_out(path: str | Path, field: str = "--out") -> Path:
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise WorkbenchError("exists and is not a folder", field=field)
    return out


def cmd_devices(args: argparse.Namespace) -> int:
    """The OpenCL platforms and devices there are, each with the name --device takes."""
    import os

    from workbench.engine.devices import ENV, GpuError, choose_lanes, default_device, devices, pick

    try:
        infos = devices()
    except GpuError as exc:
        raise WorkbenchError(str(exc)) from None
    if not infos:
        raise WorkbenchError("no OpenCL device found (is pocl-binary-distribution installed?)")
    chosen = default_device(infos).spec
    note = "default"
    if os.environ.get(ENV):
        try:
            chosen, note = pick(os.environ[ENV]).spec, f"${ENV}"
        except GpuError as exc:
            raise WorkbenchError(str(exc), field=ENV) from None
    for platform in dict.fromkeys(i.platform for i in infos):
        print(f"platform '{platform}'")
        for i in (i for i in infos if i.platform == platform):
            mark = f"  <- {note}" if i.spec == chosen else ""
            if i.problem:
                mark += f"  [cannot build kernels: {i.problem}]"
            print(f"  --device '{i.spec}'  {i.type}, {i.compute_units} compute units, "
                  f"{i.global_mem_bytes / 2**30:.1f} GiB, {i.version}, LANES {choose_lanes(i)}{mark}")
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from workbench.engine import session as sessions
    from workbench.engine.loop import Sink, run
    from workbench.io import report

    if args.debug:  # every pass's written buffers checked for NaN/Inf (gpu/guard.py)
        from workbench.engine.devices import enable_guard

        enable_guard()
    s = sessions.load(args.target or DEFAULT_SESSION)
    _apply_overrides(s, args)
    out = _check_out(args.out)
    gpu = _open_device(args)
    from workbench.scale.distributed import DaskFarm, client_for

    client = client_for(args.scheduler)  # None: all in this process; checked before anything is written
    on_row, recorder, verify_colors, rec_in = None, None, {}, None
    if args.verify:
        from workbench.io.recording import Recording

        rec_in = Recording(args.verify)
        on_row = lambda m, t, o, row, sb: verify_colors.setdefault(m, {}).__setitem__(t, o.color)  # noqa: E731
    elif args.record:
        from workbench.engine.loop import quality_frames
        from workbench.io.recording import Recorder

        rec_path = Path(args.record)
        session_data = s.to_dict(rec_path.parent) if s.scene_path is not None else {}
        if s.plugins and not session_data:  # a scene file alone: the plugin files still travel (replay)
            from workbench.engine.plugins import relative

            session_data = {"session": {"plugins": relative(s.plugins, rec_path.parent)}}
        device = gpu.device_name
        recorder = Recorder(rec_path, session_data, s.size, s.frames, s.start, device, s.methods, quality_frames(s),
                            s.scene.name)
        on_row = lambda m, t, o, row, sb: recorder.add(m, t, o.color, o.maps, row, sb, o.device_bytes)  # noqa: E731
    try:
        sink = Sink(row=on_row, groundtruth=recorder.add_groundtruth if recorder is not None else None)
        result = run(s, progress=not args.quiet, sweep_jittered=args.sweep_jittered, sinks=[sink],
                     farm=DaskFarm(client) if client is not None else None)
    except WorkbenchError:
        if recorder is not None:  # bad input found while rendering (a plugin's outputs): nothing half-written
            import shutil

            shutil.rmtree(recorder.path, ignore_errors=True)
        raise
    except KeyboardInterrupt:
        if recorder is not None:
            from workbench.io.recording import Recording

            print(f"workbench: recording {args.record} stopped at {Recording(args.record).stopped_at()}; "
                  "the frames before it are readable", file=sys.stderr)
        raise
    finally:
        if client is not None:
            client.close()
    if rec_in is not None:
        from workbench.io.recording import criterion, verify

        bad, worst = verify(rec_in, verify_colors, result.device)
        for line in bad:
            print(line)
        same = rec_in.attrs["device"] == result.device
        if not same:
            print(f"recorded on '{rec_in.attrs['device']}', re-rendered on '{result.device}'; furthest: {worst}")
        print(f"verify {args.verify}: {'FAILED' if bad else 'OK'} ({sum(len(v) for v in verify_colors.values())} "
              f"frames compared, {criterion(same)})")
        if bad:
            return 1
    summary = report.write_all(result, out)
    if not args.quiet:
        npx = s.size[0] * s.size[1]
        for key, m in summary["methods"].items():
            p = m["psnr_mean"]
            dev = m.get("device_bytes")
            print(f"{key:10s} PSNR {p if p is None else round(p, 2)!s:>6} dB  {m['ms_per_frame']:8.1f} ms/frame  "
                  f"{m['evals_per_pixel_mean']:.2f} evals/px  {m['state_bytes'] / npx:.1f} B/px state, "
                  + ("? " if dev is None else f"{dev / npx:.1f} ") + "B/px device memory")
        from workbench.analysis.stability import summary_lines

        print("\n".join(summary_lines(summary)))
        if "deforming" in summary:  # workbench/core/deform.py: the deforming meshes' cost per frame
            c = summary["deforming"]
            print(f"deforming meshes: {c['vertices']} vertices, {c['triangles']} triangles; per frame (ms, median): "
                  + ", ".join(f"{k} {v:.2f}" for k, v in c["ms_per_frame"].items()))
        print(f"wrote {out}/summary.json, frames.csv, side_by_side.png, psnr.png"
              + (", stability.png" if summary.get("events") else ""))
    return 0


def cmd_stability(args: argparse.Namespace) -> int:
    """Every method on every stress case: the table of BENCHMARKS.md's Stability section."""
    from workbench.experiments import stability
    paths = [Path(p) for p in args.sessions] or stability.stress_sessions()
    if not paths:
        raise WorkbenchError("no stress sessions found", field="sessions")
    out = _check_out(args.out)
    bench_md = _check_benchmarks_md(args.benchmarks_md) if args.benchmarks_md else None
    methods = [m.strip() for m in args.methods.split(",") if m.strip()] if args.methods is not None else None
    if methods is not None:
        from workbench.engine import session as sessions
        sessions.check_methods(methods, {}, None, "--methods")
    size = parse_size(args.size) if args.size is not None else None
    if size:
        from workbench.core.schema import check_size

        check_size(*size, field="--size")
    for opt in ("frames", "gt_samples"):
        if getattr(args, opt) is not None:
            from workbench.engine.session import check_setting

            check_setting(opt, getattr(args, opt), field="--" + opt.replace("_", "-"))
    if args.debug:
        from workbench.engine.devices import enable_guard

        enable_guard()
    loaded = stability.load_sessions(paths)  # every session checked before anything renders or is written
    _open_device(args)
    md = stability.report(loaded, out, bench_md, methods=methods, size=size, frames=args.frames,
                          gt_samples=args.gt_samples, progress=not args.quiet)
    if not args.quiet:
        print(md)
    print(f"wrote {out}/stability.md and {out}/<case>/" + (f", and the Stability section of {bench_md}" if bench_md
                                                           else ""))
    return 0


def _check_benchmarks_md(path: str) -> Path:
    """--benchmarks-md: a Markdown file (or a new one in an existing folder), checked before the run."""
    p = Path(path)
    if p.is_dir():
        raise WorkbenchError("is a folder, not a Markdown file", field="--benchmarks-md")
    if not p.parent.is_dir():
        raise WorkbenchError(f"folder '{p.parent}' does not exist", field="--benchmarks-md")
    if p.exists():
        try:
            p.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise WorkbenchError(f"cannot be read as UTF-8 text ({type(exc).__name__})", file=p) from None
    return p


def cmd_bench(args: argparse.Namespace) -> int:
    from workbench.engine import session as sessions
    from workbench.experiments.bench import DEFAULT_SESSIONS, bench, profile

    out = _check_out(args.out)
    if not 1 <= args.repeats <= 100:
        raise WorkbenchError(f"must be at least 1 and at most 100, got {args.repeats}", field="--repeats")
    items = []
    for target in args.sessions or [str(p) for p in DEFAULT_SESSIONS]:
        s = sessions.load(target)
        _apply_overrides(s, args)
        items.append((Path(target).stem, s))
    _open_device(args)
    if args.profile:
        print(profile(items, out, progress=not args.quiet, repeats=args.repeats))
        print(f"wrote {out}/profile.md and profile.csv")
        return 0
    from workbench.scale.distributed import client_for

    client = client_for(args.scheduler)  # None: all in this process
    if args.farm_out and client is None:
        raise WorkbenchError("needs --scheduler (or $WORKBENCH_SCHEDULER)", field="--farm-out")
    try:
        lines = bench(items, out, progress=not args.quiet, repeats=args.repeats, sweep=not args.no_sweep,
                      client=client, farm_out=args.farm_out)
    finally:
        if client is not None:
            client.close()
    for line in lines:
        print(line)
    print(f"wrote {out}/bench.md, bench.csv and two charts per session (PSNR, FLIP)")
    return 0


def cmd_replay(args: argparse.Namespace) -> int:
    """A recording in the GUI (stepping through its frames), or with --out headless: the same
    summary.json, frames.csv and PNGs as `run`, from the recording alone."""
    from workbench.io import report
    from workbench.io.recording import Recording, replay_result

    rec = Recording(args.recording)
    if args.frame is not None:
        last = rec.start + min(rec.frames_done.values()) - 1
        if not rec.start <= args.frame <= last:
            raise WorkbenchError(f"frame {args.frame} is not in the recording (frames {rec.start}..{last})",
                                 file=rec.path, field="--frame")
    if args.out is None:
        if args.screenshot and not args.window:
            from workbench.gui.app import WorkbenchApp
            from workbench.gui.sources import RecordingSource
            from workbench.io.recording import replay_session

            app = WorkbenchApp(replay_session(rec), source=RecordingSource(rec))
            app.screenshot(Path(args.screenshot), args.frame if args.frame is not None else rec.start)
            print(f"wrote {args.screenshot}")
            return 0
        _need_display()
        from workbench.gui.window import run_replay_window

        return run_replay_window(rec, Path(args.screenshot) if args.screenshot else None, args.frame)
    result = replay_result(rec)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise WorkbenchError("exists and is not a folder", field="--out")
    report.write_all(result, out)
    if not args.quiet:
        print(f"replayed {args.recording}: wrote {out}/summary.json, frames.csv, side_by_side.png, psnr.png")
    return 0


def _need_display() -> None:
    import os

    if not os.environ.get("DISPLAY") and not os.environ.get("WAYLAND_DISPLAY"):
        raise WorkbenchError("no display for the window (set DISPLAY, run under xvfb-run, or use --screenshot "
                             "for a headless picture)", field="DISPLAY")




def cmd_gui(args: argparse.Namespace) -> int:
    from workbench.engine import session as sessions
    if args.target is None and not DEFAULT_SESSION.exists():
        raise WorkbenchError("no session given and the shipped default is not here", file=DEFAULT_SESSION)
    s = sessions.load(args.target or DEFAULT_SESSION)
    _apply_overrides(s, args)
    if args.frame is not None and not s.start <= args.frame < s.start + s.frames:
        raise WorkbenchError(f"frame {args.frame} is outside {s.start}..{s.start + s.frames - 1}", field="--frame")
    _open_device(args)  # the render processes open the same device ($WORKBENCH_CL_DEVICE is set for them)
    if args.screenshot and not args.window:
        from workbench.gui.app import WorkbenchApp

        app = WorkbenchApp(s, offscreen=True)
        app.screenshot(Path(args.screenshot), args.frame if args.frame is not None else s.start)
        print(f"wrote {args.screenshot}")
        return 0
    _need_display()
    if args.measure_fps is not None and not 1 <= args.measure_fps <= 100_000:
        raise WorkbenchError(f"must be at least 1 and at most 100000, got {args.measure_fps}", field="--measure-fps")
    if args.measure_fps:
        from workbench.gui.window import measure_fps

        print(measure_fps(s, args.measure_fps))
        return 0
    from workbench.gui.window import run_window

    rc = run_window(s, Path(args.screenshot) if args.screenshot else None, args.frame)
    if args.screenshot:
        print(f"wrote {args.screenshot}")
    return rc


def cmd_precompute_alpha(args: argparse.Namespace) -> int:
    from workbench.engine import alpha_table
    if not 2 <= args.size <= 1024:
        raise WorkbenchError(f"must be at least 2 and at most 1024, got {args.size}", field="--size")
    alpha_table.precompute(Path(args.out) if args.out else None, n_v=args.size, n_tau=args.size)
    return 0


def cmd_figures(args: argparse.Namespace) -> int:
    """The paper's figures from our own runs: figN.png + figN.json each, into --out."""
    from workbench.experiments import figures
    only = figures.parse_only(args.only)
    size = parse_size(args.size) if args.size is not None else None
    if size:
        from workbench.core.schema import check_size

        check_size(*size, field="--size")
    out = _check_out(args.out)
    _open_device(args)
    written = figures.make_figures(out, only=only, size=size, quick=args.quick, progress=not args.quiet)
    if not args.quiet:
        print(f"wrote {len(written)} files into {out}: " + ", ".join(p.name for p in written))
    return 0


def cmd_video(args: argparse.Namespace) -> int:
    """The labelled side-by-side grid of a session (rendered) or a recording (read back) as an MP4."""
    from workbench.experiments.video import make_video

    path, layout, frames = make_video(args.target, args.out, methods=args.methods, frames=args.frames,
                                      size=args.size, fps=args.fps, rows=args.rows, zoom=args.zoom,
                                      gt_samples=args.gt_samples, progress=not args.quiet,
                                      open_device=lambda: _open_device(args), crf=args.crf)
    if not args.quiet:
        w, h = layout.size
        print(f"wrote {path}: {len(frames)} frames (frames {frames[0]}..{frames[-1]}), {w}x{h}, {args.fps:g} fps, "
              f"rows {','.join(layout.rows)}, columns {', '.join(layout.columns)}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog="workbench", description="Amortized supersampling workbench")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="render a session or scene headless with every method and report")
    r.add_argument("target", nargs="?",
                   help="session or scene file (.toml or .json; default: the shipped sessions/brick_pan.toml)")
    r.add_argument("--frames", type=int)
    r.add_argument("--size", help="WxH, e.g. 512x384")
    r.add_argument("--methods", help="comma-separated keys, e.g. noaa,jittered,ss4")
    r.add_argument("--quality-every", type=int, help="measure PSNR/SSIM on every k-th frame (the same for all)")
    r.add_argument("--quality-start", type=int, help="first frame measured (default: the first frame)")
    r.add_argument("--gt-samples", type=int, help="ground-truth samples per pixel (default 256)")
    r.add_argument("--out", default="out", help="output folder (default ./out)")
    r.add_argument("--sweep-jittered", action="store_true",
                   help="pick jittered's alpha by a PSNR sweep over the quality frames first (as the paper does)")
    _device_option(r)
    r.add_argument("--record", help="also write every frame's outputs and metrics to this zarr folder")
    r.add_argument("--verify", help="re-render and compare with this recording: bit for bit on the device that "
                   "recorded it; on another, at most 1 %% of pixels off by more than 2e-3 and PSNR against the "
                   "recording at least 40 dB, per method and frame")
    r.add_argument("--scheduler", help="Dask scheduler address (tcp://host:8786) or 'local' (a worker per core): "
                   "ground truth and sweeps run there (default $WORKBENCH_SCHEDULER, else all in this process)")
    r.add_argument("--debug", action="store_true",
                   help="check every kernel's written buffers for NaN/Inf after each pass (also WORKBENCH_DEBUG=1)")
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=cmd_run)
    st = sub.add_parser("stability", help="every method on every stress case (sessions/stress/): the stability "
                        "table into --out (and, with --benchmarks-md, into that file's Stability section)")
    st.add_argument("sessions", nargs="*", help="session files (default: sessions/stress/*.toml)")
    st.add_argument("--size")
    st.add_argument("--frames", type=int)
    st.add_argument("--gt-samples", type=int)
    st.add_argument("--methods", help="comma-separated keys (default: every method of the registry)")
    st.add_argument("--out", default="out/stability", help="output folder: stability.md and one folder per case "
                    "(default ./out/stability)")
    st.add_argument("--benchmarks-md", metavar="PATH", help="also replace the Stability section of this Markdown "
                    "file (e.g. BENCHMARKS.md); without it no file outside --out changes")
    _device_option(st)
    st.add_argument("--debug", action="store_true", help="the kernel guard on (see run --debug)")
    st.add_argument("--quiet", action="store_true")
    st.set_defaults(func=cmd_stability)
    gui = sub.add_parser("gui", help="the desktop workbench (VTK in Qt); --screenshot renders it offscreen")
    gui.add_argument("target", nargs="?", help="session or scene file (default: the shipped sessions/brick_pan.toml)")
    gui.add_argument("--screenshot", help="write the window at --frame to this PNG and exit (no display needed)")
    gui.add_argument("--frame", type=int)
    gui.add_argument("--window", action="store_true",
                     help="with --screenshot: open the real window (e.g. under Xvfb), render, write, close")
    gui.add_argument("--measure-fps", type=int, metavar="FRAMES",
                     help="open the window, render FRAMES frames with every method, print frames per second")
    gui.add_argument("--size")
    gui.add_argument("--frames", type=int)
    gui.add_argument("--methods")
    gui.add_argument("--gt-samples", type=int)
    _device_option(gui)
    gui.set_defaults(func=cmd_gui)
    p = sub.add_parser("replay", help="step through a recording in the GUI; --out: headless, the same reports as run")
    p.add_argument("recording")
    p.add_argument("--out", help="headless: write summary.json, frames.csv and the PNGs here (nothing re-rendered)")
    p.add_argument("--screenshot", help="write the replay's views at --frame to this PNG and exit")
    p.add_argument("--frame", type=int)
    p.add_argument("--window", action="store_true", help="with --screenshot: in the real window")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_replay)
    b = sub.add_parser("bench", help="every method on the same frames of several sessions: cost and quality table")
    b.add_argument("sessions", nargs="*", help="session files (default: brick pan, rotate and zoom)")
    b.add_argument("--frames", type=int)
    b.add_argument("--size")
    b.add_argument("--methods")
    b.add_argument("--quality-every", type=int)
    b.add_argument("--quality-start", type=int)
    b.add_argument("--gt-samples", type=int, help="ground-truth samples per pixel (default 256)")
    b.add_argument("--repeats", type=int, default=3, help="interleaved runs; ms are medians over them (default 3)")
    b.add_argument("--no-sweep", action="store_true", help="only the sessions' own method settings, no knob sweeps")
    b.add_argument("--profile", action="store_true",
                   help="only the per-pass profile of noaa, ss4, amortized and the shader rate (no ground truth)")
    b.add_argument("--out", default="out/bench")
    b.add_argument("--scheduler", help="Dask scheduler address or 'local': missing ground truth is computed there "
                   "(default $WORKBENCH_SCHEDULER, else all in this process)")
    b.add_argument("--farm-out", action="store_true", help="with --scheduler: every setting is its own task too "
                   "(same quality; its ms are then measured alone on a worker, not interleaved)")
    _device_option(b)
    b.add_argument("--quiet", action="store_true")
    b.set_defaults(func=cmd_bench)
    a = sub.add_parser("precompute-alpha", help="simulate and store the alpha_tau_b table (§5.2)")
    a.add_argument("--size", type=int, default=64, help="table samples per axis (64 in the paper)")
    a.add_argument("--out", help="output .npz (default: the packaged table)")
    a.set_defaults(func=cmd_precompute_alpha)
    f = sub.add_parser("figures", help="regenerate the paper's figures (3, 6-12) from our own runs: PNG + JSON each")
    f.add_argument("--out", default="out/figures", help="output folder (default out/figures)")
    f.add_argument("--only", help="comma-separated figures, e.g. fig3,fig8 (default: all)")
    f.add_argument("--size", help="WxH of the scene figures 8-12 (default: the sessions' own; fig3/fig6 charts "
                   "keep theirs)")
    f.add_argument("--quick", action="store_true", help="tiny sizes, few frames, 16-sample ground truth (tests)")
    _device_option(f)
    f.add_argument("--quiet", action="store_true")
    f.set_defaults(func=cmd_figures)
    v = sub.add_parser("video", help="the methods side by side, labelled, as an MP4: a session rendered, or a "
                       "recording read back (nothing rendered)")
    v.add_argument("target", help="session or scene file, or a recording (a .zarr folder of run --record)")
    v.add_argument("--out", required=True, help="the .mp4 to write (atomically)")
    v.add_argument("--methods", help="comma-separated keys (default: every method of the session or recording)")
    v.add_argument("--frames", type=int, help="the first N frames (default: all)")
    v.add_argument("--size", help="WxH the session renders at (sessions only)")
    v.add_argument("--fps", type=float, default=10.0, help="frames per second of the video (default 10)")
    v.add_argument("--rows", default="color,diff", help="rows of the grid, any of color,diff,flip,eval "
                   "(default color,diff)")
    v.add_argument("--zoom", help="x,y,w,h: only this region of every image (top-left origin), magnified")
    v.add_argument("--gt-samples", type=int, help="ground-truth samples per pixel (sessions only; default the "
                   "session's)")
    v.add_argument("--crf", type=int, default=18, help="H.264 constant rate factor: 0 lossless .. 51, lower is "
                   "better and larger (default 18)")
    _device_option(v)
    v.add_argument("--quiet", action="store_true")
    v.set_defaults(func=cmd_video)
    d = sub.add_parser("devices", help="list the OpenCL platforms and devices, with the name --device takes")
    d.set_defaults(func=cmd_devices)
    for parser in sub.choices.values():
        parser.add_argument("--plugin", action="append", default=[], metavar="FILE.py",
                            help="load user methods (Method subclasses) from this Python file; repeatable")
    return ap


def _device_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--device", help="OpenCL device: a name `workbench devices` lists, or a part of it that "
                        "names one device (default $WORKBENCH_CL_DEVICE, else PoCL)")


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    try:
        args = ap.parse_args(argv)
    except SystemExit as exc:  # --help (0), or argparse's one-line error (2): an exit code, as for every error
        return exc.code if isinstance(exc.code, int) else 2
    try:
        _load_plugins(args)
        return args.func(args)
    except WorkbenchError as exc:
        print(f"workbench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("workbench: interrupted", file=sys.stderr)
        return 130
    except Exception as exc:
        if "workbench.gpu.guard" in sys.modules:  # the kernel guard (--debug): a bug, not bad input, so exit 3
            from workbench.engine.devices import NonFiniteOutput

            if isinstance(exc, NonFiniteOutput):
                print(f"workbench: {exc}", file=sys.stderr)
                return 3
        line = _device_failure(exc)
        if line is None:
            raise
        print(f"workbench: error: {line}", file=sys.stderr)
        return 2


def _load_plugins(args: argparse.Namespace) -> None:
    """The installed packages' methods (entry points), then every --plugin file (workbench/engine/plugins.py)."""
    from workbench.engine import plugins
    if plugins.entry_points():
        plugins.load_entry_points()
    args.plugin_paths = plugins.load_files(args.plugin, field="--plugin")


def _device_failure(exc: BaseException) -> str | None:
    """One line naming the device for an OpenCL failure; None for anything else (or no engine loaded)."""
    if "workbench.engine.devices" not in sys.modules and "workbench.gpu.context" not in sys.modules:
        return None
    from workbench.engine.devices import failure_line

    return failure_line(exc)


if __name__ == "__main__":
    sys.exit(main())
