"""The default's hidden texture averaged with the relit mean fill, ``mean_sh`` (goal 1a;
a probe, after ``blend_classical``).

    python -m experiments.blend_with_mean_sh.blend_mean_sh \
        > experiments/blend_with_mean_sh/blend_mean_sh.md

``blend_classical`` averaged the default's completion x with one of goal 1a's three classical fills;
``mean_sh`` (the train mean texture relit by an SH shading fitted to the observed texels,
``evaluation.methods.mean_sh_texture``) came later and is above all three. Its errors come from the
light it extrapolates, the default's from the draw, so they may be less correlated than the
default's and biharmonic inpainting's. As there: the partner (now mean, mirror, biharmonic or
mean_sh) and w (a grid of 0.1) chosen per yaw on the 8 val samples of
``experiments/mcg_ddim_resampling/val/jumps4`` (yaw +-Y pooled), the blend w x + (1 - w) c scored on
the 32 test samples of ``experiments/default_vs_classical_32`` as ``evaluation.multipie_table``
scores a completion, paired by sample with the best of goal 1a's three methods, with ``mean_sh`` and
with the default. Also the blend with ``mean_sh`` at w = 1/2 (nothing chosen). Reads the
evaluation's cache (``results/cache``: the default's draws of both runs, seed 0); ``mean_sh`` is
computed there when absent (seconds). Nothing is sampled again. """

from __future__ import annotations

import numpy as np

from evaluation.compare import paired
from experiments.blend_with_classical_fill.blend_classical import (
    CLASSICAL,
    TEST_RUN,
    VAL_RUN,
    WEIGHTS,
    completions,
    error_correlation,
    hidden_psnr,
)
from experiments.regression_reference.regression_ceiling import cell

PARTNERS = (*CLASSICAL, "mean_sh")


def avg(scores: dict[str, float]) -> float:
    return float(np.mean(list(scores.values())))


def main() -> None:
    methods = ("mcg_ddim", *PARTNERS)
    val_inputs, val = completions(VAL_RUN, methods)
    test_inputs, test = completions(TEST_RUN, methods)
    yaws = list(test_inputs[0].partial)
    print(f"The default's completion x blended with a fill c, w x + (1 - w) c: partner (mean, "
          f"mirror, biharmonic or mean_sh) and w chosen per yaw on the {len(val_inputs)} val "
          f"samples of {VAL_RUN.parent} (+-yaw pooled), hidden-texture PSNR dB on the "
          f"{len(test_inputs)} test samples of {TEST_RUN.parent}; 95% intervals paired by "
          "sample; rho: the correlation of the default's and the partner's hidden-texture "
          "errors on test; best of three: the best on test of goal 1a's mean, mirror and "
          "biharmonic.\n")  # fmt: skip
    print("| yaw | partner, w (val) | rho | best of three (test) | mean_sh | default | blend | "
          "blend - best of three | blend - mean_sh | blend - default |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|---|")
    halves = []
    for yaw in yaws:
        pooled = sorted({yaw, -yaw})
        best = (-np.inf, None, None)
        for c in PARTNERS:
            for w in WEIGHTS:
                s = avg(hidden_psnr(val_inputs, w * val["mcg_ddim"] + (1 - w) * val[c], pooled))
                if s > best[0]:
                    best = (s, c, w)
        _, c, w = best
        on_test = {m: hidden_psnr(test_inputs, test[m], [yaw]) for m in methods}
        top = max(CLASSICAL, key=lambda m: avg(on_test[m]))
        mixed = hidden_psnr(test_inputs, w * test["mcg_ddim"] + (1 - w) * test[c], [yaw])
        rho = error_correlation(test_inputs, test["mcg_ddim"], test[c], yaw)
        diffs = [paired("t", on_test[m], mixed) for m in (top, "mean_sh", "mcg_ddim")]
        print(f"| {yaw} | {c}, {w:g} | {rho:.2f} | {avg(on_test[top]):.2f} ({top}) | "
              f"{avg(on_test['mean_sh']):.2f} | {avg(on_test['mcg_ddim']):.2f} | "
              f"{avg(mixed):.2f} | {' | '.join(cell(d) for d in diffs)} |")  # fmt: skip
        half = hidden_psnr(test_inputs, 0.5 * test["mcg_ddim"] + 0.5 * test["mean_sh"], [yaw])
        rho_sh = error_correlation(test_inputs, test["mcg_ddim"], test["mean_sh"], yaw)
        halves.append((yaw, rho_sh, half, [paired("t", on_test[m], half)
                                           for m in (top, "mean_sh", "mcg_ddim")]))  # fmt: skip
    print("\nThe blend with mean_sh at w = 1/2 on the same test samples (nothing chosen):\n")
    print("| yaw | rho (default, mean_sh) | blend | blend - best of three | blend - mean_sh | "
          "blend - default |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for yaw, rho, half, diffs in halves:
        print(f"| {yaw} | {rho:.2f} | {avg(half):.2f} | "
              f"{' | '.join(cell(d) for d in diffs)} |")  # fmt: skip


if __name__ == "__main__":
    main()
