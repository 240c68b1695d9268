"""The MCG step on the reflectance channels (``--sampler-param reflectance_step=R``): one table
from the saved metrics of each run's ``multipie_table`` and ``reflectance_psnr``.

    python -m experiments.reflectance_step.summarise        # the test runs: writes table.md here
    python -m experiments.reflectance_step.summarise val    # the val runs: writes val/table.md

Each run folder, ``rho*/`` (one draw), ``mean4_rho*/`` (``--posterior-samples 4``) or
``steps500_rho*/`` (``--sampler-param num_steps=500``), holds
``multipie_table/metrics.csv`` (the classical methods and MCG+DDIM) and
``reflectance_psnr/metrics.csv`` (MCG+DDIM, the same cached draws, and the train mean maps'
rows). Hidden-texture PSNR is the mean over
samples and both signs of a yaw (as ``table.md``); reflectance is from the 0° view.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from evaluation.tables import mean_of

HERE = Path(__file__).parent
YAWS = (0, 30, 60, 90)
CLASSICAL = ("mean", "mirror", "biharmonic")
MAPS = (("psnr_diffuse_albedo", "Ad"), ("psnr_specular_albedo", "As"), ("psnr_normals", "N"),
        ("psnr_si_diffuse_albedo", "Ad up to exposure"))  # fmt: skip


PREFIXES = {"mean4_": "mean of 4 draws, ", "steps500_": "500 DDIM steps, "}
"""Folder-name prefixes of the runs with another setting besides the step, and their label."""


def read_rows(metrics: Path) -> list[dict]:
    with metrics.open(newline="") as f:
        return list(csv.DictReader(f))


def is_abs_yaw(yaw: int):
    return lambda value: abs(int(value)) == yaw


def main() -> None:
    folder = HERE / (sys.argv[1] if len(sys.argv) > 1 else "")
    found = [*sorted(folder.glob("rho*")), *sorted(folder.glob("*_rho*"))]
    runs = [p for p in found if (p / "reflectance_psnr" / "metrics.csv").is_file()]
    if not runs:
        raise SystemExit(f"no run folders with reflectance_psnr/metrics.csv under {folder}")
    texture = {p.name: read_rows(p / "multipie_table" / "metrics.csv") for p in runs}
    refl = {p.name: read_rows(p / "reflectance_psnr" / "metrics.csv") for p in runs}

    def hidden(run: str, method: str, yaw: int) -> float:
        return mean_of(texture[run], "psnr_hidden", method=method, yaw=is_abs_yaw(yaw))

    def at_0(run: str, method: str, col: str) -> float:
        return mean_of(refl[run], col, method=method, yaw="0")

    first = runs[0].name
    best = {y: max(hidden(first, m, y) for m in CLASSICAL) for y in YAWS}
    mean_maps = {c: at_0(first, "train mean maps", c) for c, _ in MAPS}
    head = ["run", *[f"T {y}°" for y in YAWS], *[name for _, name in MAPS]]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines.append("| best classical / train mean maps | "
                 + " | ".join(f"{best[y]:.2f}" for y in YAWS) + " | "
                 + " | ".join(f"{mean_maps[c]:.2f}" for c, _ in MAPS) + " |")  # fmt: skip
    for p in runs:
        t = {y: hidden(p.name, "mcg_ddim", y) for y in YAWS}
        r = {c: at_0(p.name, "mcg_ddim", c) for c, _ in MAPS}
        cells = [f"{t[y]:.2f} ({t[y] - best[y]:+.2f})" for y in YAWS]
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
