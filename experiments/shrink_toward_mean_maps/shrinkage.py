"""One draw's reflectance shrunk toward the train mean maps (goal 1b; a probe).

    python -m experiments.shrink_toward_mean_maps.shrinkage \
        > experiments/shrink_toward_mean_maps/shrinkage.md

One posterior draw x of a map has twice the posterior variance V as its expected error when the
model is calibrated (``experiments/posterior_mean/README.md``), while the train mean map m has the
prior's B + V (B: how far the posterior mean lies from m). The blend m + lambda (x - m) has error (B
+ V) - 2 lambda B + lambda^2 (B + V), least at lambda = B / (B + V), where it is below both the
draw's and the mean map's: a shrinkage estimator of the kind of James and Stein's, at no extra model
call. The default's specular albedo and normals are below the train mean maps
(``experiments/default_vs_classical_32``), so the photo says little about them and lambda should be
small there.

This probe reads the default sampler's cached completions (MCG+DDIM, ``compact_long``,
``reflectance_step`` 2, ``jump_n_sample`` 4, seed 0) of the 8 val samples of
``experiments/mcg_ddim_resampling/val/jumps4`` and of the 32 test samples of
``experiments/default_vs_classical_32``, chooses one lambda per map on val (every yaw pooled, a grid
of 0.05), and scores the blend on test as ``evaluation.reflectance_psnr`` scores the maps
(``evaluation.metrics.psnr_region`` over the face, the maps in [0, 1]); normals are blended as
vectors and renormalised. The intervals pair the blend with the default's and the mean maps' rows by
sample (``evaluation.compare.paired``). Nothing is sampled again, so it takes seconds. """

from __future__ import annotations

from pathlib import Path

import numpy as np

from evaluation.compare import paired
from evaluation.metrics import psnr_region
from experiments.regression_reference.regression_ceiling import SHORT, TARGETS, cached_run, cell
from uvmaps.conventions import MAP_CHANNELS

VAL_RUN = Path("experiments/mcg_ddim_resampling/val/jumps4/reflectance_psnr")
TEST_RUN = Path("experiments/default_vs_classical_32/reflectance_psnr")
LAMBDAS = np.round(np.arange(0.0, 1.0001, 0.05), 2)


def blend(draw: np.ndarray, mean: np.ndarray, lam: float, name: str) -> np.ndarray:
    """m + lam (x - m) of one map (res, res, c) in [0, 1]; normals as unit vectors."""
    out = mean + lam * (draw - mean)
    if name != "normals":
        return out
    n = out * 2.0 - 1.0
    n = n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-8)
    return (n + 1.0) / 2.0


def scores(inputs: list, maps: np.ndarray, mean: np.ndarray, name: str, lam: float):
    """{(sample, yaw): PSNR} of the blend of map ``name``."""
    c = slice(*MAP_CHANNELS[name])
    out = {}
    for x, per_yaw in zip(inputs, maps, strict=True):
        for j, yaw in enumerate(x.partial):
            pred = blend(per_yaw[j][..., c], mean[..., c], lam, name)
            out[(x.sample_id, yaw)] = psnr_region(pred, x.truth[..., c], x.face_mask)
    return out


def main() -> None:
    val_inputs, val_maps, mean = cached_run(VAL_RUN, ("mcg_ddim",))
    test_inputs, test_maps, test_mean = cached_run(TEST_RUN, ("mcg_ddim",))
    val_maps, test_maps = val_maps["mcg_ddim"], test_maps["mcg_ddim"]
    assert np.array_equal(mean, test_mean)
    yaws = list(test_inputs[0].partial)
    print(f"One draw of the default sampler blended with the train mean maps, m + lambda (x - m); "
          f"lambda chosen per map on the {len(val_inputs)} val samples of {VAL_RUN.parent} (all "
          f"their yaws pooled), scored on the {len(test_inputs)} test samples of "
          f"{TEST_RUN.parent}. PSNR dB; 95% intervals paired by sample.\n")  # fmt: skip
    print(
        "| map | lambda | val: one draw / mean maps / blend | yaw | test: mean maps | "
        "one draw (default) | blend | blend - default | blend - mean maps |"
    )
    print("|---|---|---|---|---|---|---|---|---|")
    oracle = []
    for name in TARGETS:
        on_val = [np.mean(list(scores(val_inputs, val_maps, mean, name, lam).values()))
                  for lam in LAMBDAS]  # fmt: skip
        lam = float(LAMBDAS[int(np.argmax(on_val))])
        val_cells = f"{on_val[-1]:.2f} / {on_val[0]:.2f} / {max(on_val):.2f}"
        per = {v: scores(test_inputs, test_maps, mean, name, v) for v in (0.0, 1.0, lam)}
        for yaw in yaws:
            at = {v: {k[0]: s for k, s in d.items() if k[1] == yaw} for v, d in per.items()}
            vs_draw, vs_mean = paired(name, at[1.0], at[lam]), paired(name, at[0.0], at[lam])
            cells = [cell(d) for d in (vs_draw, vs_mean)]
            print(
                f"| {SHORT[name]} | {lam:g} | {val_cells} | {yaw} | {vs_mean.mean_a:.2f} | "
                f"{vs_draw.mean_a:.2f} | {vs_draw.mean_b:.2f} | {cells[0]} | {cells[1]} |"
            )
        on_test = [np.mean(list(scores(test_inputs, test_maps, mean, name, v).values()))
                   for v in LAMBDAS]  # fmt: skip
        oracle.append(f"{SHORT[name]}: lambda {LAMBDAS[int(np.argmax(on_test))]:g}, "
                      f"{max(on_test):.2f} dB (at the val choice: "
                      f"{on_test[int(np.flatnonzero(LAMBDAS == lam)[0])]:.2f})")  # fmt: skip
    print(
        "\nThe best lambda on test instead (an oracle, for how well 8 val samples chose it; "
        "every yaw pooled): " + "; ".join(oracle) + "."
    )


if __name__ == "__main__":
    main()
