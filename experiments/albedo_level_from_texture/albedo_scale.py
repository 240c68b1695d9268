"""How much a face's texture says about its diffuse albedo's overall colour (goal 1b).

    python -m experiments.albedo_level_from_texture.albedo_scale \
        > experiments/albedo_level_from_texture/albedo_scale.md

Reads ``data/compact``'s packed splits only. A texture is radiance = albedo x irradiance x the
camera's exposure (the dataset draws the exposure uniformly in +-1 EV and normalises each map's
brightness), so halving the albedo and doubling the exposure gives the same texture: the
albedo's overall level is not in the texture, only in the prior over albedos. This script
measures how much of it can be had anyway: a ridge regression, fitted on the train split, from
the whole face's texture colour statistics (log mean, log median and log chromaticity of the
linear texture over the face, per channel; the full texture, more than any camera view sees)
to the log mean linear albedo per channel; then, on the test split (new faces, new lighting),
the PSNR of the train split's mean albedo map, of the same map scaled per channel to the
regressed colour, and to the true mean colour (an oracle). The gap between the first two is
what a texture-only estimate of the albedo's colour gains over the mean map; the oracle shows
how much of the mean map's error is its overall colour alone.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from evaluation.metrics import psnr_region
from relightify.data import PackedSplit
from uvmaps.conventions import MAP_CHANNELS, from_network, linear_to_srgb, srgb_to_linear

ROOT = Path(__file__).resolve().parents[2]

DATA = ROOT / "data" / "compact"


def load(split: str, data: Path = DATA) -> tuple[np.ndarray, np.ndarray]:
    """The 64 px maps (N, 64, 64, 10) in [0, 1] and face masks (N, 64, 64) of a split."""
    packed = PackedSplit(data, split, 64)
    maps, masks = [], []
    for start in range(0, len(packed), 64):
        m, f = packed.batch(range(start, min(start + 64, len(packed))))
        maps.append(from_network(m).permute(0, 2, 3, 1).numpy())
        masks.append(f[:, 0].numpy() > 0.5)
    return np.concatenate(maps), np.concatenate(masks)


def features(maps: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t, a = slice(*MAP_CHANNELS["texture"]), slice(*MAP_CHANNELS["diffuse_albedo"])
    x, y = [], []
    for m, face in zip(maps, masks, strict=True):
        tex = srgb_to_linear(m[..., t])[face].astype(np.float64)
        alb = srgb_to_linear(m[..., a])[face].astype(np.float64)
        mean = np.log(tex.mean(0) + 1e-4)
        x.append(np.r_[mean, mean - mean.mean(), np.log(np.median(tex, 0) + 1e-4), 1.0])
        y.append(np.log(alb.mean(0)))
    return np.array(x), np.array(y)


def main() -> None:
    a = slice(*MAP_CHANNELS["diffuse_albedo"])
    train, train_masks = load("train")
    test, test_masks = load("test")
    xtr, ytr = features(train, train_masks)
    xte, yte = features(test, test_masks)
    w = np.linalg.solve(xtr.T @ xtr + 1e-3 * np.eye(xtr.shape[1]), xtr.T @ ytr)
    predicted = xte @ w
    mean_map = train[..., a].mean(0)  # the evaluation's train mean maps (model space)
    mean_lin = srgb_to_linear(mean_map)
    scores = {"train mean albedo map": [], "its colour regressed from the texture": [],
              "its colour set to the truth's (oracle)": []}  # fmt: skip
    for m, face, p in zip(test, test_masks, predicted, strict=True):
        truth = m[..., a]
        level = mean_lin[face].mean(0)
        true_colour = srgb_to_linear(truth)[face].mean(0)
        scores["train mean albedo map"].append(psnr_region(mean_map, truth, face))
        regressed = linear_to_srgb(mean_lin * (np.exp(p) / level))
        scores["its colour regressed from the texture"].append(psnr_region(regressed, truth, face))
        oracle = linear_to_srgb(mean_lin * (true_colour / level))
        scores["its colour set to the truth's (oracle)"].append(psnr_region(oracle, truth, face))
    print(f"Diffuse albedo PSNR (dB, sRGB, face region) on the {len(test)} test samples of "
          f"data/compact; regression fitted on its {len(train)} train samples.\n")  # fmt: skip
    print("| albedo | PSNR | vs the mean map |\n|---|---|---|")
    base = float(np.mean(scores["train mean albedo map"]))
    for name, values in scores.items():
        v = float(np.mean(values))
        print(f"| {name} | {v:.2f} | {v - base:+.2f} |")
    err, prior = np.std(predicted - yte, 0), np.std(yte, 0)
    print(
        "\nStd of the log mean albedo (R, G, B): over the test faces "
        f"{np.round(prior, 3).tolist()}; the regression's error {np.round(err, 3).tolist()}."
    )


if __name__ == "__main__":
    main()
