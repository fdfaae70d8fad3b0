"""`workbench figures --quick` end to end (issue 6.3): every figure's PNG and JSON, and what they show.

One quick run (tiny images, few frames, 16-sample ground truth) into a tmp folder; each test reads
its figure's data and checks the structure and the effect the paper's figure shows.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from conftest import SESSIONS
from workbench.cli import main
from workbench.experiments import figures

FIGS = list(figures.FIGURES)


@pytest.fixture(scope="module")
def quick(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("figures") / "out"
    assert main(["figures", "--quick", "--out", str(out), "--quiet"]) == 0
    return out


def load(out: Path, name: str) -> dict:
    return json.loads((out / f"{name}.json").read_text())


def test_every_figure_written(quick):
    """Each figure has a non-blank PNG and a JSON beside it; no temp file is left behind."""
    import matplotlib.image as mpimg

    assert sorted(p.name for p in quick.iterdir()) == sorted([f"{n}.png" for n in FIGS] + [f"{n}.json" for n in FIGS])
    for n in FIGS:
        img = mpimg.imread(quick / f"{n}.png")
        assert img.ndim == 3 and img.shape[0] > 200 and img.shape[1] > 400, (n, img.shape)
        rgb = img[..., :3]
        assert rgb.std() > 0.05, f"{n}.png looks blank"
        assert len(np.unique(rgb.reshape(-1, 3), axis=0)) > 50, f"{n}.png has almost no content"
        assert load(quick, n)["figure"] == n


def test_fig3_eq11_matches_measurement(quick):
    """Fig. 3: one row per (v, α) cell; best-fit σ inside the grid, within 0.1 px RMSE of eq. 11, falling with α."""
    d = load(quick, "fig3")
    cfg = figures.Config.quick_config()
    assert len(d["rows"]) == len(cfg.eq11_v) * len(cfg.eq11_alpha)
    for r in d["rows"]:
        assert not r["at_grid_edge"] and r["mask_pixels"] > 1000, r
        expect = np.sqrt(1 / 12 + (1 - r["alpha"]) / r["alpha"] * r["v"][0] * (1 - r["v"][0]))  # eq. 11, v_x = v_y
        assert r["predicted_sigma"] == pytest.approx(expect, rel=1e-9)
    err = np.array([r["measured_sigma"] - r["predicted_sigma"] for r in d["rows"]])
    assert d["rmse_px"] == pytest.approx(float(np.sqrt(np.mean(err**2))), rel=1e-9)
    assert d["rmse_px"] < 0.1, d["rows"]
    for v in cfg.eq11_v:
        meas = [r["measured_sigma"] for r in sorted(d["rows"], key=lambda r: r["alpha"]) if r["v"][0] == v]
        assert all(b < a for a, b in itertools.pairwise(meas)), (v, meas)


def test_fig6_irregular_drifts_less(quick):
    """Fig. 6: the image under round-robin drifts (> 0.3 px); under the irregular sequence less than half as much."""
    d = load(quick, "fig6")
    rr, irr = d["orders"]["round_robin"], d["orders"]["irregular"]
    assert [r["frame"] for r in rr["rows"]] == [r["frame"] for r in irr["rows"]] and len(rr["rows"]) >= 4
    assert rr["mean_shift_px"] > 0.3, rr["mean_shift_px"]
    assert irr["mean_shift_px"] < 0.5 * rr["mean_shift_px"], (irr["mean_shift_px"], rr["mean_shift_px"])
    # The simulation of the α table says the same over the whole v_x line.
    sim = d["simulation"]["drift_px"]
    assert np.mean(sim["irregular"]) < 0.5 * np.mean(sim["round_robin"])


def test_fig7_alpha_slices(quick):
    """Fig. 7: two 64×64 slices of α_τb in [1/256, 1/4]; the looser τ_b never needs a larger α."""
    d = load(quick, "fig7")
    a = np.array(d["alpha"])
    assert a.shape == (2, len(d["vy"]), len(d["vx"])) == (2, 64, 64)
    assert a.min() >= 1 / 256 - 1e-6 and a.max() <= 0.25 + 1e-6
    assert d["tau_b"][0] < d["tau_b"][1]
    assert np.all(a[1] <= a[0] + 1e-6)
    assert a[0].std() > 0.005  # it depends on v


def test_fig8_tau_b_tradeoff(quick):
    """Fig. 8: PSNR varies with τ_b (≥ 0.5 dB across the sweep) and the blur σ grows from the
    smallest to the largest τ_b."""
    d = load(quick, "fig8")
    rows = d["rows"]
    assert [r["tau_b"] for r in rows] == list(figures.Config.quick_config().tau_b)
    psnr = [r["psnr_mean"] for r in rows]
    assert all(np.isfinite(psnr)) and all(10 < p < 60 for p in psnr), psnr
    assert max(psnr) - min(psnr) >= 0.5, psnr
    assert rows[-1]["blur"]["sigma"] > rows[0]["blur"]["sigma"], [r["blur"] for r in rows]
    # Smaller τ_b, larger α (fewer samples accumulated).
    assert rows[0]["alpha_mean"] > rows[-1]["alpha_mean"]


def test_fig9_eval_map(quick):
    """Fig. 9: eval counts 1..5 only, mostly 1, some more; adaptive evaluation improves the disoccluded pixels."""
    d = load(quick, "fig9")
    w, h = d["size"]
    ev = np.array(d["eval_map"])
    assert ev.shape == (h, w)
    assert d["out_of_range"] == 0 and ev.min() >= 1 and ev.max() <= 5
    hist = {int(k): v for k, v in d["histogram"].items()}
    assert sum(hist.values()) == w * h
    assert hist[1] / (w * h) > 0.8, hist
    assert sum(hist[k] for k in range(2, 6)) > 0, hist
    assert d["quality"]["on"]["psnr_disoccluded"] > d["quality"]["off"]["psnr_disoccluded"], d["quality"]


def test_fig10_tau_e_tradeoff(quick):
    """Fig. 10: a larger τ_ε lags the moving light more (lag in frames) and lowers α."""
    d = load(quick, "fig10")
    rows = d["rows"]
    assert [r["tau_e"] for r in rows] == list(figures.Config.quick_config().tau_e)
    assert all(np.isfinite(r["psnr_mean"]) for r in rows)
    assert rows[-1]["lag_frames_mean"] > rows[0]["lag_frames_mean"] + 0.3, [r["lag_frames_mean"] for r in rows]
    assert rows[0]["alpha_mean"] > rows[-1]["alpha_mean"]


@pytest.mark.parametrize("name", ["fig11", "fig12"])
def test_fig11_fig12_psnr_per_session(quick, name):
    """Figs. 11, 12: every shipped session (brick motions in 11, the rest in 12), PSNR per quality frame per method."""
    d = load(quick, name)
    shipped = sorted(p.stem for p in SESSIONS.glob("*.toml"))
    brick = ["brick_pan", "brick_rotate", "brick_zoom"]
    want = brick if name == "fig11" else [n for n in shipped if n not in brick]
    assert list(d["sessions"]) == want
    for s in d["sessions"].values():
        assert "amortized" in s["methods"] and "noaa" in s["methods"]
        for key, m in s["methods"].items():
            assert m["frames"] == s["quality_frames"], key
            assert all(10 < p < 80 for p in m["psnr"]), (key, m["psnr"])
        assert s["methods"]["ss4"]["psnr_mean"] > s["methods"]["noaa"]["psnr_mean"]
    # Where shading changes, Fig. 12 shows the paper's form of amortized beside the default.
    dynamic = [n for n, s in d["sessions"].items() if "amortized (paper)" in s["methods"]]
    assert (name == "fig12") == bool(dynamic) and ("teapot" in dynamic if dynamic else True), dynamic
    for n in dynamic:
        assert d["sessions"][n]["methods"]["amortized (paper)"]["params"]["shading"] == "paper"


def test_fig13_shading_modes(quick):
    """Fig. 13 analogue: the three shading modes on the teapot, each with its PSNR and state; the relit
    static layer beats lighting the frame's own (aliased) bumps at native resolution."""
    d = load(quick, "fig13")
    q = d["quality"]
    assert list(q) == ["paper", "native", "relight"]
    assert all(10 < v["psnr"] < 80 for v in q.values()), q
    assert q["relight"]["psnr"] > q["native"]["psnr"], q
    assert q["relight"]["state_bytes_per_pixel"] > q["native"]["state_bytes_per_pixel"]


def test_bad_options_write_nothing(tmp_path, capsys):
    """An unknown figure or a bad size: one line naming the option, exit 2, nothing written."""
    out = tmp_path / "figs"
    assert main(["figures", "--only", "fig3,fig99", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--only" in err[0] and "fig99" in err[0], err
    assert main(["figures", "--size", "0x48", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--size" in err[0], err
    assert not out.exists()


def test_progress_bar_and_only(tmp_path, capsys):
    """`--only fig7,fig9` writes just those, with one overall progress bar on stderr that ends at 100 %."""
    out = tmp_path / "figs"
    assert main(["figures", "--quick", "--only", "fig9,fig7", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["fig7.json", "fig7.png", "fig9.json", "fig9.png"]
    err = capsys.readouterr().err
    # The steps' weights add up to the planned total (the bar reaches 100 % only then).
    assert "fig9 adaptive=on" in err and "100%" in err, err
    assert "figures: " in err and "fig7: " in err and "fig9: " in err, err
