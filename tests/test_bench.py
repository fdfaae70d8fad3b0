"""`workbench bench` (issue 6): knob sweeps as settings in one interleaved run, repeats with medians,
per-pass columns, flicker, CSV + Markdown, charts with the Pareto front, the profile and the shader rate.

Everything at 32×24, 3 frames, 16-sample ground truth; no test asserts a speed.
"""

from __future__ import annotations

import csv
import json
import statistics

import numpy as np
import pytest

from conftest import BRICK_PAN, SESSIONS, TINY
from workbench.cli import main
from workbench.engine.session import load
from workbench.experiments import bench

TINY_BENCH = ["--size", "32x24", "--frames", "3", "--quality-every", "2", "--gt-samples", "16", "--quiet"]


def tiny_session(path=BRICK_PAN, methods=("noaa", "ss2", "amortized")):
    s = load(path)
    s.size, s.frames, s.quality_every, s.gt_samples = (32, 24), 3, 2, 16
    s.methods = list(methods)
    return s


# {{{ settings


def test_settings_sweep_each_knob():
    """Each method at the session's parameters first, then its knob's other values; ssN brings n = 2, 3, 4;
    τ_ε is swept only where shading changes over time (otherwise there is no residual to threshold)."""
    s = tiny_session(methods=("noaa", "jittered", "ss3", "amortized"))
    sets = bench.settings(s)
    labels = [x.label for x in sets]
    assert labels[:2] == ["noaa", "jittered"] and [x for x in labels if x.startswith("ss")] == ["ss2", "ss3", "ss4"]
    assert sum(x.key == "jittered" for x in sets) == 1 + sum(a != 0.2 for a in bench.SWEEPS["jittered"]["alpha"])
    taus = [x.param_dict["tau_b"] for x in sets if x.key == "amortized" and "tau_b" in x.param_dict]
    assert sorted(taus) == sorted(bench.SWEEPS["amortized"]["tau_b"])
    assert not any("tau_e" in x.label for x in sets), "brick pan has static shading"
    assert [x.label for x in sets if x.is_default] == ["noaa", "jittered", "ss2", "ss3", "ss4", "amortized"]
    assert len(set(labels)) == len(labels)
    # The variant with the pixel and quadrant centers cast, once; none where the session already casts.
    assert [x.param_dict for x in sets if x.label == "amortized points=cast"] == [{"points": "cast"}]
    s.params["amortized"] = {"points": "cast"}
    assert not any(x.label.endswith("points=cast") for x in bench.settings(s))
    s.params.pop("amortized")
    assert [x.label for x in bench.settings(s, sweep=False)] == list(s.methods)
    dyn = tiny_session(SESSIONS / "moving_light.toml", methods=("amortized",))
    assert dyn.scene.dynamic_shading
    # There the default relights the static layer (no τ_ε): the sweep runs the paper's colour buffers,
    # and the paper's form and edges are variants beside the default.
    labels = {x.label for x in bench.settings(dyn)}
    assert labels >= {f"amortized shading=paper tau_e={v:g}" for v in bench.SWEEPS["amortized"]["tau_e"]}
    assert {"amortized shading=paper", "amortized edges=off", "amortized silhouettes=off"} <= labels
    assert all(x.param_dict.get("shading") == "paper" for x in bench.settings(dyn) if "tau_e" in x.param_dict)
    dyn.params["amortized"] = {"residual": "off"}
    assert not any("tau_e" in x.label for x in bench.settings(dyn)), "residual off: τ_ε does nothing"
    s.params["amortized"] = {"residual": "on"}
    assert any("tau_e" in x.label for x in bench.settings(s)), "residual forced on: τ_ε is a knob"


def test_settings_keep_session_params():
    """A sweep changes only its knob: the session's other parameters stay in every setting of that method."""
    s = tiny_session(methods=("amortized",))
    s.params["amortized"] = {"order": "round_robin", "tau_b": 0.3}
    sets = bench.settings(s)
    assert sets[0].param_dict == {"order": "round_robin", "tau_b": 0.3}
    assert all(x.param_dict["order"] == "round_robin" for x in sets)
    assert "amortized tau_b=0.3" not in [x.label for x in sets], "the session's own value is the default row"


# }}}


# {{{ one tiny bench, every output


@pytest.fixture(scope="module")
def tiny_bench(tmp_path_factory, gpu):
    out = tmp_path_factory.mktemp("bench")
    rc = main(["bench", str(BRICK_PAN), *TINY_BENCH, "--methods", "noaa,jittered,ss2,amortized", "--repeats", "2",
               "--out", str(out)])
    assert rc == 0
    with open(out / "bench.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    return out, rows


def test_bench_rows_per_setting(tiny_bench):
    """bench.csv has one row per setting (the sweeps included), repeats = 2, deterministic quality, and
    every figure the issue asks for: PSNR, SSIM, flicker, ms per frame and per pass, evals, bytes, ratios."""
    _, rows = tiny_bench
    s = tiny_session(methods=("noaa", "jittered", "ss2", "amortized"))
    assert [r["method"] for r in rows] == [x.label for x in bench.settings(s)]
    for col in ("psnr", "ssim", "flip", "flip_max", "flicker", "temporal_error", "lag_frames", "ms_per_frame",
                "wall_ms_per_frame", "ms_shade", "ms_raycast",
                "evals_per_pixel", "state_bytes_per_pixel", "ms_vs_noaa", "ms_vs_ss4"):
        assert all(r[col] != "" for r in rows), col
    assert {r["repeats"] for r in rows} == {"2"} and {r["deterministic"] for r in rows} == {"True"}
    by = {r["method"]: r for r in rows}
    assert float(by["noaa"]["ms_vs_noaa"]) == 1 and float(by["ss4"]["ms_vs_ss4"]) == 1
    # × noaa frame by frame (paired_ratio), the ratio of the ms/frame medians beside it
    a, n = by["amortized"], by["noaa"]
    assert float(a["ms_vs_noaa_of_medians"]) == pytest.approx(float(a["ms_per_frame"]) / float(n["ms_per_frame"]),
                                                             rel=1e-4)
    assert 0 < float(a["ms_vs_noaa"]) and float(a["wall_vs_noaa"]) > 0
    assert float(a["ms_vs_noaa_lo"]) <= float(a["ms_vs_noaa"]) <= float(a["ms_vs_noaa_hi"])  # over the 2 runs
    assert {float(by[k]["evals_per_pixel"]) for k in ("noaa", "ss2", "ss3", "ss4")} == {1, 4, 9, 16}
    for r in rows:  # pass columns are positive times (their medians need not add up to the median frame)
        passes = [float(v) for k, v in r.items() if k.startswith("ms_") and k[3:] in bench.PASS_ORDER and v]
        assert passes and all(p > 0 for p in passes), r["method"]
        assert float(r["ms_min_run"]) <= float(r["ms_per_frame"]) <= float(r["ms_max_run"])
    assert by["amortized"]["ms_gather"] and not by["noaa"]["ms_gather"]
    assert float(by["amortized"]["state_bytes_per_pixel"]) == 34


def test_bench_quality_follows_the_setting(tiny_bench):
    """The sweep really changes the method: jittered's α settings give different PSNRs and flicker, and the
    per-session summary records each label's parameters."""
    out, rows = tiny_bench
    jit = [r for r in rows if r["key"] == "jittered"]
    assert len({r["psnr"] for r in jit}) == len(jit) and len({r["flicker"] for r in jit}) == len(jit)
    summary = json.loads((out / "brick_pan" / "summary.json").read_text())
    assert summary["methods"]["jittered alpha=0.05"]["params"]["alpha"] == 0.05
    assert summary["methods"]["amortized tau_b=0.1"]["params"]["tau_b"] == 0.1
    assert summary["repeats"] == 2 and summary["deterministic"] is True


def test_bench_markdown_and_chart(tiny_bench):
    """bench.md holds the table, the bar lines (Pareto, 8× ss4, 1.5× noaa), the per-pass profile and the
    shader rate; the chart is a real, non-blank PNG."""
    import matplotlib.image as mpimg

    out, _ = tiny_bench
    md = (out / "bench.md").read_text()
    assert "| brick_pan | amortized tau_b=0.1 |" in md
    assert "Pareto front" in md and "faster than ss4" in md and "noaa's frame time" in md
    assert "## Per-pass profile" in md and "| brick_pan | amortized | gather |" in md
    assert "## Shader evaluation rate" in md and "plain loop" in md
    img = mpimg.imread(out / "brick_pan_chart.png")
    assert img.shape[0] > 300 and img.shape[1] > 600 and img[..., :3].std() > 0.05
    assert "| SSIM | FLIP | flicker |" in md
    img = mpimg.imread(out / "brick_pan_flip_chart.png")  # FLIP against ms, beside the PSNR chart
    assert img.shape[0] > 300 and img.shape[1] > 400 and img[..., :3].std() > 0.05
    assert not list(out.glob(".*.tmp"))


# }}}


def test_one_setting_alone_matches_the_interleaved_run(gpu):
    """run_setting (the unit a worker gets) renders the same frames as the same setting inside the
    interleaved run: methods share no state, so order and company do not change a pixel."""
    s = tiny_session(methods=("noaa", "amortized"))
    sets = bench.settings(s)[:3]  # noaa, amortized, amortized tau_b=0.1
    together = bench.run_settings("brick_pan", s, sets, repeats=1, progress=False).runs[0].rows
    alone = bench.run_setting(s, sets[2])
    want = [(r.frame, r.psnr, r.ssim, r.flicker, r.evals_mean) for r in together if r.method == sets[2].label]
    assert [(r.frame, r.psnr, r.ssim, r.flicker, r.evals_mean) for r in alone] == want
    assert any(r.flicker is not None for r in alone), "flicker is measured (ground truth at t - 1 too)"


def _row(method, key, psnr, ms, evals, **kw):
    r = {"session": "s", "method": method, "key": key, "params": "", "psnr": psnr, "ms_per_frame": ms,
         "evals_per_pixel": evals, "state_bytes_per_pixel": 34.0, "ms_vs_noaa": None, "ms_vs_ss4": None,
         "wall_vs_noaa": None, "wall_vs_ss4": None}
    r.update(kw)
    return r


def test_bars_pareto_and_speed():
    """The Pareto bar fails exactly when another method is at least as cheap and as good (strictly one);
    the speed bars read the ratios: 8× faster than ss4 and at most 1.5× noaa."""
    rows = [_row("noaa", "noaa", 20, 10, 1), _row("ss4", "ss4", 30, 100, 16),
            _row("amortized", "amortized", 28, 14, 1.1, ms_vs_noaa=1.4, ms_vs_ss4=0.14, wall_vs_noaa=1.6,
                 wall_vs_ss4=0.1)]
    lines = bench.bars(rows)
    assert all(ln.startswith("PASS") for ln in lines if "Pareto" in ln)
    assert any(ln.startswith("PASS") and "7.1x faster" not in ln and "10.0x faster" in ln for ln in lines)
    assert any(ln.startswith("FAIL") and "7.1x faster than ss4" in ln for ln in lines)
    assert any(ln.startswith("PASS") and "1.40x noaa" in ln for ln in lines)
    assert any(ln.startswith("FAIL") and "1.60x noaa" in ln for ln in lines)
    rows.append(_row("jittered alpha=0.1", "jittered", 28, 12, 1))  # cheaper and as good: dominates
    lines = bench.bars(rows)
    assert next(ln for ln in lines if "Pareto" in ln and ln.startswith("FAIL")).endswith(
        "(dominated by jittered alpha=0.1)")
    assert any("evals per pixel" in ln and ln.startswith("FAIL") for ln in lines)
    assert bench.dominated_by((1.0, 5.0), [(1.0, 5.0)]) == [], "an equal point does not dominate"


def test_plain_shade_rate(gpu, brick_pan):
    """The plain loop shades one frame of surface records with the real shade kernel; every work-group size
    tried gives the same colours as Renderer.shade, and the rates are positive."""
    from conftest import renderer
    from workbench.experiments.kernel_rate import plain_shade_rate

    r = renderer(brick_pan, TINY, gpu)
    res = plain_shade_rate(r, 0, launches=2, local_sizes=(8, 64))
    assert res["samples"] == TINY[0] * TINY[1] and res["samples_per_s"] > 0
    assert all(v["samples_per_s"] > 0 for v in res["by_local_size"].values())
    surf = r.cast(0, r.pixel_centers())
    want = r.shade(0, surf).get()
    g = r.gpu
    for local in (8, 64):
        out = g.empty((surf.n, 4), np.float32)
        items = -(-surf.n // g.lanes)  # LANES samples per work-item
        padded = -(-items // local) * local
        r.shade_pass((padded,), local_size=(local,), r_p_obj=surf.p_obj, r_n_obj=surf.n_obj, r_frame=r.frame(0),
                     r_material=r.d_material, r_params=r.d_params, rw_color=out, rw_static=r.no_static, n=surf.n)
        np.testing.assert_array_equal(out.get(), want)
    g.take_timings()


def test_profile_command(tmp_path, capsys, gpu):
    """`workbench bench --profile` writes the per-pass shares of noaa, ss4 and amortized, without ground truth."""
    assert main(["bench", str(BRICK_PAN), "--size", "32x24", "--frames", "3", "--profile", "--quiet",
                 "--out", str(tmp_path)]) == 0
    md = (tmp_path / "profile.md").read_text()
    assert "| brick_pan | amortized | gather |" in md and "| brick_pan | ss4 | shade |" in md
    assert "host, outside passes" in md and "plain loop" in md
    assert "Run by run:" in md  # --repeats' default of 3: the ratio's spread from run to run
    with open(tmp_path / "profile.csv", newline="") as fh:
        assert [r["method"] for r in csv.DictReader(fh)] == ["noaa", "ss4", "amortized"]


def test_profile_repeats_are_interleaved_runs_and_medians_of_their_medians(monkeypatch, gpu):
    """--profile --repeats R runs every method's frames R times and reports, per method and pass, the
    median over the runs of each run's median (it ran once whatever --repeats said)."""
    from workbench.engine.loop import Rendered
    from workbench.engine.methods.base import FrameOutput

    s = load(BRICK_PAN)
    s.size, s.frames = (16, 12), 3
    # Each run's ms per frame; the median of the runs' medians (2, 11, 20 -> 11) is not the median
    # of all nine (10): the two ways of pooling are told apart. amortized: the same + 100.
    table = [[1.0, 2.0, 3.0], [10.0, 11.0, 12.0], [4.0, 20.0, 21.0]]
    calls: list[tuple[str, int]] = []
    seen = {"noaa": 0, "amortized": 0}

    def fake_loop(methods, jobs):
        for key, t in jobs:
            n = seen[key]
            seen[key] += 1
            ms = table[n // 3][n % 3] + (100.0 if key == "amortized" else 0.0)
            calls.append((key, t))
            out = FrameOutput(color=np.zeros((12, 16, 3), np.float32), evals=np.ones((12, 16)), rays_per_pixel=1.0,
                              ms={"shade": ms, "gather": 2 * ms})
            yield Rendered(key, t, out, ms)

    monkeypatch.setattr(bench, "loop_frames", fake_loop)
    rows = bench.profile_frames(s, ("noaa", "amortized"), progress=False, repeats=3)
    frames = list(s.frame_range)
    assert len(calls) == 3 * 2 * len(frames) and [t for k, t in calls if k == "noaa"] == frames * 3
    by = {r["method"]: r for r in rows}
    for k, base in (("noaa", 0.0), ("amortized", 100.0)):
        assert by[k]["repeats"] == 3
        assert by[k]["ms_per_frame"] == pytest.approx(3 * (11.0 + base))  # shade + gather = 3 ms
        assert by[k]["ms_gather"] == pytest.approx(2 * (11.0 + base))
    # × noaa frame by frame: each run's median of a(t) / noaa(t) (101, 51, 34.3; 11, 10.1, 9.3; 26, 6, 5.8),
    # the median over the runs; the ratio of the ms columns beside it
    assert by["amortized"]["ms_vs_noaa"] == pytest.approx(111 / 11)
    assert by["amortized"]["ms_vs_noaa_of_medians"] == pytest.approx(by["amortized"]["ms_per_frame"]
                                                                     / by["noaa"]["ms_per_frame"])
    # the ratio run by run (each run's medians: 3 · (2, 11, 20) and 3 · (102, 111, 120)): its spread
    assert by["amortized"]["ms_vs_noaa_lo"] == pytest.approx(120 / 20)
    assert by["amortized"]["ms_vs_noaa_hi"] == pytest.approx(102 / 2)
    assert by["noaa"]["ms_vs_noaa_lo"] == by["noaa"]["ms_vs_noaa_hi"] == pytest.approx(1.0)


def test_paired_ratio_under_a_load_change():
    """× noaa pairs each frame with noaa's of the same frame (rendered beside it): a load change part
    way through a run (both methods 2× slower from one frame on) leaves it at the true 1.25, where the
    ratio of the two medians falls on either side of the change (here 100 / 40 = 2.5)."""
    noaa = {t: 40.0 if t <= 12 else 80.0 for t in range(25)}
    amortized = {t: 1.25 * (40.0 if t <= 11 else 80.0) for t in range(25)}  # frame 12 under the load already
    assert statistics.median(amortized.values()) / statistics.median(noaa.values()) == pytest.approx(2.5)
    med, lo, hi = bench.paired_ratio([amortized], [noaa])
    assert med == lo == hi == pytest.approx(1.25)
    # over runs: the median of the runs' medians, and their spread; frames one method lacks are not paired
    med, lo, hi = bench.paired_ratio([amortized, {0: 30.0, 1: 30.0, 99: 1.0}], [noaa, {0: 20.0, 1: 20.0}])
    assert (med, lo, hi) == pytest.approx((1.375, 1.25, 1.5))
    assert bench.paired_ratio([{0: 1.0}], [{1: 1.0}]) is None


@pytest.mark.parametrize("n", [2, 3, 4, 7, 19])
def test_interleaved_order_is_balanced_for_the_method_before(n):
    """The loop's order (loop.interleaved): every method at frame t before any at t + 1; over one cycle
    of orders every method comes right after every other equally often and sits at every position
    equally often (a method costs more right after ss4: no setting may be its neighbour every frame).
    For two methods it is forward, then reversed."""
    from collections import Counter

    from workbench.engine.loop import balanced_orders, interleaved

    labels = [f"m{i}" for i in range(n)]
    cycle = len(balanced_orders(n))
    assert cycle == (n if n % 2 == 0 else 2 * n)
    jobs = list(interleaved(labels, range(10, 10 + 2 * cycle)))
    frames = [jobs[i : i + n] for i in range(0, len(jobs), n)]
    for i, f in enumerate(frames):
        assert sorted(k for k, _ in f) == sorted(labels) and {t for _, t in f} == {10 + i}
    orders = [[k for k, _ in f] for f in frames[:cycle]]
    after = Counter((a, b) for o in orders for a, b in zip(o, o[1:]))
    assert len(after) == n * (n - 1) and len(set(after.values())) == 1, after
    at = Counter((k, i) for o in orders for i, k in enumerate(o))
    assert len(at) == n * n and len(set(at.values())) == 1
    if n == 2:
        assert orders == [["m0", "m1"], ["m1", "m0"]]


def test_bad_repeats(tmp_path, capsys):
    """--repeats 0 is bad input: one line naming the option, exit 2, nothing written."""
    out = tmp_path / "out"
    assert main(["bench", str(BRICK_PAN), *TINY_BENCH, "--repeats", "0", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--repeats" in err[0]
    assert not out.exists()


def _session_rows(name, a_psnr, s4_psnr=30.0, evals=1.1, jittered=True, ss4=True, repeats=1):
    rows = [_row("noaa", "noaa", 20, 10, 1), _row("amortized", "amortized", a_psnr, 14, evals, ms_vs_noaa=1.4,
                                                  wall_vs_noaa=1.4, repeats=repeats, deterministic=True)]
    if ss4:
        rows.append(_row("ss4", "ss4", s4_psnr, 100, 16))
        rows[1].update(ms_vs_ss4=0.1, wall_vs_ss4=0.1)
    if jittered:
        rows.append(_row("jittered", "jittered", 25, 12, 1))
    for r in rows:
        r["session"] = name
    return rows


def test_bars_ss4_sessions_stated_as_tested():
    """'amortized >= ss4 on two thirds of the sessions' is checked only with 3 sessions or more, and says so:
    1 session is NOT TESTED (it was 'PASS ... 1 of 1 sessions (bar 2 of 3)'); 3 sessions need 2, 4 need 3."""
    one = bench.bars(_session_rows("a", 31))
    line = next(ln for ln in one if "ss4 on" in ln)
    assert line.startswith("NOT TESTED") and "has 1" in line and "1 of 1" in line
    three = _session_rows("a", 31) + _session_rows("b", 31) + _session_rows("c", 29)
    line = next(ln for ln in bench.bars(three) if "ss4 on" in ln)
    assert line == "PASS amortized >= ss4 on 2 of 3 sessions (bar 2 of 3: two thirds)"
    four = three + _session_rows("d", 29)
    line = next(ln for ln in bench.bars(four) if "ss4 on" in ln)
    assert line == "FAIL amortized >= ss4 on 2 of 4 sessions (bar 3 of 4: two thirds)"


def test_bars_no_session_exempt_by_name():
    """The evals bar is checked on every session: a session named 'zoom' fails it exactly like any other."""
    for name in ("brick_zoom", "other"):
        lines = bench.bars(_session_rows(name, 31, evals=1.49))
        assert f"FAIL {name}: 1.490 evals/px (bar 1.2)" in lines
        assert f"PASS {name}: 1.100 evals/px (bar 1.2)" in bench.bars(_session_rows(name, 31, evals=1.1))


def test_bars_not_tested_when_the_data_is_missing():
    """A bar whose reference is not in the session is NOT TESTED, with the reason, never PASS."""
    lines = bench.bars(_session_rows("s", 31, jittered=False, ss4=False))
    assert "NOT TESTED s: amortized - jittered >= +2 dB (no jittered setting)" in lines
    assert "NOT TESTED s: 8x faster than ss4 per frame, sum of passes (no ss4 in this session)" in lines
    assert "NOT TESTED s: the same quality in every repeat (1 run; --repeats 2 or more)" in lines
    assert not any("ss4" in ln and ln.startswith(("PASS", "FAIL")) for ln in lines)
    assert bench.bars([_row("noaa", "noaa", 20, 10, 1)]) == [
        "NOT TESTED s: the amortized bars (no amortized setting in this session)",
        "NOT TESTED amortized >= ss4 on two thirds of the sessions (needs 3 sessions with both measured, has 0)"]
    rep = bench.bars(_session_rows("s", 31, repeats=3))
    assert "PASS s: the same PSNR, SSIM and flicker bit for bit in all 3 repeats" in rep


def test_bench_reports_device_memory(tiny_bench):
    """bench.csv has the method's whole device memory beside its state; bench.md states both."""
    out, rows = tiny_bench
    by = {r["method"]: r for r in rows}
    a = by["amortized"]
    assert float(a["device_bytes_per_pixel"]) > float(a["state_bytes_per_pixel"]) == 34
    assert float(by["noaa"]["device_bytes"]) == 0
    md = (out / "bench.md").read_text()
    assert "device B/px" in md and "state B/px" in md
    assert f"INFO brick_pan: {float(a['device_bytes_per_pixel']):.1f} B/px of device memory held by the method" in md
    assert "NOT TESTED amortized >= ss4 on two thirds of the sessions" in md and "(bar 2 of 3)" not in md


def test_bench_reports_default_and_best_setting(tiny_bench):
    """§6.2 picks τ_ε by the best PSNR: the bars state the default beside the best of the amortized settings."""
    out, rows = tiny_bench
    amo = [r for r in rows if r["key"] == "amortized" and r["psnr"] not in (None, "")]
    best = max(amo, key=lambda r: float(r["psnr"]))
    default = next(r for r in amo if r["method"] == "amortized")
    md = (out / "bench.md").read_text()
    line = next(x for x in md.splitlines() if "amortized default" in x)
    assert f"default {float(default['psnr']):.2f} dB; best of {len(amo)} settings {float(best['psnr']):.2f} dB" in line
