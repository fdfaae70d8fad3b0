"""The architecture is checked: layer contracts (import-linter, pyproject.toml), no import cycle
among the project's modules, and ruff clean.

import-linter reads the package as it installs: workbench.gpu, workbench.shaders and
workbench.sessions live in the top-level gpu/, shaders/ and sessions/ folders (SPEC §2) and only
the installed package nests them, so the package is staged the way pyproject.toml maps it.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
LINT_IMPORTS = [sys.executable, "-c", "import sys; from importlinter.cli import lint_imports_command as c; "
                "sys.exit(c())"]


def ruff() -> str:
    """This venv's ruff (installed with the test extras), else the one on PATH."""
    found = shutil.which("ruff", path=os.pathsep.join([str(BIN), os.environ.get("PATH", "")]))
    assert found, "ruff is not installed (pip install -e '.[test]')"
    return found


def stage(dest: Path) -> Path:
    """Copy the Python files of every package pyproject.toml lists to where a wheel puts them."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    dirs = cfg.get("package-dir", {})
    for pkg in cfg["packages"]:
        src = ROOT / dirs.get(pkg, pkg.replace(".", "/"))
        out = dest / pkg.replace(".", "/")
        out.mkdir(parents=True, exist_ok=True)
        for f in src.glob("*.py"):
            shutil.copy2(f, out / f.name)
    return dest


@pytest.fixture(scope="module")
def staged(tmp_path_factory) -> Path:
    return stage(tmp_path_factory.mktemp("staged"))


def test_layer_contracts(staged):
    """lint-imports: every contract in pyproject.toml is kept (layers; only the engine imports the
    OpenCL backend; only the GUI's views, controls and window import VTK or Qt)."""
    shutil.copy2(ROOT / "pyproject.toml", staged / "pyproject.toml")
    p = subprocess.run([*LINT_IMPORTS, "--no-cache"], cwd=staged, capture_output=True, text=True,
                       env={"PYTHONPATH": str(staged)})
    assert p.returncode == 0, p.stdout + p.stderr
    kept = [ln for ln in p.stdout.splitlines() if ln.rstrip().endswith("KEPT")]
    assert len(kept) >= 3, p.stdout


def test_contracts_can_fail(staged, tmp_path):
    """The contracts see a violation: a core module importing the engine breaks the layers."""
    bad = tmp_path / "bad"
    shutil.copytree(staged, bad)
    f = bad / "workbench" / "core" / "motion.py"
    f.write_text(f.read_text() + "\nfrom workbench.engine import render  # noqa\n")
    p = subprocess.run([*LINT_IMPORTS, "--no-cache"], cwd=bad, capture_output=True, text=True,
                       env={"PYTHONPATH": str(bad)})
    assert p.returncode != 0 and "BROKEN" in p.stdout, p.stdout


def import_cycles(root: Path) -> list[list[str]]:
    """Strongly connected groups of more than one module in the import graph (grimp)."""
    code = ("import grimp, json, sys\n"
            "g = grimp.build_graph('workbench')\n"
            "print(json.dumps({m: sorted(g.find_modules_directly_imported_by(m)) for m in g.modules}))\n")
    p = subprocess.run([sys.executable, "-c", code], cwd=root, capture_output=True, text=True, check=True,
                       env={"PYTHONPATH": str(root)})
    import json

    graph = {m: [d for d in ds if d.startswith("workbench")] for m, ds in json.loads(p.stdout).items()}
    # Tarjan's algorithm.
    index, low, on, stack, out, n = {}, {}, set(), [], [], [0]

    def visit(v: str) -> None:
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, []):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    sys.setrecursionlimit(10_000)
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def test_no_import_cycles(staged):
    """No module reaches itself through imports (a package's __init__ importing its own modules aside)."""
    cycles = [c for c in import_cycles(staged)
              if not all(m == c[0] or m.startswith(c[0] + ".") for m in c)]
    assert not cycles, cycles


def test_cycle_check_can_fail(staged, tmp_path):
    bad = tmp_path / "bad"
    shutil.copytree(staged, bad)
    f = bad / "workbench" / "core" / "motion.py"
    f.write_text(f.read_text() + "\nfrom workbench.core import scene  # noqa\n")  # scene imports motion
    assert any("workbench.core.motion" in c for c in import_cycles(bad))


def test_ruff_clean():
    p = subprocess.run([ruff(), "check", "--no-cache", "."], cwd=ROOT, capture_output=True, text=True)
    assert p.returncode == 0, p.stdout + p.stderr
