"""The stability measures (workbench/experiments/stability.py) on constructed data, where the answer is known,
and the Stability section of BENCHMARKS.md (markers kept, the rest of the file untouched)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from conftest import STATIC_CAMERA, make_scene, wall
from workbench.analysis import stability
from workbench.analysis.stability import Event
from workbench.experiments import stability as stability_report

# {{{ recovery


def series(values, start=0):
    return {start + i: float(v) for i, v in enumerate(values)}


def test_steady_state_is_the_median_of_the_tail():
    """The last third of the measured frames (at least 3): its median, not its mean."""
    p = series([10, 11, 12, 20, 30, 31, 29, 100])  # tail (last 3): 31, 29, 100 -> 31
    assert stability.steady_state(p, 0) == 31
    assert stability.steady_state(p, 0, end=7) == 30  # tail of frames 0..6: 30, 31, 29
    assert stability.steady_state(series([1, 2, 3]), 0) is None  # too few frames to tell


def test_recovery_counts_frames_until_the_psnr_stays_within_1db():
    """A dip at the event, a climb, then a plateau: recovered at the first frame from which every
    later frame (running median of 3) is within 1 dB of the plateau, counted from the event."""
    p = series([30, 30, 30, 30, 12, 18, 24, 28.5, 29.2, 30, 29.8, 30.1, 30], start=0)
    n, steady = stability.recovery_frames(p, event=4)
    assert steady == 30
    assert n == 4  # frame 8 (29.2) is the first of the run that stays above 29
    # One bad frame later on is smoothed away; two in a row restart the count: recovery is where
    # the PSNR *stays* recovered.
    p[11] = 27.0
    assert stability.recovery_frames(p, event=4)[0] == 4
    p[11] = 30.1
    p[9] = p[10] = 27.0
    assert stability.recovery_frames(p, event=4)[0] == 7  # frame 11
    # One lucky frame early on does not count as recovered either.
    p = series([12, 29.5, 14, 16, 24, 28.5, 29.5, 30, 30, 30, 30, 30])
    assert stability.recovery_frames(p, event=0)[0] == 6
    # An event followed by frames already at steady state recovers in 0 frames.
    assert stability.recovery_frames(series([30, 30.2, 29.9, 30, 30.1]), event=0)[0] == 0


def test_recovery_ends_at_the_next_event_and_handles_inf():
    """A segment ends where the next event begins; identical images (PSNR inf) are a steady state."""
    inf = float("inf")
    p = series([20, 25, 30, 30, 30, 30, inf, inf, inf, inf])
    assert stability.recovery_frames(p, 0, end=6) == (2, 30.0)
    assert stability.recovery_frames(p, 6) == (0, inf)
    assert stability.recovery_frames(series([20, 21]), 0) == (None, None)


# }}}

# {{{ error regions and extra evaluations


def test_largest_error_region_is_the_biggest_connected_blob():
    """Per pixel (smooth = 0): two blobs above the threshold and an error below it everywhere; the
    biggest 8-connected blob is found, a diagonal neighbour joins it, sub-threshold error counts for
    nothing."""
    ref = np.zeros((20, 30, 3), np.float32)
    img = ref + 0.05  # everywhere wrong by 0.05 < 0.1
    img[2:5, 3:7] = 0.5  # 12 px
    img[10:16, 10:15, 1] = 0.9  # 30 px, one channel only
    img[16, 15] = 0.9  # diagonal neighbour of (15, 14): 8-connected, joins the blob
    r = stability.largest_error_region(ref, img, smooth=0)
    assert r.area == 31 and r.bbox == (10, 10, 17, 16)
    assert r.share == pytest.approx(31 / 600)
    assert stability.largest_error_region(ref, img, threshold=0.6, smooth=0).area == 31  # 0.5 blob drops out
    assert stability.largest_error_region(ref, ref + 0.05, smooth=0) == stability.Region(0, 0.0, None)
    # Clipped to [0, 1] as PSNR sees them: an overshoot above 1 on a white reference is no error.
    assert stability.largest_error_region(np.ones((4, 4, 3)), np.full((4, 4, 3), 1.7), smooth=0).area == 0


def test_largest_error_region_ignores_aliasing_but_not_a_coherent_error():
    """With the default 3×3 averaging of the signed error: aliasing-like error (±0.3, changing sign
    from pixel to pixel) everywhere forms no region, though per pixel it is one image-wide region;
    a coherent error of 0.3 over 8×10 pixels on top of it is found whole, grown by at most 1 px."""
    ref = np.full((24, 32, 3), 0.5)
    y, x = np.mgrid[0:24, 0:32]
    noise = np.where((x + y) % 2 == 0, 0.3, -0.3)[..., None]
    assert stability.largest_error_region(ref, ref + noise, smooth=0).area == 24 * 32
    assert stability.largest_error_region(ref, ref + noise).area == 0
    img = ref + noise
    img[5:13, 10:20] = ref[5:13, 10:20] + 0.3  # a lag: too bright, coherently
    r = stability.largest_error_region(ref, img)
    r0, c0, r1, c1 = r.bbox
    assert 80 <= r.area <= 10 * 12 and r0 >= 4 and c0 >= 9 and r1 <= 14 and c1 <= 21


def test_extra_eval_share():
    """Evaluations beyond one per pixel over all evaluations; None for a method with no eval map."""
    ev = np.ones((4, 5))
    assert stability.extra_eval_share(ev) == 0.0
    ev[0, :2] = 5  # 8 extra of 28
    assert stability.extra_eval_share(ev) == pytest.approx(8 / 28)
    assert stability.extra_eval_share(None) is None


def test_extra_evals_outside_a_grown_region():
    """Extra evaluations farther than the margin from the region are counted, nearer ones are not."""
    ev = np.ones((10, 10))
    region = np.zeros((10, 10), bool)
    region[4:6, 4:6] = True
    ev[4, 4] = 3  # inside: 2 extra
    ev[4, 7] = 2  # 2 px from the region: inside the margin
    ev[0, 0] = 4  # far: 3 extra
    assert stability.extra_evals_outside(ev, region, margin=2) == 3
    assert stability.extra_evals_outside(ev, region, margin=1) == 4
    assert stability.extra_evals_outside(ev, region, margin=0) == 4


# }}}

# {{{ events and per-method summaries


def test_events_from_the_scene():
    """Cut and switch-on frames are derived; listed events are kept; a frame outside the run (or
    its first frame) is no event of it."""
    cam = dict(STATIC_CAMERA, motion={"type": "cut", "at_frame": 5, "eye": [1, 0, 6], "target": [1, 0, 0]})
    sc = make_scene([wall()], cam, light={"position": [3, 4, 8], "switch_on_frame": 9},
                    events=[{"frame": 2, "kind": "disocclusion"}, {"frame": 0, "kind": "enter"}])
    assert stability.scene_events(sc) == [Event(0, "enter"), Event(2, "disocclusion"), Event(5, "cut"),
                                          Event(9, "light_on")]
    assert stability.scene_events(sc, range(9)) == [Event(2, "disocclusion"), Event(5, "cut")]
    assert stability.scene_events(SimpleNamespace(name="replayed")) == []


def test_light_switch_is_off_before_its_frame():
    """A light with switch_on_frame has colour 0 before it and its colour from it on; it makes the
    scene's shading dynamic (residual buffers, §6)."""
    sc = make_scene([wall()], light={"position": [3, 4, 8], "color": [1, 0.5, 0.25], "switch_on_frame": 3})
    assert np.all(sc.light_at(2)[1] == 0) and np.all(sc.light_at(3)[1] == [1, 0.5, 0.25])
    assert sc.dynamic_shading
    assert not make_scene([wall()]).dynamic_shading


def test_method_summary_from_rows():
    """Recovery per event, flicker max, the largest region (and its frame), extra-eval share."""
    psnr = [30, 30, 30, 30, 15, 22, 29.5, 30, 30, 30, 30, 30]
    rows = [SimpleNamespace(frame=t, psnr=p, flicker=0.01 * t, error_region=(500 if t == 4 else 10),
                            extra_evals=(0.4 if t == 4 else 0.0)) for t, p in enumerate(psnr)]
    rows[0].extra_evals = 0.8  # the first frame's start-up samples are not counted
    s = stability.method_summary(rows, [Event(4, "cut")], end=12)
    assert s["recovery"] == [{"event": "cut", "frame": 4, "frames": 2, "steady_psnr": 30.0}]
    assert s["flicker_max"] == pytest.approx(0.11)
    assert (s["error_region_max_px"], s["error_region_max_frame"]) == (500, 4)
    assert s["extra_eval_share_mean"] == pytest.approx(0.4 / 11) and s["extra_eval_share_max"] == 0.4


def test_all_methods_follows_the_registry():
    """Every registry key and ss2..ss4 (a method registered later is in the list without edits)."""
    from workbench.engine.methods import METHODS

    keys = stability_report.all_methods()
    assert set(METHODS) <= set(keys) and {"ss2", "ss3", "ss4"} <= set(keys)
    assert len(keys) == len(set(keys))


# }}}

# {{{ the BENCHMARKS.md section


def test_write_section_replaces_only_between_markers(tmp_path):
    """A file without markers gets the section appended; with markers, only the text between them
    changes, and notes after the NOTES marker survive a regeneration."""
    p = tmp_path / "BENCHMARKS.md"
    p.write_text("# Benchmarks\n\n## Cost\n\n| a | b |\n")
    stability_report.write_section(p, "table one")
    text = p.read_text()
    assert text.startswith("# Benchmarks\n\n## Cost\n\n| a | b |\n")
    assert f"{stability_report.BEGIN}\n## Stability\n\ntable one\n{stability_report.END}" in text
    p.write_text(text.replace(stability_report.END, f"{stability_report.NOTES}\nby hand\n{stability_report.END}")
                 + "\n## Later section\nkeep\n")
    stability_report.write_section(p, "table two")
    text2 = p.read_text()
    assert "table one" not in text2 and "table two" in text2 and text2.endswith("## Later section\nkeep\n")
    kept = f"table two\n\n{stability_report.NOTES}\nby hand\n{stability_report.END}"
    assert text2.count("## Stability") == 1 and kept in text2
    assert text2.startswith("# Benchmarks\n\n## Cost\n\n| a | b |\n")


def case_summary(psnr_amortized=28.0, light_on_frames=9, extra=0.2):
    return {"size": [10, 10], "methods": {
        k: {"psnr_mean": p, "psnr_min": 25.0, "flicker_mean": 0.01, "evals_per_pixel_mean": e, "ms_per_frame": 5.0,
            "stability": {"recovery": [{"event": "cut", "frame": 3, "frames": 9, "steady_psnr": 30.0},
                                       {"event": "light_on", "frame": 12, "frames": light_on_frames,
                                        "steady_psnr": 30.0},
                                       {"event": "enter", "frame": 21, "frames": None, "steady_psnr": None}],
                          "flicker_max": 0.02, "error_region_max_px": 7, "error_region_max_frame": 3,
                          "extra_eval_share_mean": x, "extra_eval_share_max": x}}
        for k, p, e, x in (("noaa", 29.0, 1.0, None), ("amortized", psnr_amortized, 1.3, extra))}}


def test_markdown_marks_limitations():
    """The §8 marks appear on the amortized row when its figures cross the bars (below no-AA: ghost;
    slow after a light switched on: lag; ≥ 10 % extra evaluations: adaptive), and are explained."""
    rows = stability_report.case_rows("case", case_summary(), residual_share=0.6)
    assert rows[0]["marks"] == [] and rows[1]["marks"] == ["ghost", "lag", "adaptive"]
    md = stability_report.markdown(rows)
    assert "| case | amortized |" in md and "**ghost**, **lag**, **adaptive**" in md
    assert "| 20.0 % | 60.0 % |" in md and "cut@3: 9, light_on@12: 9, enter@21: –" in md
    for k in stability_report.LIMITS:
        assert f"- **{k}**: " in md
    # A slow recovery from a cut is no §8 lag; a recovery that never comes is.
    quiet = stability_report.case_rows("case", case_summary(psnr_amortized=31.0, light_on_frames=2, extra=0.05))
    assert quiet[1]["marks"] == []
    never = stability_report.case_rows("case", case_summary(psnr_amortized=31.0, light_on_frames=None, extra=0.05))
    assert never[1]["marks"] == ["lag"] and "light_on@12: never" in stability_report.markdown(never)
    # The table's PSNR mean can come from capped per-frame values.
    capped = stability_report.case_rows("case", case_summary(), psnr_means={"noaa": 27.0, "amortized": 28.0})
    assert capped[1]["marks"] == ["lag", "adaptive"] and capped[0]["psnr_mean"] == 27.0


def test_capped_psnr_mean():
    rows = [SimpleNamespace(psnr=p) for p in (20.0, float("inf"), 100.0, None)]
    assert stability_report.capped_psnr_mean(rows) == pytest.approx((20 + 60 + 60) / 3)

# }}}


# {{{ where `workbench stability` writes

STRESS_ARGS = ["--size", "32x24", "--frames", "2", "--gt-samples", "4", "--methods", "noaa", "--quiet"]


def test_stability_writes_only_into_out(tmp_path, monkeypatch, capsys):
    """Run from any folder, `workbench stability` writes into --out and nowhere else (it wrote ./BENCHMARKS.md);
    --benchmarks-md PATH also replaces that file's Stability section, keeping the rest."""
    from workbench.cli import main

    case = stability_report.STRESS_DIR / "empty_frame.toml"
    monkeypatch.chdir(tmp_path)
    assert main(["stability", str(case), *STRESS_ARGS, "--out", "o"]) == 0
    written = sorted(str(p.relative_to(tmp_path)) for p in tmp_path.rglob("*") if p.is_file())
    assert written and all(p.startswith("o/") for p in written), written
    assert "o/stability.md" in written and "o/empty_frame/summary.json" in written
    md = tmp_path / "notes" / "B.md"
    md.parent.mkdir()
    md.write_text("# Mine\n\nkept\n")
    assert main(["stability", str(case), *STRESS_ARGS, "--out", "o2", "--benchmarks-md", str(md)]) == 0
    text = md.read_text()
    assert text.startswith("# Mine\n\nkept\n") and stability_report.BEGIN in text and "| empty_frame | noaa |" in text
    assert "--benchmarks-md BENCHMARKS.md" in text
    assert not (tmp_path / "BENCHMARKS.md").exists()


@pytest.mark.parametrize("bad, why", [("nofolder/B.md", "does not exist"), (".", "is a folder")])
def test_stability_bad_benchmarks_md(tmp_path, monkeypatch, capsys, bad, why):
    """A --benchmarks-md that cannot be written is an error before anything renders: exit 2, nothing written."""
    from workbench.cli import main

    monkeypatch.chdir(tmp_path)
    assert main(["stability", str(stability_report.STRESS_DIR / "empty_frame.toml"), *STRESS_ARGS, "--out", "o",
                 "--benchmarks-md", bad]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--benchmarks-md" in err[0] and why in err[0]
    assert list(tmp_path.iterdir()) == []


def test_stability_checks_every_session_first(tmp_path, monkeypatch, capsys):
    """A bad session among good ones is an error before the first case renders: nothing written."""
    from workbench.cli import main

    bad = tmp_path / "bad.toml"
    bad.write_text("[session]\nscene = 'nothere.toml'\n")
    out = tmp_path / "o"
    assert main(["stability", str(stability_report.STRESS_DIR / "empty_frame.toml"), str(bad), *STRESS_ARGS,
                 "--out", str(out)]) == 2
    assert "bad.toml" in capsys.readouterr().err
    assert not out.exists()

# }}}
