"""Does more data move the texture-to-maps regression? (goals 1a and 1b)

    python -m experiments.more_training_data.learning_curve \
        > experiments/more_training_data/learning_curve.md

``regression_ceiling`` found the linear ridge from a camera's view level with the prior on the
hidden texture (within 0.5 dB) and short of goal 1a's +1.5 dB over the best classical method.
This probe asks whether that reference is limited by the 2,560 training samples: the same
linear ridge from the same camera views (``regression_ceiling.camera_view``: the texels every
cached input's camera sees at the yaw), fitted on nested random subsets of ``data/compact``'s
train split (320, 640, 1,280, 2,560 samples; subset i+1 holds subset i), and on the 2,560 with
their mirror images added (``relightify.data.mirror_maps``: 5,120, the training's mirror
augmentation), the ridge weight chosen on the 8 val samples at each size (from
``regression_ceiling``'s grid and two smaller weights), scored on the 32 test samples of
``experiments/default_vs_classical_32`` as ``regression_ceiling`` scores them. If the figures still
climb by the same step at each doubling, a larger dataset is worth rendering; if they flatten,
it is not what the goals lack.
"""

from __future__ import annotations

import numpy as np
import torch

from experiments.albedo_level_from_texture.albedo_scale import load
from experiments.regression_reference.regression_ceiling import (
    SHORT,
    TARGETS,
    TEST_RUN,
    VAL_RUN,
    Ridge,
    hidden_scores,
    input_scores,
    kernel,
    run_inputs,
    view_features,
)
from relightify.data import mirror_maps
from uvmaps.conventions import MAP_CHANNELS

SIZES = (320, 640, 1280, 2560)
# regression_ceiling's grid chose its smallest weight (1e-6) at the larger sizes: two smaller
ALPHAS = (1e-8, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)
YAWS = (0, 30, 60, 90)
SEED = 0


def mirrored(maps: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Every sample's mirror image (maps (N, H, W, 10) in [0, 1], masks (N, H, W) bool)."""
    m = torch.from_numpy(np.ascontiguousarray(maps.transpose(0, 3, 1, 2)))
    f = torch.from_numpy(masks[:, None].astype(np.float32))
    mm, ff = mirror_maps(m, f, torch.ones(len(maps), dtype=torch.bool))
    return mm.permute(0, 2, 3, 1).numpy(), ff[:, 0].numpy() > 0.5


def fit_and_score(train: np.ndarray, seen: np.ndarray, yaw: int, tests, vals) -> dict[str, float]:
    """Test scores of the ridge fitted on ``train`` from the texels ``seen`` at ``yaw``: the
    hidden texture and, at yaw 0, each reflectance map (ridge weights chosen on val)."""
    a, b = MAP_CHANNELS["texture"]
    xtr = train[:, seen, a:b].reshape(len(train), -1).astype(np.float64)
    centre = xtr.mean(0)
    xtr = xtr - centre
    names = ("texture", *TARGETS) if yaw == 0 else ("texture",)
    targets = {n: train[..., slice(*MAP_CHANNELS[n])].reshape(len(train), -1) for n in names}
    ridge = Ridge(kernel(xtr, xtr, "linear"), targets)
    k_va = kernel(view_features(vals, yaw, seen, centre), xtr, "linear")
    k_te = kernel(view_features(tests, yaw, seen, centre), xtr, "linear")
    out = {}
    for n in names:

        def scores(inputs, k, alpha, n=n):
            pred = ridge.predict(k, n, alpha)
            return (hidden_scores(pred, inputs, yaw) if n == "texture"
                    else input_scores(pred, inputs, n))  # fmt: skip

        on_val = [np.mean(scores(vals, k_va, al)) for al in ALPHAS]
        on_test = [np.mean(scores(tests, k_te, al)) for al in ALPHAS]
        key = f"hidden T {yaw}" if n == "texture" else SHORT[n]
        chosen = int(np.argmax(on_val))
        out[key] = (float(on_test[chosen]), ALPHAS[chosen], float(max(on_test)))
    return out


def main() -> None:
    train, train_masks = load("train")
    tests, vals = run_inputs(TEST_RUN), run_inputs(VAL_RUN)
    order = np.random.default_rng(SEED).permutation(len(train))
    seen_at = {}
    for yaw in YAWS:
        seen = train_masks.all(0).copy()
        for inputs in tests + vals:
            seen &= inputs.known[yaw] & inputs.face_mask
        seen_at[yaw] = seen
    rows = {}
    sets = [(f"{n:,}", train[order[:n]]) for n in SIZES if n <= len(train)]
    m, _ = mirrored(train, train_masks)
    sets.append((f"{len(train):,} + their mirror images", np.concatenate([train, m])))
    del m
    for label, subset in sets:
        row = {}
        for yaw in YAWS:
            row.update(fit_and_score(subset, seen_at[yaw], yaw, tests, vals))
        rows[label] = row
    keys = list(next(iter(rows.values())))
    print(f"Linear ridge from the camera's view (texels every cached input sees at the yaw), "
          f"fitted on nested random subsets of the {len(train):,} train samples of data/compact "
          f"(seed {SEED}), ridge weight chosen on {len(vals)} val samples, mean PSNR dB on the "
          f"{len(tests)} test samples of {TEST_RUN.parent} (hidden texture as "
          "`evaluation.multipie_table` scores it; Ad / As / N from the 0° view as "
          "`evaluation.reflectance_psnr` does).\n")  # fmt: skip
    print("| train samples | " + " | ".join(keys) + " |")
    print("|---" * (len(keys) + 1) + "|")
    for label, row in rows.items():
        print(f"| {label} | " + " | ".join(f"{row[k][0]:.2f}" for k in keys) + " |")
    print("\nThe ridge weight chosen on val at each size (8 samples choose it: noisy), and the "
          "test score of the best weight on the grid (an oracle, not a method: the trend with "
          "size without the choice's noise).\n")  # fmt: skip
    print("| train samples | " + " | ".join(keys) + " |")
    print("|---" * (len(keys) + 1) + "|")
    for label, row in rows.items():
        cells = [f"{row[k][2]:.2f} (chosen {row[k][1]:g})" for k in keys]
        print(f"| {label} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
