"""``python -m evaluation.compare``: is run B better than run A, or is it one draw's luck?

    python -m evaluation.compare --a experiments/mcg_ddim_resampling/test/jumps4 \
        --b experiments/lighting_variety/test --out experiments/lighting_variety/compare_test
    python -m evaluation.compare --a RUN_SEED0 RUN_SEED1 --b OTHER_SEED0 OTHER_SEED1 ...

A run is an evaluation folder: a ``metrics.csv`` of ``evaluation.multipie_table`` or
``evaluation.reflectance_psnr``, or a folder holding those commands' folders (both are read;
a row found in both, the same completion, counts once). Several folders on one side are draws
of the same samples (other ``--seed`` values): each sample's value is their mean (the table's
last column says how many draws each side has of each measure: a ``--yaws 0`` run adds none
to the other yaws).

Each measure is paired by sample: the hidden-texture PSNR at each |yaw| (a sample's mean over
both signs of the yaw) and, from the 0° view, the diffuse albedo, specular albedo and normals
PSNR. Over the samples that both sides have, the table gives the mean of A and of B, the mean
difference B - A, its standard error (the samples' standard deviation of the difference over
sqrt(n)), the 95% confidence interval of Student's t with n - 1 degrees of freedom, and on how
many samples B is higher. The interval is over samples and draws as sampled: with 8 samples
and one draw each it is wide, which is the point. ``compare.png`` draws the differences and
their intervals.
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from evaluation.tables import Table, write_tables

__all__ = ["CompareConfig", "Paired", "main", "paired", "read_runs", "run", "sample_values"]

_COMMANDS = ("multipie_table", "reflectance_psnr")
_MAPS = (("psnr_diffuse_albedo", "Ad"), ("psnr_specular_albedo", "As"), ("psnr_normals", "N"))


@dataclass
class CompareConfig:
    """``python -m evaluation.compare``: paired differences of two evaluation runs."""

    a: list[Path] = field(default_factory=list)
    """Run A (the baseline): one or more evaluation folders (draws of the same samples)."""
    b: list[Path] = field(default_factory=list)
    """Run B: one or more evaluation folders."""
    method_a: str = "mcg_ddim"
    """The method of A's rows to compare."""
    method_b: str = "mcg_ddim"
    """The method of B's rows to compare."""
    label_a: str = "A"
    label_b: str = "B"
    out: Path = Path("results/compare")
    """Output folder: table.md / .csv / .tex, compare.png, config.json."""


@dataclass
class Paired:
    """One measure's paired comparison over ``n`` samples."""

    measure: str
    n: int
    mean_a: float
    mean_b: float
    diff: float
    se: float
    low: float
    high: float
    b_higher: int


def _metrics_files(folder: Path) -> list[Path]:
    folder = Path(folder)
    if (folder / "metrics.csv").is_file():
        return [folder / "metrics.csv"]
    found = [
        folder / c / "metrics.csv" for c in _COMMANDS if (folder / c / "metrics.csv").is_file()
    ]
    if not found:
        raise ValueError(
            f"{folder}: no metrics.csv (of evaluation.multipie_table or "
            "evaluation.reflectance_psnr) in it or in its multipie_table/ or reflectance_psnr/"
        )
    return found


def read_runs(folder: Path, method: str) -> list[dict]:
    """The rows of ``method`` in a run folder, each (sample, yaw) once."""
    rows: dict[tuple[str, int], dict] = {}
    for path in _metrics_files(folder):
        with open(path, newline="") as f:
            for r in csv.DictReader(f):
                if r.get("method") == method:
                    rows.setdefault((r["sample"], int(float(r["yaw"]))), r)
    if not rows:
        raise ValueError(f"{folder}: no rows of method {method!r}")
    return list(rows.values())


def _value(row: dict, column: str) -> float:
    try:
        return float(row.get(column, "nan"))
    except ValueError:
        return math.nan


def sample_values(rows: list[dict]) -> dict[str, dict[str, float]]:
    """measure -> sample -> value: hidden T at each |yaw| (mean over the signs), and the
    reflectance PSNRs at yaw 0; NaNs left out."""
    acc: dict[str, dict[str, list[float]]] = {}
    for r in rows:
        yaw = int(float(r["yaw"]))
        picks = [(f"hidden T {abs(yaw)}°", "psnr_hidden")]
        if yaw == 0:
            picks += [(name, column) for column, name in _MAPS]
        for measure, column in picks:
            v = _value(r, column)
            if not math.isnan(v):
                acc.setdefault(measure, {}).setdefault(r["sample"], []).append(v)
    return {m: {s: float(np.mean(v)) for s, v in by.items()} for m, by in acc.items()}


def _side(folders: list[Path], method: str) -> tuple[dict[str, dict[str, float]], dict[str, int]]:
    """Each sample's value averaged over the draws (folders) that have it, and per measure the
    number of draws that have it."""
    draws = [sample_values(read_runs(f, method)) for f in folders]
    out: dict[str, dict[str, float]] = {}
    counts = {m: sum(m in d for d in draws) for m in set().union(*draws)}
    for measure in counts:
        samples = {s for d in draws for s in d.get(measure, {})}
        out[measure] = {
            s: float(np.mean([d[measure][s] for d in draws if s in d.get(measure, {})]))
            for s in samples
        }
    return out, counts


def paired(measure: str, a: dict[str, float], b: dict[str, float]) -> Paired | None:
    """The paired comparison over the samples both have; None with fewer than 2."""
    from scipy import stats

    common = sorted(set(a) & set(b))
    if len(common) < 2:
        return None
    xa = np.array([a[s] for s in common])
    xb = np.array([b[s] for s in common])
    d = xb - xa
    n = len(d)
    se = float(d.std(ddof=1) / math.sqrt(n))
    half = float(stats.t.ppf(0.975, n - 1)) * se
    mean = float(d.mean())
    return Paired(measure, n, float(xa.mean()), float(xb.mean()), mean, se, mean - half,
                  mean + half, int((d > 0).sum()))  # fmt: skip


def _order(measure: str) -> tuple[int, int]:
    if measure.startswith("hidden T "):
        return 0, int(measure.removeprefix("hidden T ").rstrip("°"))
    return 1, [name for _, name in _MAPS].index(measure)


def _plot(path: Path, results: list[Paired], label_a: str, label_b: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from uvmaps.image_io import atomic_path

    fig, ax = plt.subplots(figsize=(6.0, 0.45 * len(results) + 1.2))
    y = np.arange(len(results))[::-1]
    for yi, r in zip(y, results, strict=True):
        colour = "tab:green" if r.low > 0 else "tab:red" if r.high < 0 else "tab:grey"
        ax.errorbar(r.diff, yi, xerr=[[r.diff - r.low], [r.high - r.diff]], fmt="o",
                    color=colour, capsize=3)  # fmt: skip
    ax.axvline(0.0, color="black", lw=0.8)
    ax.set_yticks(y, [f"{r.measure} (n={r.n})" for r in results])
    ax.set_xlabel(f"PSNR difference {label_b} - {label_a} (dB), 95% interval")
    ax.set_title(f"{label_b} against {label_a}, paired by sample", fontsize=10)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png", dpi=120)
    plt.close(fig)


def run(cfg: CompareConfig) -> Path:
    """Write the comparison's table, figure and config; returns the output folder."""
    from uvmaps.cli import write_config

    if not cfg.a or not cfg.b:
        raise ValueError("--a and --b each need at least one evaluation folder")
    (side_a, draws_a), (side_b, draws_b) = _side(cfg.a, cfg.method_a), _side(cfg.b, cfg.method_b)
    results = [p for m in sorted(set(side_a) & set(side_b), key=_order)
               if (p := paired(m, side_a[m], side_b[m])) is not None]  # fmt: skip
    if not results:
        raise ValueError("the runs have no measure with at least 2 samples in common")
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    a, b = cfg.label_a, cfg.label_b
    table = Table(
        f"{b} ({cfg.method_b}) against {a} ({cfg.method_a}), PSNR dB, paired by sample",
        ["measure", "samples", a, b, f"{b} - {a}", "standard error", "95% interval",
         f"samples where {b} is higher", "draws A / B"],
        note="The interval is Student's t over the samples (n - 1 degrees of freedom); one that "
        "holds 0 means the runs are not told apart on these samples.",
    )  # fmt: skip
    for r in results:
        table.add(r.measure, r.n, r.mean_a, r.mean_b, r.diff, r.se,
                  f"[{r.low:+.2f}, {r.high:+.2f}]", f"{r.b_higher} of {r.n}",
                  f"{draws_a[r.measure]} / {draws_b[r.measure]}")  # fmt: skip
    write_tables(out, [table])
    _plot(out / "compare.png", results, a, b)
    write_config(out / "config.json", cfg)
    return out


def main(argv: list[str] | None = None) -> int:
    from uvmaps.cli import table_main

    return table_main("evaluation.compare", CompareConfig, run, (ValueError, OSError), argv,
                      __doc__.splitlines()[0])  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
