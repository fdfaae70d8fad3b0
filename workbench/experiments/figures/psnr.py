"""PSNR over frames per method per session (Figs. 11 and 12)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

from workbench.core.errors import WorkbenchError
from workbench.core.files import SESSIONS_DIR
from workbench.experiments.figures.common import (
    FIG11_SESSIONS,
    Config,
    Progress,
    frame_cost,
    gt_cost,
    load_session,
    pyplot,
    write_figure,
)

# {{{ fig11 / fig12: PSNR over frames per method per session


def _shipped(fig: str) -> list[str]:
    names = sorted(p.stem for p in SESSIONS_DIR.glob("*.toml"))
    if fig == "fig11":
        return [n for n in FIG11_SESSIONS if n in names]
    return [n for n in names if n not in FIG11_SESSIONS]


def _session_plan(name: str, cfg: Config):
    from workbench.engine.loop import quality_frames

    s = load_session(name, cfg)
    if cfg.session_frames is not None:
        s.frames = cfg.session_frames
    if cfg.session_quality_every is not None:
        s.quality_every = cfg.session_quality_every
    if cfg.session_quality_start is not None:
        s.quality_start = cfg.session_quality_start
    return s, len(quality_frames(s))


def _session_costs(s, sweep: bool) -> tuple[float, float, float]:
    """Costs of one ground-truth frame, of what run() does before its first frame (jittered sweep,
    warm-up) and of one frame of every method."""
    from workbench.engine.loop import JITTERED_SWEEP

    w, h = s.size
    frame = sum(frame_cost(k, w, h) for _, k, _ in _psnr_entries(s))
    before = frame + (len(JITTERED_SWEEP) * frame_cost("jittered", w, h, s.frames)
                      if sweep and "jittered" in s.methods else 0.0)
    return gt_cost(w, h, s.gt_samples), before, frame


def psnr_steps(fig: str, cfg: Config) -> float:
    total = 0.0
    for n in _shipped(fig):
        s, nq = _session_plan(n, cfg)
        gt, before, frame = _session_costs(s, cfg.sweep_jittered)
        total += nq * gt + before + s.frames * frame
    return total


def _frame_ticker(progress: Progress, label: str, n_methods: int, before: float, frame: float) -> Callable:
    """run()'s on_row callback: one progress step when every method has rendered a frame."""
    count = [0]

    def on_row(key, t, o, row, sb) -> None:
        if count[0] == 0:
            progress.step(f"{label} jittered sweep", before)
        count[0] += 1
        if count[0] % n_methods == 0:
            progress.step(f"{label} frame {t}", frame)

    return on_row


PAPER_FORM = {"shading": "paper", "edges": "off"}  # the paper's method: colour buffers, residual, no edge history


def _psnr_entries(s) -> list[tuple[str, str, dict[str, Any] | None]]:
    """The session's methods, and where shading changes the paper's form of amortized beside the
    default (its colour buffers and residual, §6, as the paper's Fig. 12 shows it)."""
    out = [(k, k, s.params.get(k)) for k in s.methods]
    if "amortized" in s.methods and s.scene.dynamic_shading:
        out.append(("amortized (paper)", "amortized", dict(s.params.get("amortized") or {}, **PAPER_FORM)))
    return out


def psnr_figure(fig_name: str, cfg: Config, out: Path, progress: Progress, title: str) -> list[Path]:
    from workbench.engine.loop import Sink, run

    names = _shipped(fig_name)
    if not names:
        raise WorkbenchError(f"no shipped session for {fig_name} in {SESSIONS_DIR}", field="--only")
    results = {}
    for name in names:
        s, _ = _session_plan(name, cfg)
        gt, before, frame = _session_costs(s, cfg.sweep_jittered)
        entries = _psnr_entries(s)
        on_row = _frame_ticker(progress, f"{fig_name} {name}", len(entries), before, frame)
        on_gt = lambda t, img, _name=name, _c=gt: progress.step(f"{fig_name} {_name} ground truth {t}", _c)  # noqa: E731
        res = run(s, progress=False, sweep_jittered=cfg.sweep_jittered, settings=entries,
                  sinks=[Sink(row=on_row, groundtruth=on_gt)])
        summ = res.summary()
        methods = {}
        for key, _, _ in entries:
            pts = [(row.frame, row.psnr) for row in res.rows if row.method == key and row.psnr is not None]
            methods[key] = {"frames": [p[0] for p in pts], "psnr": [p[1] for p in pts],
                            "psnr_mean": summ["methods"][key]["psnr_mean"],
                            "evals_per_pixel_mean": summ["methods"][key]["evals_per_pixel_mean"],
                            "ms_per_frame": summ["methods"][key]["ms_per_frame"],
                            "params": summ["methods"][key]["params"]}
        results[name] = {"scene": s.scene.name, "size": list(s.size), "frames": s.frames,
                         "quality_frames": res.quality_frames, "gt_samples": s.gt_samples, "device": res.device,
                         "jittered_sweep": summ.get("jittered_sweep"), "methods": methods}

    plt = pyplot()
    cols = min(3, len(names))
    rows_n = (len(names) + cols - 1) // cols
    fig, axes = plt.subplots(rows_n, cols, figsize=(5 * cols, 3.8 * rows_n), squeeze=False)
    for ax, name in zip(axes.ravel(), names):
        rr = results[name]
        for key, m in rr["methods"].items():
            ax.plot(m["frames"], m["psnr"], marker=".", label=f"{key} ({m['psnr_mean']:.1f} dB)",
                    **METHOD_STYLE.get(key, {}))
        ax.set_title(f"{name} ({rr['size'][0]}×{rr['size'][1]})", fontsize=9)
        ax.set_xlabel("frame")
        ax.set_ylabel("PSNR (dB)")
        ax.grid(alpha=0.3)
        lo, hi = ax.get_ylim()
        ax.set_ylim(lo - 0.4 * (hi - lo), hi)  # room below the curves for the legend
        ax.legend(fontsize=6, ncol=3, loc="lower center")
    for ax in axes.ravel()[len(names):]:
        ax.axis("off")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    data = {"figure": fig_name, "what": "PSNR against ground truth over the quality frames, per method, per shipped "
            "session (workbench.engine.loop.run; jittered at the α of a PSNR sweep)", "sessions": results}
    return write_figure(out, fig_name, fig, data)


METHOD_STYLE = {"noaa": {"color": "0.55"}, "jittered": {"color": "C1"}, "ss2": {"color": "#9ecae1"},
                "ss3": {"color": "#4292c6"}, "ss4": {"color": "#08306b"}, "amortized": {"color": "C3", "lw": 2.0},
                "taa": {"color": "C2"}, "amortized (paper)": {"color": "C3", "ls": "--"}}






# }}}
