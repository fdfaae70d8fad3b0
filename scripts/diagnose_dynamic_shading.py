"""Why amortized supersampling decays where shading changes (issue 15, item 1).

Per pixel and frame, on the dynamically lit sessions, compares
  - the true residual eps = Y(ground truth) - Y(output) (eq. 22; Y = mean of r, g, b, as the
    residual pass averages the channels) with the estimate eps^ (the method's "residual" map);
  - the alpha eq. 26 gave (the "alpha" map) with the alpha that would have kept the output within
    tau_e of the ground truth (see alpha_needed);
  - N (the "N" map) and the per-pixel temporal lag of the output against the ground truth;
and measures what decides each candidate cause listed in the issue. Only the method's public
outputs (colour and maps), the renderer and the ground truth are used, so it runs against any
version of the kernels:

    PYTHONPATH=. WORKBENCH_CACHE=... python scripts/diagnose_dynamic_shading.py \
        --out docs/dynamic-shading [--sessions sessions/teapot.toml,...] [--set tau_e=0.002] \
        [--json numbers.json] [--no-images] [--reference]

Ground truth: every frame, at the session's own gt_samples (cached like `workbench run`'s).
PSNR: the session's quality frames from frame 1 on (frame 0 is start-up, as Figs. 11-12).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
from scipy.ndimage import uniform_filter

from workbench.analysis import metrics, stability
from workbench.engine import session as sessions
from workbench.engine.alpha_table import PHI, SIGMA_JITTER, update_index
from workbench.engine.groundtruth import GroundTruth
from workbench.engine.methods import make_method
from workbench.engine.render import Renderer

K = 4
DEFAULT_SESSIONS = ["sessions/teapot.toml", "sessions/moving_light.toml", "sessions/stress/fast_light.toml",
                    "sessions/stress/light_switch.toml"]
LAG_MAX = 12


def lum(img: np.ndarray) -> np.ndarray:
    return img[..., :3].mean(axis=-1)


def box(x: np.ndarray, r: int = 3) -> np.ndarray:
    return uniform_filter(x, size=2 * r + 1, mode="nearest")


def alpha_needed(err: np.ndarray, alpha_given: np.ndarray, tau: float) -> np.ndarray:
    """The smallest buffer alpha (the units of eq. 26 and the alpha map) that would have put the
    output within tau of the ground truth.

    The output is f = (a/K) s + (1 - a/K) f~ (eq. 20), f~ the four buffers' old contents. Take the
    new sample unbiased, E[s] = g: then f - g = (1 - a/K)(f~ - g). The history's error follows from
    the output's measured error and the alpha actually used: f~ - g = (f - g) / (1 - a_given/K).
    |f(a) - g| <= tau then needs a >= K (1 - tau / |f~ - g|), clipped at 0. Values above 1 cannot
    be reached in one frame: 3/4 of the output comes from buffers this frame does not write."""
    hist = np.abs(err) / np.maximum(1.0 - alpha_given / K, 1e-6)
    return np.where(hist > tau, K * (1.0 - tau / np.maximum(hist, 1e-12)), 0.0)


def pixel_lag(out: list[np.ndarray], gt: list[np.ndarray], t: int) -> tuple[np.ndarray, np.ndarray]:
    """Per pixel: the shift L (0..LAG_MAX frames) for which the smoothed output of frame t best
    matches the smoothed ground truth of frame t - L (Fig. 10's lag), and the global curve
    (RMS of B*f_t - B*g_{t-L} over the pixels whose ground truth changes)."""
    ft = box(lum(out[t]))
    errs = []
    for L in range(0, min(LAG_MAX, t) + 1):
        errs.append(np.abs(ft - box(lum(gt[t - L]))))
    errs = np.stack(errs)
    return np.argmin(errs, axis=0).astype(np.float32), errs


def psnr_frames(gt, outs, frames):
    return {t: metrics.psnr(gt[t], outs[t]) for t in frames}


def thirds(ps: dict[int, float]) -> tuple[float, float, float]:
    v = [ps[t] for t in sorted(ps)]
    n = max(1, len(v) // 3)
    return float(np.mean(v)), float(np.mean(v[:n])), float(np.mean(v[-n:]))


def object_masks(r: Renderer, t: int) -> np.ndarray:
    surf = r.cast(t, r.pixel_centers())
    return surf.p_obj.get().reshape(r.height, r.width, 4)[..., 3].astype(np.int32)


def sample_noise(r: Renderer, t: int, n: int = 16, seed: int = 7) -> tuple[np.ndarray, np.ndarray]:
    """Aliasing noise of one jittered sample at a quadrant (what s_t - b~ contains besides the
    residual): per pixel, n samples at x_c + phi_0 + g, g ~ N(0, sigma_jitter); returns (std of
    Y(s) about their mean, four single-sample deviations Y(s_k) - mean for k = 0..3)."""
    rng_ = np.random.default_rng(seed)
    c = r.pixel_centers()[:, :, None, :] + PHI[0].astype(np.float32)
    off = rng_.normal(0.0, SIGMA_JITTER, (r.height, r.width, n, 2)).astype(np.float32)
    _, s = r.sample(t, c + off)
    y = s.get().reshape(r.height, r.width, n, 4)[..., :3].mean(-1)
    mean = y.mean(-1)
    return y.std(-1, ddof=1), y[..., :4] - mean[..., None]


def analyse(path: str, overrides: dict, reference: bool, images: Path | None, frame_pick: int | None,
            n_frames: int | None = None) -> dict:
    s = sessions.load(path)
    if n_frames:
        s.frames = n_frames
    w, h = s.size
    r = Renderer(s.scene, w, h)
    frames = list(s.frame_range)
    gt_src = GroundTruth(r, samples=s.gt_samples, seed=s.seed)
    gt = {t: gt_src.render(t) for t in frames}
    params = dict(s.params.get("amortized", {}))
    params.update(overrides)
    m = make_method("amortized", r, params, seed=s.seed)
    tau = m.params["tau_e"]
    outs, maps = {}, {}
    for t in frames:
        o = m.render(t)
        outs[t] = o.color.copy()
        maps[t] = {k: v.copy() for k, v in o.maps.items()}
    first = s.start if s.quality_start is None else s.quality_start
    qf = [t for t in frames if t >= first and (t - first) % s.quality_every == 0 and t >= s.start + 1]
    res: dict = {"session": s.name, "size": [w, h], "frames": len(frames), "tau_e": tau,
                 "quality_frames": qf, "dynamic": m.dynamic}
    ps = psnr_frames(gt, outs, qf)
    res["psnr"] = {"amortized": ps}
    res["psnr_summary"] = {"amortized": thirds(ps)}
    if reference:
        for key in ("ss4", "taa", "noaa"):
            mm = make_method(key, r, dict(s.params.get(key, {})), seed=s.seed)
            o2 = {t: mm.render(t).color.copy() for t in frames}
            pk = psnr_frames(gt, o2, qf)
            res["psnr"][key] = pk
            res["psnr_summary"][key] = thirds(pk)

    # per-session events (light switch): recovery
    ev = stability.scene_events(s.scene, s.frame_range)
    if ev:
        allps = {t: metrics.psnr(gt[t], outs[t]) for t in frames}
        res["recovery"] = {f"{e.kind}@{e.frame}": stability.recovery_frames(allps, e.frame)[0] for e in ev}
        res["psnr_all"] = allps

    # motion (candidates e, f): screen motion of the camera and objects, light motion
    cam_move = max(float(np.abs(s.scene.view(t)[0] - s.scene.view(frames[0])[0]).max()) for t in frames)
    obj_move = max(float(np.abs(s.scene.object_to_world(o, t) - s.scene.object_to_world(o, frames[0])).max())
                   for o in range(len(s.scene.objects)) for t in frames)
    res["camera_matrix_change_max"] = cam_move
    res["object_matrix_change_max"] = obj_move

    objs = object_masks(r, frames[-1])
    names = [o.name for o in s.scene.objects]
    regions = {"all": objs >= 0}
    if "floor" in names:
        regions["floor"] = objs == names.index("floor")
        regions["objects"] = (objs >= 0) & (objs != names.index("floor"))

    # per-frame series and pooled statistics (frames from 4 on: the ring is full)
    per_frame = []
    pooled = {k: {"err": [], "eps": [], "a_g": [], "a_n": [], "N": [], "lag": [], "canc_s": [], "canc_u": [],
                  "dg1": []} for k in regions}
    lag_curves = {}
    for t in frames:
        if t < 4:
            continue
        err = lum(gt[t]) - lum(outs[t])
        eps = maps[t].get("residual", np.zeros_like(err))
        a_g = maps[t]["alpha"]
        a_n = alpha_needed(err, a_g, tau)
        N = maps[t]["N"]
        lag, lcurve = pixel_lag(outs, gt, t)
        change = np.abs(box(lum(gt[t])) - box(lum(gt[t - 4]))) > 0.01  # the lighting changes here
        lag = np.where(change, lag, np.nan)
        dg1 = np.abs(lum(gt[t]) - lum(gt[t - 1]))
        bs, bu = np.abs(box(err)), box(np.abs(err))
        row = {"t": t, "rms_err": float(np.sqrt(np.mean(err ** 2))), "mean_abs_err": float(np.mean(np.abs(err))),
               "mean_abs_eps": float(np.mean(np.abs(eps))), "mean_N": float(N.mean()),
               "frac_N255": float(np.mean(N >= 255)), "mean_alpha": float(a_g.mean()),
               "lag_median": float(np.nanmedian(lag)) if np.any(change) else None,
               "frac_err_gt_tau": float(np.mean(np.abs(err) > tau)),
               "frac_eps_gt_tau": float(np.mean(np.abs(eps) > tau))}
        if np.any(change):
            lcur = [float(np.sqrt(np.mean(lcurve[L][change] ** 2))) for L in range(lcurve.shape[0])]
            row["global_lag"] = int(np.argmin(lcur))
            lag_curves[t] = lcur
        per_frame.append(row)
        for k, msk in regions.items():
            P = pooled[k]
            P["err"].append(err[msk])
            P["eps"].append(eps[msk])
            P["a_g"].append(a_g[msk])
            P["a_n"].append(a_n[msk])
            P["N"].append(N[msk])
            P["lag"].append(lag[msk])
            P["canc_s"].append(bs[msk])
            P["canc_u"].append(bu[msk])
            P["dg1"].append(dg1[msk])
    res["per_frame"] = per_frame
    res["lag_curves"] = lag_curves
    stats = {}
    q = 0.5 / 127.0
    for k, P in pooled.items():
        E = np.concatenate(P["err"])
        S = np.concatenate(P["eps"])
        AG = np.concatenate(P["a_g"])
        AN = np.concatenate(P["a_n"])
        N = np.concatenate(P["N"])
        LG = np.concatenate(P["lag"])
        CS = np.concatenate(P["canc_s"])
        CU = np.concatenate(P["canc_u"])
        D1 = np.concatenate(P["dg1"])
        big = np.abs(E) > tau
        smooth_big = CU > tau
        st = {
            "pixels": int(E.size),
            "rms_err": float(np.sqrt(np.mean(E ** 2))),
            "frac_err_gt_tau": float(big.mean()),
            "eps_over_err_slope": float(np.sum(S * E) / max(np.sum(E * E), 1e-20)),  # LS slope eps^ ~ c eps
            "eps_err_corr": float(np.corrcoef(S, E)[0, 1]) if S.std() > 0 else 0.0,
            "median_abs_err_where_big": float(np.median(np.abs(E[big]))) if big.any() else None,
            "median_abs_eps_where_big": float(np.median(np.abs(S[big]))) if big.any() else None,
            "miss_rate": float(np.mean(np.abs(S[big]) <= tau)) if big.any() else None,  # |eps|>tau, eps^<=tau
            "alpha_given_median_where_big": float(np.median(AG[big])) if big.any() else None,
            "alpha_needed_median_where_big": float(np.median(AN[big])) if big.any() else None,
            "frac_alpha_needed_gt_given": float(np.mean(AN[big] > AG[big])) if big.any() else None,
            "frac_alpha_needed_gt_1": float(np.mean(AN[big] > 1.0)) if big.any() else None,
            "N_median": float(np.median(N)), "frac_N255": float(np.mean(N >= 255)),
            "lag_median": float(np.nanmedian(LG)) if np.isfinite(LG).any() else None,
            "lag_mean": float(np.nanmean(LG)) if np.isfinite(LG).any() else None,
            # (a): |B(eps)| / B(|eps|) where the smoothed error is above tau (1: no cancellation)
            "signed_box_keeps": float(np.mean(CS[smooth_big] / CU[smooth_big])) if smooth_big.any() else None,
            # (b): per-frame change of the ground truth, and the residual, against half an int8 step
            "dg1_median": float(np.median(D1)),
            "frac_dg1_below_int8_half_step": float(np.mean(D1 < q)),
            "frac_abs_err_below_int8_half_step": float(np.mean(np.abs(E) < q)),
        }
        stats[k] = st
    res["stats"] = stats
    E = np.concatenate(pooled["all"]["err"])
    S = np.concatenate(pooled["all"]["eps"])
    edges = np.linspace(-0.15, 0.15, 16)
    idx = np.digitize(E, edges)
    cen, mean_eps = [], []
    for b in range(1, len(edges)):
        sel = idx == b
        if sel.sum() > 50:
            cen.append(float(E[sel].mean()))
            mean_eps.append(float(S[sel].mean()))
    res["binned"] = {"err": cen, "eps": mean_eps}

    # (g) aliasing noise of one sample against the true change, at the last analysed frame
    tn = frames[-1] if frame_pick is None else frame_pick
    sd, dev = sample_noise(r, tn)
    err = lum(gt[tn]) - lum(outs[tn])
    noise = {}
    for k, msk in regions.items():
        noise[k] = {"sample_noise_std_median": float(np.median(sd[msk])),
                    "sample_noise_std_mean": float(np.mean(sd[msk])),
                    "dg1_median": float(np.median(np.abs(lum(gt[tn]) - lum(gt[tn - 1]))[msk])),
                    "dg4_median": float(np.median(np.abs(lum(gt[tn]) - lum(gt[tn - 4]))[msk])),
                    "abs_err_median": float(np.median(np.abs(err[msk])))}
    # What eq. 24-25 make of the true residual plus this noise: e_k = eps + n_k (4 independent
    # sample deviations), e_min by smallest magnitude, signed 7x7 box. Slope of the result on eps.
    e_k = err[..., None] + dev
    j = np.argmin(np.abs(e_k), axis=-1)
    e_min = np.take_along_axis(e_k, j[..., None], -1)[..., 0]
    sim = box(e_min)
    sim_u = box(np.abs(e_min))
    sim_max = box(np.take_along_axis(e_k, np.argmax(np.abs(e_k), -1)[..., None], -1)[..., 0])
    sim_e0 = box(e_k[..., 0])
    for k, msk in regions.items():
        E = err[msk]
        den = max(float(np.sum(E * E)), 1e-20)
        noise[k]["sim_slope_min_signed"] = float(np.sum(sim[msk] * E) / den)
        noise[k]["sim_slope_e0_signed"] = float(np.sum(sim_e0[msk] * E) / den)
        noise[k]["sim_slope_max_signed"] = float(np.sum(sim_max[msk] * E) / den)
        noise[k]["sim_unsigned_mean_over_abs_err"] = float(np.mean(sim_u[msk]) / max(np.mean(np.abs(E)), 1e-12))
        noise[k]["box_of_true_err_slope"] = float(np.sum(box(err)[msk] * E) / den)
    res["noise"] = noise
    res["noise_frame"] = tn

    if images is not None:
        pick = frame_pick if frame_pick is not None else qf[-1]
        draw(images, s.name, pick, gt, outs, maps, tau, alpha_needed, pixel_lag)
    return res


def ring_slots() -> dict:
    """(d): which frames the ring holds under the irregular order, and how stale the buffer is
    that e_0 compares the new sample with (t - tau_i(t))."""
    last = {}
    gaps = []
    ok = True
    slots = [None] * K
    for t in range(64):
        i = update_index(t, "irregular")
        if i in last:
            gaps.append(t - last[i])
        last[i] = t
        slots[t % K] = t
        if t >= 3 and sorted(slots) != list(range(t - 3, t + 1)):
            ok = False
    return {"ring_holds_last_4_frames": ok, "buffer_age_min": min(gaps), "buffer_age_max": max(gaps),
            "buffer_age_mean": float(np.mean(gaps))}


# {{{ pictures

def _to_png(arr: np.ndarray, path: Path) -> None:
    from PIL import Image

    Image.fromarray(arr).save(path, optimize=True)


def _cmap(x: np.ndarray, name: str, lo: float, hi: float) -> np.ndarray:
    import matplotlib

    cm = matplotlib.colormaps[name]
    return (cm(np.clip((x - lo) / (hi - lo), 0, 1))[..., :3] * 255).astype(np.uint8)


def _srgb(img: np.ndarray) -> np.ndarray:
    c = np.clip(img, 0, 1)
    c = np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055)
    return (c * 255 + 0.5).astype(np.uint8)


def draw(folder: Path, name: str, t: int, gt, outs, maps, tau, alpha_needed_fn, lag_fn) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    err = lum(gt[t]) - lum(outs[t])
    eps = maps[t].get("residual", np.zeros_like(err))
    a_g = maps[t]["alpha"]
    a_n = alpha_needed_fn(err, a_g, tau)
    lag, _ = lag_fn(outs, gt, t)
    change = np.abs(box(lum(gt[t])) - box(lum(gt[t - 4]))) > 0.01
    lag = np.where(change, lag, np.nan)
    panels = [
        ("ground truth", _srgb(gt[t][..., :3])),
        ("amortized output", _srgb(outs[t][..., :3])),
        ("true residual g - f (±0.1)", _cmap(err, "RdBu_r", -0.1, 0.1)),
        ("estimate ε̂ (±0.1)", _cmap(eps, "RdBu_r", -0.1, 0.1)),
        ("α given (eq. 26), 0..1", _cmap(a_g, "viridis", 0, 1)),
        ("α needed, 0..1 (yellow: >1)", _cmap(a_n, "viridis", 0, 1)),
        ("N (0..64; N max 255)", _cmap(maps[t]["N"], "magma", 0, 64)),
        (f"lag, frames (0..{LAG_MAX}; grey: static)", np.where(np.isnan(lag)[..., None], 128,
                                                          _cmap(np.nan_to_num(lag), "plasma", 0, LAG_MAX))
         .astype(np.uint8)),
    ]
    h, w = err.shape
    zoom = max(1.0, 256 / w)
    fig, axes = plt.subplots(2, 4, figsize=(4 * w * zoom / 80, 2 * h * zoom / 80 + 0.7), dpi=80)
    for ax, (title, im) in zip(axes.ravel(), panels):
        ax.imshow(im, interpolation="nearest")
        ax.set_title(title, fontsize=9)
        ax.axis("off")
    fig.suptitle(f"{name}, frame {t}: τ_ε = {tau}", fontsize=10)
    fig.tight_layout()
    fig.savefig(folder / f"{name}-frame{t}-maps.png", dpi=80)
    plt.close(fig)
    _shrink(folder / f"{name}-frame{t}-maps.png")


def _shrink(path: Path) -> None:
    """256-colour palette PNG: the map pictures stay under ~300 KB."""
    from PIL import Image

    Image.open(path).convert("RGB").quantize(256, method=Image.Quantize.MEDIANCUT).save(path, optimize=True)

# }}}


def plots(folder: Path, results: list[dict]) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder.mkdir(parents=True, exist_ok=True)
    fig, axes = plt.subplots(1, len(results), figsize=(4.2 * len(results), 3.2), dpi=80)
    for ax, res in zip(np.atleast_1d(axes), results):
        pf = res["per_frame"]
        t = [r["t"] for r in pf]
        ax.plot(t, [r["rms_err"] for r in pf], label="RMS true residual")
        ax.plot(t, [r["mean_abs_eps"] for r in pf], label="mean |ε̂|")
        ax.axhline(res["tau_e"], color="k", ls=":", lw=0.8, label="τ_ε")
        ax2 = ax.twinx()
        ax2.plot(t, [r["mean_N"] for r in pf], "g--", label="mean N")
        ax2.set_ylim(0, 260)
        ax.set_title(res["session"], fontsize=9)
        ax.set_xlabel("frame")
        if ax is np.atleast_1d(axes)[0]:
            ax.legend(fontsize=7, loc="upper left")
            ax2.legend(fontsize=7, loc="center left")
    fig.tight_layout()
    fig.savefig(folder / "residual-vs-estimate.png", dpi=80)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(4.6, 3.4), dpi=80)
    for res in results:
        b = res.get("binned")
        if b:
            slope = res["stats"]["all"]["eps_over_err_slope"]
            ax.plot(b["err"], b["eps"], "o-", ms=3, label=f"{res['session']} (slope {slope:.2f})")
    lim = 0.15
    ax.plot([-lim, lim], [-lim, lim], "k:", lw=0.8, label="ε̂ = ε")
    ax.axhspan(-results[0]["tau_e"], results[0]["tau_e"], color="0.9", label="|ε̂| ≤ τ_ε: α_τε = 0")
    ax.set_xlim(-lim, lim)
    ax.set_ylim(-lim, lim)
    ax.set_xlabel("true residual ε = Y(g) - Y(f), binned")
    ax.set_ylabel("mean estimate ε̂ in the bin")
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(folder / "estimate-vs-truth.png", dpi=80)
    plt.close(fig)


def plot_runs(path: Path, runs: list[tuple[str, str]]) -> None:
    """Per-frame PSNR of several runs of this script (label, json), one panel per session."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = [(lab, json.loads(Path(f).read_text())) for lab, f in runs]
    names = []
    for _, d in data:
        for sres in d["sessions"]:
            if sres["session"] not in names:
                names.append(sres["session"])
    fig, axes = plt.subplots(1, len(names), figsize=(4.2 * len(names), 3.2), dpi=80, squeeze=False)
    for ax, name in zip(axes[0], names):
        drawn = set()
        for lab, d in data:
            for sres in d["sessions"]:
                if sres["session"] != name:
                    continue
                for key, ps in sres["psnr"].items():
                    lbl = lab if key == "amortized" else key
                    if key != "amortized" and key in drawn:
                        continue
                    drawn.add(key)
                    tt = sorted(int(t) for t in ps)
                    ax.plot(tt, [ps[str(t)] if str(t) in ps else ps[t] for t in tt],
                            "-" if key == "amortized" else "--", marker="o", ms=2, label=lbl)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("frame")
        ax.set_ylabel("PSNR (dB)")
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sessions", default=",".join(DEFAULT_SESSIONS))
    ap.add_argument("--out", default="docs/dynamic-shading", help="folder for the pictures")
    ap.add_argument("--json", help="write the numbers here")
    ap.add_argument("--set", action="append", default=[], help="amortized parameter, e.g. tau_e=0.002")
    ap.add_argument("--no-images", action="store_true")
    ap.add_argument("--reference", action="store_true", help="also ss4, taa, noaa PSNR on the same frames")
    ap.add_argument("--frames", action="append", default=[], help="session=N: run N frames instead of its own")
    ap.add_argument("--frame", action="append", default=[], help="session=frame for its maps picture")
    ap.add_argument("--plot-runs", help="label=json,... : only draw the per-frame PSNR of earlier runs into --out")
    a = ap.parse_args(argv)
    if a.plot_runs:
        Path(a.out).mkdir(parents=True, exist_ok=True)
        plot_runs(Path(a.out) / "psnr-experiments.png", [tuple(x.split("=", 1)) for x in a.plot_runs.split(",")])
        return 0
    overrides = {}
    for kv in a.set:
        k, v = kv.split("=", 1)
        try:
            v = float(v)
        except ValueError:
            pass
        overrides[k] = v
    picks = {kv.split("=")[0]: int(kv.split("=")[1]) for kv in a.frame}
    out = Path(a.out)
    results = []
    for p in a.sessions.split(","):
        name = Path(p).stem
        nf = {kv.split("=")[0]: int(kv.split("=")[1]) for kv in a.frames}.get(name)
        res = analyse(p, overrides, a.reference, None if a.no_images else out, picks.get(name), nf)
        results.append(res)
        ps = res["psnr_summary"]
        line = "  ".join(f"{k} {v[0]:.2f} (first third {v[1]:.2f}, last {v[2]:.2f})" for k, v in ps.items())
        print(f"{res['session']}: {line}")
        if "recovery" in res:
            print(f"  recovery: {res['recovery']}")
        for k, st in res["stats"].items():
            print(f"  [{k}] rms {st['rms_err']:.4f}  >tau {st['frac_err_gt_tau']:.3f}  slope eps^/eps "
                  f"{st['eps_over_err_slope']:.3f}  miss {st['miss_rate']}  "
                  f"a_given {st['alpha_given_median_where_big']}"
                  f"  a_needed {st['alpha_needed_median_where_big']}  N {st['N_median']}  lag {st['lag_median']}")
        sys.stdout.flush()
    res_all = {"ring": ring_slots(), "sessions": results}
    if not a.no_images:
        plots(out, results)
    if a.json:
        Path(a.json).write_text(json.dumps(res_all, indent=1, default=lambda o: None))
    return 0


if __name__ == "__main__":
    sys.exit(main())
