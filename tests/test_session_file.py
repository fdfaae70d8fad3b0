"""Session files: save -> load gives the same session; saving is atomic and keeps paths relative."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from conftest import REPO
from workbench.engine import session as sessions

SHIPPED = sorted((REPO / "sessions").glob("*.toml"))


def _same(a: sessions.Session, b: sessions.Session) -> None:
    for f in ("size", "start", "frames", "methods", "params", "seed", "quality_every", "quality_start", "gt_samples",
              "camera", "name"):
        assert getattr(a, f) == getattr(b, f), f
    assert a.scene_path.resolve() == b.scene_path.resolve()
    assert a.scene.digest() == b.scene.digest()


@pytest.mark.parametrize("path", SHIPPED, ids=[p.stem for p in SHIPPED])
@pytest.mark.parametrize("suffix", [".toml", ".json"])
def test_save_load_round_trip(path: Path, suffix: str, tmp_path: Path):
    """Every shipped session saved elsewhere (TOML and JSON) loads back as the same session."""
    s = sessions.load(path)
    s.params.setdefault("jittered", {})["alpha"] = 0.25
    s.quality_start = 2
    out = tmp_path / "sub" / f"copy{suffix}"
    s.save(out)
    back = sessions.load(out)
    _same(s, back)
    text = out.read_text()
    data = json.loads(text) if suffix == ".json" else None
    if data is not None:
        assert not Path(data["session"]["scene"]).is_absolute()
    assert not list(out.parent.glob(".*.tmp")), "temp files left behind"


def test_save_refuses_scene_only(tmp_path: Path):
    """A scene file run as a session has no session scene path: saving says so instead of writing."""
    from workbench.core.errors import WorkbenchError

    s = sessions.load(REPO / "sessions" / "scenes" / "brick.toml")
    with pytest.raises(WorkbenchError, match="scene"):
        s.save(tmp_path / "x.toml")
    assert not (tmp_path / "x.toml").exists()
