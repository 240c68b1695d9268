"""The retraining's before/after table from saved results only (no model is run).

    python -m experiments.retraining_before_after.summarise \
        > experiments/retraining_before_after/table.md

Reads ``experiments/retraining_before_after/{before,after}/multipie_table/metrics.csv`` and
``.../reflectance_psnr/metrics.csv`` (same 4 test samples, same seeds: see their config.json) and
the prior checks
``experiments/prior_checks_by_checkpoint/{before_retraining,retrained}_on_compact``; the third
column ("after, seamless paste") is the same checkpoint with the seamless paste, on the same 4
samples taken from ``experiments/seamless_paste/run/metrics.csv`` (its "one draw, seamless
paste", draw 0 of that run's 4 per input, and the classical methods and train mean maps of
that run) and
``experiments/prior_checks_by_checkpoint/retrained_seamless``. """

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
ABLATION = ROOT / "experiments" / "seamless_paste" / "run" / "metrics.csv"
PRIOR_CHECKS = HERE.parent / "prior_checks_by_checkpoint"
CLASSICAL = ("mean", "mirror", "biharmonic")


def rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def mean(values) -> float:
    return float(np.mean([float(v) for v in values]))


def by_yaw(table: list[dict], method: str, key: str, yaw: int) -> float:
    return mean(r[key] for r in table if r["method"] == method and abs(int(r["yaw"])) == yaw)


def prior_checks(folder: Path) -> dict[str, float]:
    out: dict[str, float] = {}
    if not (folder / "table.csv").is_file():
        return out
    section = None
    with open(folder / "table.csv", newline="") as f:
        for line in csv.reader(f):
            if len(line) == 1:
                section = line[0]
            elif section and line and line[0].startswith("prior"):
                key = "T" if "texture T" in section else "Ad"
                out[f"spread_{key}"] = float(line[6])
            elif section and line and line[0] == "ratio completion / truth":
                out["seam"] = float(line[1])
            elif section and line and line[0].startswith("hidden-texture PSNR"):
                out["hidden_psnr_one_sided"] = float(line[1])
    return out


SEAMLESS = "one draw, seamless paste"
TAGS = ("before", "after", "seamless")


def _ablation_rows(samples: set[str]) -> list[dict]:
    """The ablation's rows of ``samples``, its seamless variant renamed ``mcg_ddim``."""
    picked = [dict(r) for r in rows(ABLATION) if r["sample"] in samples]
    for r in picked:
        if r["method"] == SEAMLESS:
            r["method"] = "mcg_ddim"
    return picked


def main() -> None:
    head = "| measure (4 test samples, PSNR dB) | goal | before | after | after, seamless paste |"
    lines = [head, "|---|---|---|---|---|"]
    runs = {}
    for tag in ("before", "after"):
        mp = rows(HERE / tag / "multipie_table" / "metrics.csv")
        rp = rows(HERE / tag / "reflectance_psnr" / "metrics.csv")
        runs[tag] = (mp, rp)
    ablation = _ablation_rows({r["sample"] for r in runs["after"][0]})
    runs["seamless"] = (ablation, ablation)
    for yaw in (0, 30, 60, 90):
        cells = []
        for tag in TAGS:
            mp, _ = runs[tag]
            ours = by_yaw(mp, "mcg_ddim", "psnr_hidden", yaw)
            best = max(CLASSICAL, key=lambda m: by_yaw(mp, m, "psnr_hidden", yaw))
            gap = ours - by_yaw(mp, best, "psnr_hidden", yaw)
            cells.append(f"{ours:.2f} ({gap:+.2f} vs {best})")
        goal = ">= +1.5 vs best classical" if yaw else "-"
        lines.append(f"| hidden texture, yaw {yaw} (MCG+DDIM; vs best classical) | {goal} | "
                     + " | ".join(cells) + " |")  # fmt: skip
    for key, name, goal in (("psnr_diffuse_albedo", "diffuse albedo", 3.0),
                            ("psnr_specular_albedo", "specular albedo", 1.0),
                            ("psnr_normals", "normals", 1.0)):  # fmt: skip
        cells = []
        for tag in TAGS:
            _, rp = runs[tag]
            ours = by_yaw(rp, "mcg_ddim", key, 0)
            base = by_yaw(rp, "train mean maps", key, 0)
            cells.append(f"{ours:.2f} ({ours - base:+.2f} vs train mean)")
        lines.append(f"| {name}, yaw 0 | >= +{goal:g} vs train mean | " + " | ".join(cells) + " |")
    names = {"before": "before_retraining_on_compact", "after": "retrained_on_compact",
             "seamless": "retrained_seamless"}  # fmt: skip
    checks = {tag: prior_checks(PRIOR_CHECKS / name) for tag, name in names.items()}
    for key, name, goal in (("spread_T", "prior spread of face-mean T / data's", "0.8-1.2"),
                            ("spread_Ad", "prior spread of face-mean Ad / data's", "0.8-1.2"),
                            ("seam", "seam step / truth's (one-sided mask)", "<= 1.5"),
                            ("hidden_psnr_one_sided", "hidden T, one-sided", "-")):  # fmt: skip
        cells = [f"{c[key]:.2f}" if key in c else "not measured"
                 for c in (checks[tag] for tag in TAGS)]  # fmt: skip
        lines.append(f"| {name} | {goal} | " + " | ".join(cells) + " |")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
