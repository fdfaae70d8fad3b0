"""Outputs go where they are asked (issue 16, item 4): run from any folder, every command writes
into its --out and nowhere else (the ground-truth cache aside, under $WORKBENCH_CACHE)."""

from __future__ import annotations

from pathlib import Path

import pytest

from conftest import BRICK_PAN
from workbench.cli import main

COMMANDS = {
    "run": ["run", str(BRICK_PAN), "--size", "32x24", "--frames", "2", "--gt-samples", "4", "--methods", "noaa",
            "--quiet"],
    "bench --profile": ["bench", str(BRICK_PAN), "--size", "32x24", "--frames", "2", "--profile", "--quiet"],
    "bench": ["bench", str(BRICK_PAN), "--size", "32x24", "--frames", "2", "--gt-samples", "4", "--methods",
              "noaa,ss2", "--repeats", "1", "--no-sweep", "--quiet"],
    "figures": ["figures", "--only", "fig7", "--quick", "--quiet"],
}


def files(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*") if p.is_file())


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_writes_only_into_out(tmp_path, monkeypatch, command):
    monkeypatch.chdir(tmp_path)
    assert main([*COMMANDS[command], "--out", "deep/out"]) == 0
    written = files(tmp_path)
    assert written and all(p.startswith("deep/out/") for p in written), written
