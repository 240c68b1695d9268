"""The default's hidden texture averaged with a classical fill (goal 1a; a probe).

    python -m experiments.blend_with_classical_fill.blend_classical \
        > experiments/blend_with_classical_fill/blend_classical.md

If the prior's completion x and a classical fill c (the mean fill, the mirror, biharmonic
inpainting) err in partly different ways, the blend w x + (1 - w) c errs less than either (for
errors of equal size and correlation rho, by a factor (1 + rho) / 2 at w = 1/2). This probe reads
the cached completions of ``experiments/mcg_ddim_resampling/val/jumps4`` (8 val samples, 7 yaws) and
``experiments/default_vs_classical_32`` (32 test samples, yaws 0, 30, 60, 90), the default sampler
and the three classical methods, all of seed 0, chooses for each yaw the classical partner and w (a
grid of 0.1) on val (yaw +-Y pooled with Y), and scores the blend's hidden texture on test as
``evaluation.multipie_table`` does (the multi-view truth over the face texels the view does not
see), paired by sample with the best classical method and with the default. Also printed: the
correlation over texels and samples of the two methods' hidden-texture errors on test. Nothing is
sampled again. """

from __future__ import annotations

from pathlib import Path

import numpy as np

from evaluation.compare import paired
from evaluation.metrics import psnr_region
from experiments.regression_reference.regression_ceiling import cached_run, cell
from uvmaps.conventions import MAP_CHANNELS

VAL_RUN = Path("experiments/mcg_ddim_resampling/val/jumps4/multipie_table")
TEST_RUN = Path("experiments/default_vs_classical_32/multipie_table")
CLASSICAL = ("mean", "mirror", "biharmonic")
WEIGHTS = np.round(np.arange(0.0, 1.0001, 0.1), 2)
T = slice(*MAP_CHANNELS["texture"])


def completions(
    folder: Path, methods: tuple[str, ...] = ("mcg_ddim", *CLASSICAL)
) -> tuple[list, dict[str, np.ndarray]]:
    """The run's inputs and {method: (N, yaws, res, res, 3) textures} from the cache."""
    inputs, maps, _ = cached_run(folder, methods)
    return inputs, {m: v[..., T] for m, v in maps.items()}


def hidden_psnr(inputs: list, textures: np.ndarray, yaws: list[int]) -> dict[str, float]:
    """{sample: hidden-texture PSNR} at the yaws ``yaws`` (their mean when several)."""
    out = {}
    for x, per_yaw in zip(inputs, textures, strict=True):
        order = list(x.partial)
        vals = [psnr_region(per_yaw[order.index(y)], x.fused_texture, x.hidden(y))
                for y in yaws if y in order]  # fmt: skip
        out[x.sample_id] = float(np.mean(vals))
    return out


def error_correlation(inputs: list, a: np.ndarray, b: np.ndarray, yaw: int) -> float:
    """Pearson correlation of the two methods' errors over every hidden texel and channel."""
    ea, eb = [], []
    for x, pa, pb in zip(inputs, a, b, strict=True):
        j, h = list(x.partial).index(yaw), x.hidden(yaw)
        ea.append((pa[j] - x.fused_texture)[h].ravel())
        eb.append((pb[j] - x.fused_texture)[h].ravel())
    return float(np.corrcoef(np.concatenate(ea), np.concatenate(eb))[0, 1])


def main() -> None:
    val_inputs, val = completions(VAL_RUN)
    test_inputs, test = completions(TEST_RUN)
    yaws = list(test_inputs[0].partial)
    print(f"The default's completion x blended with a classical fill c, w x + (1 - w) c: partner "
          f"and w chosen per yaw on the {len(val_inputs)} val samples of {VAL_RUN.parent} "
          f"(+-yaw pooled), hidden-texture PSNR dB on the {len(test_inputs)} test samples of "
          f"{TEST_RUN.parent}; 95% intervals paired by sample; rho: the correlation of the "
          "default's and the partner's hidden-texture errors on test.\n")  # fmt: skip
    print(
        "| yaw | partner, w (val) | rho | best classical (test) | default | blend | "
        "blend - best classical | blend - default |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for yaw in yaws:
        pooled = sorted({yaw, -yaw})
        best = (-np.inf, None, None)
        for c in CLASSICAL:
            for w in WEIGHTS:
                s = np.mean(list(hidden_psnr(val_inputs, w * val["mcg_ddim"] + (1 - w) * val[c],
                                             pooled).values()))  # fmt: skip
                if s > best[0]:
                    best = (s, c, w)
        _, c, w = best
        on_test = {m: hidden_psnr(test_inputs, test[m], [yaw]) for m in ("mcg_ddim", *CLASSICAL)}
        top = max(CLASSICAL, key=lambda m: np.mean(list(on_test[m].values())))
        mixed = hidden_psnr(test_inputs, w * test["mcg_ddim"] + (1 - w) * test[c], [yaw])
        vs_best, vs_default = (
            paired("t", on_test[top], mixed),
            paired("t", on_test["mcg_ddim"], mixed),
        )
        rho = error_correlation(test_inputs, test["mcg_ddim"], test[c], yaw)
        cells = [cell(d) for d in (vs_best, vs_default)]
        print(
            f"| {yaw} | {c}, {w:g} | {rho:.2f} | {vs_best.mean_a:.2f} ({top}) | "
            f"{vs_default.mean_a:.2f} | {vs_best.mean_b:.2f} | {cells[0]} | {cells[1]} |"
        )


if __name__ == "__main__":
    main()
