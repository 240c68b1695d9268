"""Where the hidden-texture error of a completion lies: its level or its structure.

For each run ("LABEL=FOLDER:METHOD": an ``evaluation.multipie_table`` output folder and one of
its methods), every sample and |yaw|, the hidden texels' squared error against the multi-view
truth (the protocol's hidden-texture PSNR, ``evaluation.runner.score``) is split exactly into

    MSE = |b|^2 / 3 + (MSE - |b|^2 / 3),    b = the per-channel mean error over the hidden texels

the level (a colour offset of the whole hidden region) and the structure (everything else).
The table gives the PSNR, the PSNR that the same completion would have with its hidden level
right (the structure alone; an oracle, not a method) and the level's share of the MSE, each the
mean over the samples. The completions are read from the evaluation cache (``results/cache``);
a run whose completions are not cached is refused (nothing is computed).

    python -m experiments.posterior_mean.decompose --out experiments/posterior_mean/decompose.md \\
        "mean fill=experiments/mcg_ddim_resampling/test/jumps4/multipie_table:mean" ...
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def run_errors(folder: Path, method: str) -> dict[int, list[tuple[float, float]]]:
    """{|yaw|: [(MSE, level part of the MSE) per sample and signed yaw]} of ``method`` in the
    evaluation run ``folder`` (its ``config.json``), from the cached completions."""
    from evaluation.runner import Evaluation, config_of_run, read_cached
    from uvmaps.conventions import MAP_CHANNELS

    cfg = config_of_run(folder)
    if method not in cfg.methods:
        raise SystemExit(f"{folder}: no method {method!r} (it has {', '.join(cfg.methods)})")
    # all of the run's methods: their cache keys depend on whether the model was loaded
    ev = Evaluation(cfg)
    t = slice(*MAP_CHANNELS["texture"])
    out: dict[int, list[tuple[float, float]]] = {}
    for index, record in enumerate(ev.records):
        inputs = ev.inputs(record, index)
        path = ev.method_dirs[method] / f"{inputs.sample_id}.npz"
        cached = read_cached(path, ev.sample_seed(index))
        if cached is None:
            raise SystemExit(f"{folder}: {method} of {inputs.sample_id} is not cached ({path})")
        for j, yaw in enumerate(inputs.partial):
            err = cached["maps"][j][..., t] - inputs.fused_texture
            err = err[inputs.hidden(yaw)].astype(np.float64)
            mse = float((err**2).mean())
            level = float((err.mean(0) ** 2).mean())
            out.setdefault(abs(yaw), []).append((mse, level))
    return out


def table_lines(rows: list[tuple[str, dict[int, list[tuple[float, float]]]]]) -> list[str]:
    yaws = sorted({y for _, errors in rows for y in errors})
    head = ["run"] + [f"{y}°: {c}" for y in yaws for c in ("PSNR", "level right", "level share")]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for label, errors in rows:
        cells = [label]
        for y in yaws:
            e = np.array(errors[y])
            cells += [f"{np.mean(-10 * np.log10(e[:, 0])):.2f}",
                      f"{np.mean(-10 * np.log10(e[:, 0] - e[:, 1])):.2f}",
                      f"{np.mean(e[:, 1] / e[:, 0]):.2f}"]  # fmt: skip
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def main() -> None:
    from experiments.mcg_ddim_resampling.summarise import parse_run

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", help="LABEL=FOLDER:METHOD")
    parser.add_argument("--out", type=Path, required=True, help="the Markdown table")
    args = parser.parse_args()
    rows = []
    for spec in args.runs:
        run = parse_run(spec)
        if run is None:
            raise SystemExit(f"{spec}: expected LABEL=FOLDER:METHOD")
        label, folder, method = run
        rows.append((label, run_errors(folder, method)))
    lines = table_lines(rows)
    args.out.write_text(
        "# The hidden texture's error: level and structure\n\n"
        "PSNR dB (mean over samples and both signs of the yaw), the PSNR with the hidden "
        "region's per-channel mean error removed (the structure alone), and the level's share "
        "of the squared error. `python -m experiments.posterior_mean.decompose --out "
        f"{args.out} " + " ".join(f'"{s}"' for s in args.runs) + "`\n\n" + "\n".join(lines) + "\n"
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main()
