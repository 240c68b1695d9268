"""experiments/: every script imports as ``experiments.NAME.script`` without doing work, the
packages never import it, no experiment imports the tests, and the cheapest scripts remake
their saved tables from the shipped files.

Two scripts are run end to end, the cheapest ones: ``retraining_before_after.summarise`` and
``mcg_ddim_resampling.summarise`` read saved metrics that are in the repository and remake their
tables in about a second. Every other script needs what the repository does
not ship (``data/compact``, the evaluation's cache of completions under ``results/cache``, a
model run) or runs for minutes to hours (regressions, training a U-Net, sampling), so importing
it is what is checked here.
"""

from __future__ import annotations

import ast
import importlib
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ROOT / "experiments"
PACKAGES = ("relightify", "datagen", "evaluation", "envmaps", "uvmaps", "mitsuba_backend")


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path) -> set[str]:
    """Every module a file imports (absolute names; relative imports resolved to none)."""
    names: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return names


EXPERIMENT_FILES = sorted(EXPERIMENTS.rglob("*.py"))


def test_experiments_hold_scripts():
    assert (EXPERIMENTS / "__init__.py").is_file()
    assert len([p for p in EXPERIMENT_FILES if p.name != "__init__.py"]) >= 10


@pytest.mark.parametrize("path", EXPERIMENT_FILES, ids=lambda p: module_name(p))
def test_experiment_module_imports_without_running(path, capsys):
    module = importlib.import_module(module_name(path))
    assert module.__name__ == module_name(path)
    out = capsys.readouterr()
    assert out.out == "", f"{module.__name__} printed at import: work outside main()"


@pytest.mark.parametrize("path", [p for p in EXPERIMENT_FILES if p.name != "__init__.py"],
                         ids=lambda p: module_name(p))  # fmt: skip
def test_experiment_script_guards_its_work(path):
    tree = ast.parse(path.read_text())
    guarded = any(isinstance(node, ast.If) and "__main__" in ast.unparse(node.test)
                  for node in tree.body)  # fmt: skip
    assert guarded, f'{module_name(path)} has no `if __name__ == "__main__":`'


def test_no_package_imports_experiments():
    offenders = [f"{path.relative_to(ROOT)}: {name}"
                 for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))
                 for name in imported_modules(path)
                 if name == "experiments" or name.startswith("experiments.")]  # fmt: skip
    assert offenders == []


def test_no_experiment_imports_tests():
    offenders = [f"{path.relative_to(ROOT)}: {name}" for path in EXPERIMENT_FILES
                 for name in imported_modules(path)
                 if name == "tests" or name.startswith("tests.")]  # fmt: skip
    assert offenders == []


def test_import_scan_sees_both_import_forms(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text("import experiments.a.b\nfrom tests.helpers import x\nfrom . import y\n")
    assert imported_modules(probe) == {"experiments.a.b", "tests.helpers"}


def test_before_after_summary_remakes_its_saved_table():
    folder = EXPERIMENTS / "retraining_before_after"
    proc = subprocess.run(
        [sys.executable, "-m", "experiments.retraining_before_after.summarise"],
        cwd=ROOT, capture_output=True, text=True, timeout=120, check=True,
    )  # fmt: skip
    assert proc.stdout == (folder / "table.md").read_text()


def test_resampling_summary_remakes_its_saved_val_table(tmp_path):
    folder = EXPERIMENTS / "mcg_ddim_resampling"
    runs = {
        "MCG+DDIM, jump_n_sample 1 (reflectance_step 2)": "reflectance_step/val/rho2",
        "jump_n_sample 2": "mcg_ddim_resampling/val/jumps2",
        "jump_n_sample 4 (default now)": "mcg_ddim_resampling/val/jumps4",
        "jump_n_sample 8 (over the cost cap)": "mcg_ddim_resampling/val/jumps8",
    }
    out = tmp_path / "table.md"
    args = [f"{label}=experiments/{run}:mcg_ddim" for label, run in runs.items()]
    script = "experiments.mcg_ddim_resampling.summarise"
    subprocess.run(
        [sys.executable, "-m", script, "--out", str(out), *args],
        cwd=ROOT, capture_output=True, text=True, timeout=120, check=True,
    )  # fmt: skip
    assert out.read_text() == (folder / "val" / "table.md").read_text()
