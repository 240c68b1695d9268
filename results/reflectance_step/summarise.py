"""The MCG step on the reflectance channels (``--sampler-param reflectance_step=R``): one table
from the saved metrics of each run's ``multipie_table`` and ``reflectance_psnr``.

    python results/reflectance_step/summarise.py        # the test runs: writes ./table.md
    python results/reflectance_step/summarise.py val    # the val runs: writes val/table.md

Each run folder, ``rho*/`` (one draw), ``mean4_rho*/`` (``--posterior-samples 4``) or
``steps500_rho*/`` (``--sampler-param num_steps=500``), holds
``multipie_table/metrics.csv`` (the classical methods and MCG+DDIM) and
``reflectance_psnr/metrics.csv`` (MCG+DDIM, the same cached draws); the train mean maps' row
comes from ``reflectance_psnr``'s own ``table.csv``. Hidden-texture PSNR is the mean over
samples and both signs of a yaw (as ``table.md``); reflectance is from the 0° view.
"""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from pathlib import Path

HERE = Path(__file__).parent
YAWS = (0, 30, 60, 90)
CLASSICAL = ("mean", "mirror", "biharmonic")
MAPS = (("psnr_diffuse_albedo", "Ad"), ("psnr_specular_albedo", "As"), ("psnr_normals", "N"),
        ("psnr_si_diffuse_albedo", "Ad up to exposure"))  # fmt: skip


PREFIXES = {"mean4_": "mean of 4 draws, ", "steps500_": "500 DDIM steps, "}
"""Folder-name prefixes of the runs with another setting besides the step, and their label."""


def _mean(values: list[float]) -> float:
    return sum(values) / len(values)


def hidden_texture(metrics: Path) -> dict[tuple[str, int], float]:
    """(method, |yaw|) -> mean hidden-texture PSNR."""
    by: dict[tuple[str, int], list[float]] = defaultdict(list)
    with metrics.open() as f:
        for row in csv.DictReader(f):
            by[(row["method"], abs(int(row["yaw"])))].append(float(row["psnr_hidden"]))
    return {k: _mean(v) for k, v in by.items()}


def reflectance(metrics: Path, method: str) -> dict[str, float]:
    """column -> mean PSNR of ``method`` from the 0° view."""
    with metrics.open() as f:
        rows = [r for r in csv.DictReader(f) if r["method"] == method and int(r["yaw"]) == 0]
    return {col: _mean([float(r[col]) for r in rows]) for col, _ in MAPS}


def train_mean_maps(table_csv: Path) -> dict[str, float]:
    lines = table_csv.read_text().splitlines()
    start = next(i for i, line in enumerate(lines) if line.startswith("method,"))
    rows = list(csv.DictReader(lines[start:]))
    row = next(r for r in rows if r.get("method") == "train mean maps")
    names = {
        "psnr_diffuse_albedo": "Ad PSNR",
        "psnr_specular_albedo": "As PSNR",
        "psnr_normals": "N PSNR",
        "psnr_si_diffuse_albedo": "Ad PSNR up to exposure",
    }
    return {col: float(row[names[col]]) for col, _ in MAPS}


def main() -> None:
    folder = HERE / (sys.argv[1] if len(sys.argv) > 1 else "")
    found = [*sorted(folder.glob("rho*")), *sorted(folder.glob("*_rho*"))]
    runs = [p for p in found if (p / "reflectance_psnr" / "metrics.csv").is_file()]
    if not runs:
        raise SystemExit(f"no run folders with reflectance_psnr/metrics.csv under {folder}")
    texture = {p.name: hidden_texture(p / "multipie_table" / "metrics.csv") for p in runs}
    best = {y: max(texture[runs[0].name][(m, y)] for m in CLASSICAL) for y in YAWS}
    mean_maps = train_mean_maps(runs[0] / "reflectance_psnr" / "table.csv")
    head = ["run", *[f"T {y}°" for y in YAWS], *[name for _, name in MAPS]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines.append("| best classical / train mean maps | "
                 + " | ".join(f"{best[y]:.2f}" for y in YAWS) + " | "
                 + " | ".join(f"{mean_maps[c]:.2f}" for c, _ in MAPS) + " |")  # fmt: skip
    for p in runs:
        t = texture[p.name]
        r = reflectance(p / "reflectance_psnr" / "metrics.csv", "mcg_ddim")
        cells = [f"{t[('mcg_ddim', y)]:.2f} ({t[('mcg_ddim', y)] - best[y]:+.2f})" for y in YAWS]
        cells += [f"{r[c]:.2f} ({r[c] - mean_maps[c]:+.2f})" for c, _ in MAPS]
        label = p.name.replace("rho", "reflectance_step ")
        for prefix, words in PREFIXES.items():
            label = label.replace(prefix, words)
        lines.append(f"| MCG+DDIM, {label} | "
                     + " | ".join(cells) + " |")  # fmt: skip
    text = "\n".join(lines) + "\n"
    (folder / "table.md").write_text(text)
    print(text, end="")


if __name__ == "__main__":
    main()
