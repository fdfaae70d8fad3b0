"""The `workbench` command (SPEC §10). Bad input: one line on stderr, exit code 2, nothing written."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from workbench.errors import WorkbenchError


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = text.lower().split("x")
        return int(w), int(h)
    except ValueError:
        raise WorkbenchError(f"'{text}' is not WxH (e.g. 512x384)", field="--size") from None


def cmd_run(args: argparse.Namespace) -> int:
    from workbench import report, session as sessions
    from workbench.render import check_size
    from workbench.run import run

    s = sessions.load(args.target)
    if args.size:
        s.size = _size(args.size)
        check_size(*s.size, field="--size")
    if args.frames is not None:
        if args.frames < 1:
            raise WorkbenchError("must be at least 1", field="--frames")
        s.frames = args.frames
    if args.methods:
        s.methods = [m.strip() for m in args.methods.split(",") if m.strip()]
        sessions.check_methods(s.methods, s.params, None, "--methods")
    if args.quality_every is not None:
        if args.quality_every < 1:
            raise WorkbenchError("must be at least 1", field="--quality-every")
        s.quality_every = args.quality_every
    if args.gt_samples is not None:
        if args.gt_samples < 1:
            raise WorkbenchError("must be at least 1", field="--gt-samples")
        s.gt_samples = args.gt_samples
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise WorkbenchError("exists and is not a folder", field="--out")
    result = run(s, progress=not args.quiet)
    summary = report.write_all(result, out)
    if not args.quiet:
        for key, m in summary["methods"].items():
            p = m["psnr_mean"]
            print(f"{key:10s} PSNR {p if p is None else round(p, 2)!s:>6} dB  {m['ms_per_frame']:8.1f} ms/frame  "
                  f"{m['evals_per_pixel_mean']:.2f} evals/px  {m['state_bytes']} B state")
        print(f"wrote {out}/summary.json, frames.csv, side_by_side.png, psnr.png")
    return 0


def cmd_precompute_alpha(args: argparse.Namespace) -> int:
    from workbench import alpha_table

    alpha_table.precompute(Path(args.out) if args.out else None, n_v=args.size, n_tau=args.size)
    return 0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="workbench", description="Amortized supersampling workbench")
    sub = ap.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="render a session or scene headless with every method and report")
    r.add_argument("target", help="session or scene file (.toml or .json)")
    r.add_argument("--frames", type=int)
    r.add_argument("--size", help="WxH, e.g. 512x384")
    r.add_argument("--methods", help="comma-separated keys, e.g. noaa,jittered,ss4")
    r.add_argument("--quality-every", type=int, help="measure PSNR/SSIM on every k-th frame (the same for all)")
    r.add_argument("--gt-samples", type=int, help="ground-truth samples per pixel (default 256)")
    r.add_argument("--out", default="out", help="output folder (default ./out)")
    r.add_argument("--quiet", action="store_true")
    r.set_defaults(func=cmd_run)
    a = sub.add_parser("precompute-alpha", help="simulate and store the alpha_tau_b table (§5.2)")
    a.add_argument("--size", type=int, default=64, help="table samples per axis (64 in the paper)")
    a.add_argument("--out", help="output .npz (default: the packaged table)")
    a.set_defaults(func=cmd_precompute_alpha)
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except WorkbenchError as exc:
        print(f"workbench: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("workbench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
