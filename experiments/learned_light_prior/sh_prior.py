"""``mean_sh`` with a learned light prior in place of its ridge (goal 1a; a probe).

    python -m experiments.learned_light_prior.sh_prior > experiments/learned_light_prior/sh_prior.md
    # the prior from 214 training lights:
    python -m experiments.learned_light_prior.sh_prior --data data/compact_lights \
        > experiments/learned_light_prior/sh_prior_lights.md
    # the prior from the test lights (an oracle):
    python -m experiments.learned_light_prior.sh_prior --oracle-test-lights \
        > experiments/learned_light_prior/sh_prior_oracle.md

``mean_sh`` (``evaluation.methods.mean_sh_texture``) relights the train mean texture by a
9-coefficient spherical-harmonics shading per channel, fitted on the observed texels with a ridge
that pulls bands 1-2 towards 0: what the view does not constrain, it sets to no light variation. The
oracles of ``oracle_ceiling`` put almost all of the hidden-texture error in that extrapolated light.
Here the pull is towards what the training lights do instead: a Gaussian prior over the 27
coefficients (9 per channel, channels correlated), their mean and covariance taken from the train
split of ``data/compact``, each train sample's ratio lin(T) / lin(mean texture) fitted over its
whole face (plain least squares: the whole face constrains all 9). The estimate is the posterior
mode (MAP) of the coefficients given the observed texels, with the per-texel residual variance
sigma^2 of those whole-face fits scaled by tau (the residual of a camera view, spatially correlated,
is not white): tau chosen on the 8 val samples of ``experiments/mcg_ddim_resampling/val/jumps4``
(every yaw pooled). The train samples' normals: the mean of the val inputs' geometry normals (the
layout's face, renormalised; the train faces' own geometry is not stored in ``packed/``). Scored as
``evaluation.multipie_table`` scores a completion on the 32 test samples of
``experiments/default_vs_classical_32``, paired by sample with ``mean_sh`` and the best of goal 1a's
three methods. Reads the inputs from the evaluation's cache; nothing is sampled. ``--data
data/compact_lights`` (``make dataset-compact-lights``: the same subjects, the train samples lit by
214 maps instead of 14) takes the prior from that train split instead; the mean texture stays
``data/compact``'s, the one ``mean_sh`` uses. ``--oracle-test-lights`` is an oracle, not a method:
the prior from the test split's own samples, less every sample of the 32 scored subjects (other
faces under the test maps themselves), which bounds what any prior over the light can do here. """

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from evaluation.compare import paired
from experiments.albedo_level_from_texture.albedo_scale import load
from experiments.blend_with_classical_fill.blend_classical import (
    CLASSICAL,
    TEST_RUN,
    VAL_RUN,
    completions,
    hidden_psnr,
)
from experiments.blend_with_mean_sh.blend_mean_sh import avg
from experiments.regression_reference.regression_ceiling import cell
from relightify.data import PackedSplit
from relightify.spherical_harmonics import sh_basis
from uvmaps.conventions import linear_to_srgb, srgb_to_linear

TAUS = (0.3, 1.0, 3.0, 10.0, 30.0, 100.0, 300.0, 1000.0)
EPS = 1e-6
ORACLE_NOTE = " (an oracle: every test sample of the unscored subjects, lit by the test maps)"


class LightPrior:
    """A Gaussian prior over the (9, 3) SH coefficients of the shading ratio, from train maps."""

    def __init__(self, textures: np.ndarray, masks: np.ndarray, mean_texture: np.ndarray,
                 normals: np.ndarray) -> None:  # fmt: skip
        self.lin_mean = np.maximum(srgb_to_linear(mean_texture).astype(np.float64), EPS)
        basis = sh_basis(normals.astype(np.float64))
        coefs, residual, count = [], 0.0, 0
        for tex, face in zip(textures, masks, strict=True):
            a = basis[face]
            ratio = srgb_to_linear(tex.astype(np.float64))[face] / self.lin_mean[face]
            c, *_ = np.linalg.lstsq(a, ratio, rcond=None)
            coefs.append(c.T.ravel())  # channel-major: c[ch * 9 + k]
            residual += float(((a @ c - ratio) ** 2).sum())
            count += ratio.size
        coefs = np.array(coefs)
        self.mu = coefs.mean(0)
        self.precision = np.linalg.inv(np.cov(coefs, rowvar=False) + 1e-9 * np.eye(27))
        self.sigma2 = residual / count

    def shading(self, basis: np.ndarray, known: np.ndarray, ratio: np.ndarray,
                tau: float) -> np.ndarray:  # fmt: skip
        """(res, res, 3) max(s(n), 0), s the MAP SH shading given ``ratio`` (M, 3) on ``known``."""
        a = basis[known]
        ata = a.T @ a / (tau * self.sigma2)
        lhs = np.kron(np.eye(3), ata) + self.precision
        rhs = np.concatenate([a.T @ ratio[:, ch] for ch in range(3)]) / (tau * self.sigma2)
        c = np.linalg.solve(lhs, rhs + self.precision @ self.mu).reshape(3, 9).T
        return np.maximum(basis @ c, 0.0)

    def texture(self, partial: np.ndarray, known: np.ndarray, normals: np.ndarray,
                tau: float) -> np.ndarray:  # fmt: skip
        """The mean texture relit by the MAP shading, sRGB (res, res, 3), observed texels kept."""
        basis = sh_basis(normals.astype(np.float64))
        ratio = srgb_to_linear(partial.astype(np.float64))[known] / self.lin_mean[known]
        fill = linear_to_srgb(np.clip(self.lin_mean * self.shading(basis, known, ratio, tau), 0, 1))
        return np.where(known[..., None], partial, np.clip(fill, 0.0, 1.0))


def main(argv: list[str] | None = None) -> None:
    from evaluation.runner import Evaluation, config_of_run

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/compact"),
                    help="dataset whose train split gives the prior")  # fmt: skip
    ap.add_argument("--oracle-test-lights", action="store_true",
                    help="an oracle: the prior from the test split's samples of the "
                         "unscored subjects (the test lights themselves)")  # fmt: skip
    args = ap.parse_args(argv)
    data, oracle = args.data, args.oracle_test_lights

    val_inputs, val = completions(VAL_RUN, ("mean_sh",))
    test_inputs, test = completions(TEST_RUN, (*CLASSICAL, "mean_sh"))
    context = Evaluation(config_of_run(TEST_RUN)).context
    mean_maps = context.mean_maps
    mean_texture = mean_maps[..., :3]
    normals = np.mean([x.geometry_normals for x in val_inputs], 0)
    normals /= np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), EPS)
    split = "test" if oracle else "train"
    train, train_masks = load(split, data)
    if oracle:  # leave out every sample of a scored subject: other faces under the same lights
        scored = {x.sample_id.rsplit("_", 1)[0] for x in test_inputs}
        ids = PackedSplit(data, split, 64).ids
        keep = np.array([i.rsplit("_", 1)[0] not in scored for i in ids])
        train, train_masks = train[keep], train_masks[keep]
    prior = LightPrior(train[..., :3], train_masks & context.layout_mask, mean_texture, normals)

    def fills(inputs: list, tau: float) -> np.ndarray:
        """(N, yaws, res, res, 3) the prior's completion of every view of ``inputs``."""
        return np.stack([[prior.texture(x.partial[y], x.known[y] & x.face_mask, x.normals(y), tau)
                          for y in x.partial] for x in inputs])  # fmt: skip

    val_yaws = list(val_inputs[0].partial)
    scores = {t: avg(hidden_psnr(val_inputs, fills(val_inputs, t), val_yaws)) for t in TAUS}
    tau = max(scores, key=scores.get)
    val_mean_sh = avg(hidden_psnr(val_inputs, val["mean_sh"], val_yaws))
    yaws = list(test_inputs[0].partial)
    on_test = {t: fills(test_inputs, t) for t in TAUS}
    print(f"`mean_sh` with a Gaussian light prior (module notes): the SH coefficients' prior "
          f"from the {len(train)} {split} samples of {data}"
          f"{ORACLE_NOTE if oracle else ''}"
          f" (whole-face residual sigma^2 "
          f"{prior.sigma2:.3g}), tau chosen on the {len(val_inputs)} val samples of "
          f"{VAL_RUN.parent} (every yaw pooled), hidden-texture PSNR dB on the "
          f"{len(test_inputs)} test samples of {TEST_RUN.parent}; 95% intervals paired by "
          "sample; best of three: the best on test of mean, mirror and biharmonic.\n")  # fmt: skip
    print(f"Val hidden texture by tau: {', '.join(f'{t:g}: {v:.2f}' for t, v in scores.items())}"
          f" (mean_sh: {val_mean_sh:.2f}); chosen tau {tau:g}.\n")  # fmt: skip
    pooled = {t: avg(hidden_psnr(test_inputs, f, yaws)) for t, f in on_test.items()}
    print(f"Test hidden texture by tau, every yaw pooled (an oracle of the choice, not a "
          f"method): {', '.join(f'{t:g}: {v:.2f}' for t, v in pooled.items())} (mean_sh: "
          f"{avg(hidden_psnr(test_inputs, test['mean_sh'], yaws)):.2f}).\n")  # fmt: skip
    print("| yaw | best of three (test) | mean_sh | light prior | prior - best of three | "
          "prior - mean_sh |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for yaw in yaws:
        three = {m: hidden_psnr(test_inputs, test[m], [yaw]) for m in CLASSICAL}
        top = max(CLASSICAL, key=lambda m: avg(three[m]))
        base = hidden_psnr(test_inputs, test["mean_sh"], [yaw])
        ours = hidden_psnr(test_inputs, on_test[tau], [yaw])
        cells = " | ".join(cell(paired("t", ref, ours)) for ref in (three[top], base))
        print(f"| {yaw} | {avg(three[top]):.2f} ({top}) | {avg(base):.2f} | "
              f"{avg(ours):.2f} | {cells} |")  # fmt: skip


if __name__ == "__main__":
    main()
