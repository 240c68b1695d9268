"""Per-sample reflectance of two runs from their saved metrics, side by side (one draw each).

    python -m experiments.lighting_variety.per_sample \
        --out experiments/lighting_variety/per_sample_val.md \
        "long s0=experiments/mcg_ddim_resampling/val/jumps4" \
        "lights s0=experiments/lighting_variety/val" \
        "long s1=experiments/lighting_variety/seed1/val/compact_long" \
        "lights s1=experiments/lighting_variety/seed1/val/compact_lights"       # and test

Each run is LABEL=FOLDER (an evaluation folder, as ``evaluation.compare`` reads it); rows are
the samples of the first run, MCG+DDIM at yaw 0; columns Ad, As and Ad up to exposure (dB) per
run.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from evaluation.compare import read_runs

COLUMNS = (("psnr_diffuse_albedo", "Ad"), ("psnr_specular_albedo", "As"),
           ("psnr_si_diffuse_albedo", "Ad up to exposure"))  # fmt: skip


def rows_of(folder: Path) -> dict[str, dict]:
    return {r["sample"]: r for r in read_runs(folder, "mcg_ddim") if int(float(r["yaw"])) == 0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=FOLDER")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    runs = [(label, rows_of(Path(folder))) for label, folder in
            (r.split("=", 1) for r in args.runs)]  # fmt: skip
    head = ["sample", "envmap"] + [f"{name}, {label}" for label, _ in runs for _, name in COLUMNS]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for sample, first in runs[0][1].items():
        cells = [sample, first["envmap"]]
        for _, rows in runs:
            r = rows.get(sample)
            cells += [f"{float(r[c]):.2f}" if r else "" for c, _ in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    args.out.write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
