"""One table of hidden texture and reflectance from saved evaluation runs, a row per run.

    python -m experiments.mcg_ddim_resampling.summarise \
        --out experiments/mcg_ddim_resampling/val/table.md \
        "MCG+DDIM (default)=experiments/reflectance_step/val/rho2:mcg_ddim" \
        "MCG+DDIM, jump_n_sample 2=experiments/mcg_ddim_resampling/val/jumps2:mcg_ddim"

Each row is LABEL=FOLDER:METHOD, FOLDER holding ``reflectance_psnr/metrics.csv`` and, where the
classical methods were run, ``multipie_table/metrics.csv``. The first folder's classical
methods (mean, mirror, biharmonic) give the best-classical row and its train-mean-map rows the
reference row; each run's margins are against those. Hidden-texture PSNR is the mean over the
samples and both signs of a yaw (as the evaluation's own tables); reflectance is from the 0°
view; seconds are the sampler's per completion (``reflectance_psnr``'s ``seconds`` column).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from evaluation.tables import mean_of
from experiments.reflectance_step.summarise import CLASSICAL, YAWS, is_abs_yaw, read_rows

MAPS = (("psnr_diffuse_albedo", "Ad"), ("psnr_specular_albedo", "As"), ("psnr_normals", "N"))


def parse_run(spec: str) -> tuple[str, Path, str] | None:
    """(label, folder, method) of a "LABEL=FOLDER:METHOD" argument; None when a part is missing."""
    label, _, rest = spec.partition("=")
    folder, _, method = rest.rpartition(":")
    return (label, Path(folder), method) if label and folder and method else None


def texture_rows(folder: Path) -> list[dict]:
    table = folder / "multipie_table" / "metrics.csv"
    return read_rows(table if table.is_file() else folder / "reflectance_psnr" / "metrics.csv")


def hidden(rows: list[dict], method: str, yaw: int) -> float:
    return mean_of(rows, "psnr_hidden", method=method, yaw=is_abs_yaw(yaw))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("runs", nargs="+", help="LABEL=FOLDER:METHOD")
    ap.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)
    runs = []
    for item in args.runs:
        run = parse_run(item)
        if run is None:
            ap.error(f"{item!r}: expected LABEL=FOLDER:METHOD")
        runs.append(run)
    first = runs[0][1]
    classical = texture_rows(first)
    best = {y: max(hidden(classical, m, y) for m in CLASSICAL) for y in YAWS}
    refl0 = read_rows(first / "reflectance_psnr" / "metrics.csv")
    mean_maps = {c: mean_of(refl0, c, method="train mean maps", yaw="0") for c, _ in MAPS}
    head = ["run", *[f"hidden T {y}°" for y in YAWS], *[n for _, n in MAPS], "mean margin",
            "s / completion"]  # fmt: skip
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    lines.append("| best classical / train mean maps | "
                 + " | ".join(f"{best[y]:.2f}" for y in YAWS) + " | "
                 + " | ".join(f"{mean_maps[c]:.2f}" for c, _ in MAPS) + " | | |")  # fmt: skip
    for label, folder, method in runs:
        tex = texture_rows(folder)
        refl = read_rows(folder / "reflectance_psnr" / "metrics.csv")
        t = {y: hidden(tex, method, y) for y in YAWS}
        r = {c: mean_of(refl, c, method=method, yaw="0") for c, _ in MAPS}
        margin = sum(r[c] - mean_maps[c] for c, _ in MAPS) / len(MAPS)
        seconds = mean_of(refl, "seconds", method=method, yaw="0")
        cells = [f"{t[y]:.2f} ({t[y] - best[y]:+.2f})" for y in YAWS]
        cells += [f"{r[c]:.2f} ({r[c] - mean_maps[c]:+.2f})" for c, _ in MAPS]
        cells += [f"{margin:+.2f}", f"{seconds:.1f}"]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n"
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(text, end="")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
