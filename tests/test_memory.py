"""Device memory (issue 16, item 5): every method reports the state it keeps between frames
(`state_bytes`) and all the device memory it holds (`device_bytes`, counted by the Method base
class for every method), in summary.json, frames.csv, bench and the GUI labels."""

from __future__ import annotations

import csv
import json
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import BRICK_PAN, renderer
from workbench.cli import main
from workbench.engine.methods import make_method
from workbench.engine.methods.base import FrameOutput, held_device_bytes
from workbench.engine.session import load

W, H = 32, 24
KEYS = ("noaa", "jittered", "ss2", "taa", "amortized")


def test_held_device_bytes_walks_attributes_and_containers(gpu):
    """Arrays in attributes, lists, tuples, dicts and nested objects count once per buffer (views of one buffer
    once); host arrays, skipped objects and renderers other than the root do not count."""
    a = gpu.zeros((100,), np.float32)  # 400 B
    b = gpu.zeros((10, 4), np.float16)  # 80 B
    c = gpu.zeros((7,), np.uint8)  # 7 B
    d = gpu.zeros((3,), np.int32)  # 12 B
    skipped = SimpleNamespace(big=gpu.zeros((1000,), np.float32))
    o = SimpleNamespace(a=a, view=a[10:20], pair=[b, (c,)], by_name={"d": d, "again": a}, host=np.zeros(10 ** 6),
                        nested=SimpleNamespace(more=[b]), skipped=skipped, n=3, name="x", none=None)
    o.self_ref = o
    assert held_device_bytes(o, skip=(skipped,)) == 400 + 80 + 7 + 12
    assert held_device_bytes(o) == 400 + 80 + 7 + 12 + 4000
    assert held_device_bytes(SimpleNamespace(raw=a.base_data)) == 400, "a bare cl.Buffer counts its size"


@pytest.fixture(scope="module")
def rendered(gpu, brick_pan):
    r = renderer(brick_pan, (W, H), gpu)
    s = load(BRICK_PAN)
    out = {}
    for k in KEYS:
        m = make_method(k, r, s.params.get(k), seed=0)
        m.render(0)
        out[k] = (m, m.render(1))
    return r, out


def test_every_method_reports_both(rendered):
    """device_bytes >= state_bytes for every method; noaa and ssN hold nothing between frames; the
    temporal methods hold scratch beyond their state; FrameOutput carries both figures."""
    r, out = rendered
    for k, (m, o) in out.items():
        assert o.state_bytes == m.state_bytes() and o.device_bytes == m.device_bytes(), k
        assert m.device_bytes() >= m.state_bytes(), k
    assert out["noaa"][0].device_bytes() == 0 and out["ss2"][0].device_bytes() == 0
    for k in ("jittered", "taa", "amortized"):
        m = out[k][0]
        assert m.device_bytes() > m.state_bytes() > 0, k


def test_jittered_device_bytes_are_its_buffers(rendered):
    """jittered's total is its two history buffers (the state) plus its failure mask and colour buffers."""
    _, out = rendered
    m = out["jittered"][0]
    assert m.state_bytes() == sum(h.nbytes for h in m.hist)
    assert m.device_bytes() == sum(h.nbytes for h in m.hist) + m.fail.nbytes + m.color.nbytes


def test_renderer_buffers_are_not_a_method_s(rendered):
    """The renderer's scene and frame-record buffers are shared by all methods: counted once, apart."""
    r, out = rendered
    shared = held_device_bytes(r)
    assert shared >= r.d_vertices.nbytes + r.d_triangles.nbytes > 0
    m = out["jittered"][0]
    assert m.device_bytes() == held_device_bytes(m, skip=(r,))


def test_gui_label_shows_memory(rendered):
    """The GUI's method labels carry both figures per pixel."""
    from workbench.gui.model import memory_label

    _, out = rendered
    m, o = out["amortized"]
    label = memory_label(o)
    assert label == f"  {m.state_bytes() / (W * H):.0f} B/px state, {m.device_bytes() / (W * H):.0f} device"
    bare = FrameOutput(o.color, o.evals, 1.0, {})
    assert memory_label(bare) == "", "an output without memory figures (an old recording) gets no memory label"


def test_run_reports_memory(tmp_path, capsys):
    """summary.json and frames.csv have device_bytes beside state_bytes; the printed lines say both per pixel."""
    out = tmp_path / "out"
    assert main(["run", str(BRICK_PAN), "--size", f"{W}x{H}", "--frames", "2", "--gt-samples", "4",
                 "--methods", "noaa,jittered", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    s = json.loads((out / "summary.json").read_text())
    jit = s["methods"]["jittered"]
    assert jit["device_bytes"] > jit["state_bytes"] == 2 * W * H * 8
    assert s["methods"]["noaa"]["device_bytes"] == 0 and s["renderer_device_bytes"] > 0
    rows = list(csv.DictReader((out / "frames.csv").open()))
    assert {r["device_bytes"] for r in rows if r["method"] == "jittered"} == {str(jit["device_bytes"])}
    line = next(ln for ln in printed.splitlines() if ln.startswith("jittered"))
    assert f"{jit['state_bytes'] / (W * H):.1f} B/px state, {jit['device_bytes'] / (W * H):.1f} B/px device memory" \
        in line
