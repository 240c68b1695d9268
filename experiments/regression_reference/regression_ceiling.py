"""How far the texture predicts each reflectance map beyond the train mean maps (goal 1b).

    python -m experiments.regression_reference.regression_ceiling \
        > experiments/regression_reference/regression_ceiling.md

Goal 1b asks the prior's reflectance to beat the train split's mean maps by 3 / 1 / 1 dB
(diffuse albedo, specular albedo, normals). This script asks how much a simple learned
estimator gets on the same data: kernel ridge regressions, fitted on ``data/compact``'s
train split (2,560 samples), from the whole texture (every face texel observed, the model's
64 x 64, sRGB as the dataset stores it: more than any camera view gives) to each whole map; the
ridge weight (and for the RBF kernel its width) chosen on the val split; scored on the test
split (faces and lighting of neither) with the same face-region PSNR as the albedo-scale
script (``evaluation.metrics.psnr_region``, the maps in [0, 1], each sample's own face mask).

The second table is the camera's version: the same linear ridge, but from the texels that a camera
at each yaw sees (the intersection of the protocol's known masks over the 32 test and 8 val samples
whose inputs the evaluation cached, so the same texels for every sample; a conservative subset of
what each sample's own view has), fitted on the train split's dataset textures there, the ridge
weight chosen on the 8 val samples' camera textures
(``experiments/mcg_ddim_resampling/val/jumps4``), and scored on the 32 test samples' camera textures
of ``experiments/default_vs_classical_32`` against the same truth and region as
``evaluation.reflectance_psnr``, paired by sample with the default sampler's rows of that run
(``evaluation.compare.paired``: 95% t-intervals).

Two kernels: linear (the best linear map from texture to reflectance, in the dual: X X^T) and
an RBF on the texture over the face (a smooth nonlinear map; width a multiple of the median
train distance). Neither is the prior; both are upper-bound-style references for what the
texture tells about each map on this dataset at this size. (Not printed: the autoencoders'
own val PSNR, a ceiling for any latent model's maps, is in
``checkpoints/compact_default/autoencoders_best.json``.)
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

from evaluation.compare import paired
from evaluation.methods import SAMPLERS
from evaluation.metrics import psnr_region
from experiments.albedo_level_from_texture.albedo_scale import load  # maps in [0, 1], masks
from relightify.image_metrics import psnr
from uvmaps.conventions import MAP_CHANNELS

DATA = "data/compact"
RES = 64
TARGETS = ("diffuse_albedo", "specular_albedo", "normals")
ALPHAS = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0)
WIDTHS = (0.125, 0.25, 0.5, 1.0, 2.0)
TEST_RUN = Path("experiments/default_vs_classical_32/reflectance_psnr")
VAL_RUN = Path("experiments/mcg_ddim_resampling/val/jumps4/reflectance_psnr")
SHORT = {"diffuse_albedo": "Ad", "specular_albedo": "As", "normals": "N"}


def texture_features(maps: np.ndarray, region: np.ndarray) -> np.ndarray:
    """The texture on the texels ``region`` (N, F), float64."""
    a, b = MAP_CHANNELS["texture"]
    return maps[:, region, a:b].reshape(len(maps), -1).astype(np.float64)


def sq_dists(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    return np.maximum((x * x).sum(1)[:, None] + (y * y).sum(1)[None] - 2.0 * x @ y.T, 0.0)


class Ridge:
    """Kernel ridge for every ridge weight from one eigendecomposition of the train kernel:
    c = V (L + alpha n)^-1 V^T (y - mean y), prediction mean y + k_eval c."""

    def __init__(self, k_train: np.ndarray, y: dict[str, np.ndarray]) -> None:
        self.values, self.vectors = np.linalg.eigh(k_train)
        self.means = {n: v.mean(0) for n, v in y.items()}
        self.projected = {n: self.vectors.T @ (v - self.means[n]) for n, v in y.items()}

    def predict(self, k_eval: np.ndarray, name: str, alpha: float) -> np.ndarray:
        shrink = 1.0 / (self.values + alpha * len(self.values))
        return self.means[name] + (k_eval @ self.vectors) @ (shrink[:, None] * self.projected[name])


def score(pred: np.ndarray, maps: np.ndarray, masks: np.ndarray, name: str) -> float:
    """The mean over samples of ``evaluation.metrics.psnr_region`` (its own PSNR, batched)."""
    a, b = MAP_CHANNELS[name]
    p = np.clip(pred.reshape(len(maps), RES, RES, b - a), 0.0, 1.0)
    x = torch.from_numpy(p.transpose(0, 3, 1, 2).astype(np.float64))
    y = torch.from_numpy(maps[..., a:b].transpose(0, 3, 1, 2).astype(np.float64))
    m = torch.from_numpy(masks[:, None].astype(np.float64))
    return float(psnr(x, y, m).mean())


def kernel(x: np.ndarray, y: np.ndarray, kind: str, width: float = 1.0, median: float = 1.0):
    """The (len(x), len(y)) kernel matrix: "linear" x y^T / F; "rbf" with its width a multiple
    of ``median`` (the median train distance)."""
    if kind == "linear":
        return x @ y.T / x.shape[1]
    gamma = 1.0 / (2.0 * (width * median) ** 2)
    return np.exp(-gamma * sq_dists(x, y))


def normal_spread(maps: np.ndarray, masks: np.ndarray, train_normals: np.ndarray) -> float:
    """The mean over samples of the RMS angle (degrees) between each sample's normals and the
    train mean normal map, over its face; maps store normals as (n + 1) / 2."""
    a, b = MAP_CHANNELS["normals"]

    def unit(x: np.ndarray) -> np.ndarray:
        n = x.astype(np.float64) * 2.0 - 1.0
        return n / np.linalg.norm(n, axis=-1, keepdims=True)

    mean = unit(train_normals.mean(0).reshape(RES, RES, b - a))
    angles = [np.degrees(np.arccos(np.clip((unit(m[..., a:b]) * mean).sum(-1), -1.0, 1.0)))[f]
              for m, f in zip(maps, masks, strict=True)]  # fmt: skip
    return float(np.mean([np.sqrt(np.mean(x**2)) for x in angles]))


def run_inputs(folder: Path) -> list:
    """The protocol inputs (``ProtocolInputs``) of the evaluation run ``folder``, from the cache."""
    from evaluation.runner import Evaluation, config_of_run

    cfg = config_of_run(folder)
    ev = Evaluation(replace(cfg, methods=("mean",), sampler_param=()))  # the inputs: no model
    return [ev.inputs(record, index) for index, record in enumerate(ev.records)]


def cached_run(
    folder: Path, methods: tuple[str, ...]
) -> tuple[list, dict[str, np.ndarray], np.ndarray]:
    """The protocol inputs of the evaluation run ``folder``, each method's completions of them
    ({method: (N, yaws, res, res, 10)}, read from the evaluation's cache) and the train mean
    maps (res, res, 10) the run used."""
    from evaluation.runner import Evaluation, config_of_run

    cfg = config_of_run(folder)
    if not any(m in SAMPLERS for m in methods):  # the run's sampler settings name no method here
        cfg = replace(cfg, sampler_param=())
    ev = Evaluation(replace(cfg, methods=methods))
    inputs = [ev.inputs(record, index) for index, record in enumerate(ev.records)]
    maps = {m: np.stack([ev.completions(m, x, i)["maps"] for i, x in enumerate(inputs)])
            for m in methods}  # fmt: skip
    return inputs, maps, ev.context.mean_maps


def view_features(inputs_list: list, yaw: int, seen: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The camera textures of ``inputs_list`` at ``yaw`` on the texels ``seen``, centred (N, F)."""
    x = np.stack([i.partial[yaw][seen] for i in inputs_list]).reshape(len(inputs_list), -1)
    return x.astype(np.float64) - centre


def input_scores(pred: np.ndarray, inputs_list: list, name: str) -> list[float]:
    """``psnr_region`` of each prediction (flat maps ``name``) against its input's truth."""
    c0, c1 = MAP_CHANNELS[name]
    p = np.clip(pred.reshape(len(inputs_list), RES, RES, c1 - c0), 0.0, 1.0)
    return [psnr_region(q, i.truth[..., c0:c1], i.face_mask)
            for q, i in zip(p, inputs_list, strict=True)]  # fmt: skip


def hidden_scores(pred: np.ndarray, inputs_list: list, yaw: int) -> list[float]:
    """The protocol's hidden-texture PSNR of each predicted texture (flat) at ``yaw``: against
    the multi-view truth over the face texels that the view does not see."""
    p = np.clip(pred.reshape(len(inputs_list), RES, RES, 3), 0.0, 1.0)
    return [psnr_region(q, i.fused_texture, i.hidden(yaw))
            for q, i in zip(p, inputs_list, strict=True)]  # fmt: skip


def cell(d) -> str:
    """A paired difference (``evaluation.compare.paired``) as a table cell: "+d [+low, +high]"."""
    return f"{d.diff:+.2f} [{d.low:+.2f}, {d.high:+.2f}]"


def camera_view(
    train: np.ndarray, region: np.ndarray, flat: dict[str, np.ndarray]
) -> tuple[list[str], list[str]]:
    """The camera-view tables' lines, reflectance and hidden texture (module notes)."""
    from evaluation.runner import read_metrics

    test_inputs, val_inputs = run_inputs(TEST_RUN), run_inputs(VAL_RUN)
    rows = read_metrics(TEST_RUN / "metrics.csv")
    texture_rows = read_metrics(TEST_RUN.parent / "multipie_table" / "metrics.csv")
    ids = [i.sample_id for i in test_inputs]
    a, b = MAP_CHANNELS["texture"]
    targets = {**flat, "texture": train[..., a:b].reshape(len(train), -1)}
    refl = ["| yaw | texels seen (share of the face) | map | train mean maps | linear ridge "
            "| default (MCG+DDIM) | ridge - mean maps, 95% | ridge - default, 95% |",
            "|---|---|---|---|---|---|---|---|"]  # fmt: skip
    tex = ["| yaw | best classical (method) | linear ridge | default (MCG+DDIM) "
           "| ridge - best classical, 95% | ridge - default, 95% |",
           "|---|---|---|---|---|---|"]  # fmt: skip
    for yaw in sorted({int(r["yaw"]) for r in rows}):
        seen = region.copy()
        for inputs in test_inputs + val_inputs:
            seen &= inputs.known[yaw] & inputs.face_mask
        xtr = train[:, seen, a:b].reshape(len(train), -1).astype(np.float64)
        centre = xtr.mean(0)
        xtr = xtr - centre
        ridge = Ridge(kernel(xtr, xtr, "linear"), targets)
        k_va = kernel(view_features(val_inputs, yaw, seen, centre), xtr, "linear")
        k_te = kernel(view_features(test_inputs, yaw, seen, centre), xtr, "linear")
        share = seen.sum() / region.sum()
        for n in TARGETS:
            val_psnr = [np.mean(input_scores(ridge.predict(k_va, n, al), val_inputs, n))
                        for al in ALPHAS]  # fmt: skip
            alpha = ALPHAS[int(np.argmax(val_psnr))]
            ridge_s = dict(zip(ids, input_scores(ridge.predict(k_te, n, alpha), test_inputs, n),
                               strict=True))  # fmt: skip
            mean = np.repeat(flat[n].mean(0, keepdims=True), len(ids), 0)
            mean_s = dict(zip(ids, input_scores(mean, test_inputs, n), strict=True))
            here = [r for r in rows if r["method"] == "mcg_ddim" and int(r["yaw"]) == yaw]
            dflt = {r["sample"]: float(r[f"psnr_{n}"]) for r in here}
            vs_mean, vs_default = paired(n, mean_s, ridge_s), paired(n, dflt, ridge_s)
            refl.append(
                f"| {yaw} | {seen.sum()} ({share:.0%}) | {SHORT[n]} (alpha {alpha:g}) | "
                f"{vs_mean.mean_a:.2f} | {vs_mean.mean_b:.2f} | {vs_default.mean_a:.2f} | "
                f"{cell(vs_mean)} | {cell(vs_default)} |"
            )
        val_psnr = [np.mean(hidden_scores(ridge.predict(k_va, "texture", al), val_inputs, yaw))
                    for al in ALPHAS]  # fmt: skip
        alpha = ALPHAS[int(np.argmax(val_psnr))]
        pred = hidden_scores(ridge.predict(k_te, "texture", alpha), test_inputs, yaw)
        ridge_s = dict(zip(ids, pred, strict=True))
        by = {m: {r["sample"]: float(r["psnr_hidden"]) for r in texture_rows
                  if r["method"] == m and int(r["yaw"]) == yaw}
              for m in ("mean", "mirror", "biharmonic", "mcg_ddim")}  # fmt: skip
        best = max(("mean", "mirror", "biharmonic"), key=lambda m: np.mean(list(by[m].values())))
        vs_best, vs_default = paired("t", by[best], ridge_s), paired("t", by["mcg_ddim"], ridge_s)
        tex.append(
            f"| {yaw} | {vs_best.mean_a:.2f} ({best}) | {vs_best.mean_b:.2f} (alpha {alpha:g}) | "
            f"{vs_default.mean_a:.2f} | {cell(vs_best)} | {cell(vs_default)} |"
        )
    return refl, tex


def main() -> None:
    train, train_masks = load("train")
    val, val_masks = load("val")
    test, test_masks = load("test")
    region = train_masks.all(0) & val_masks.all(0) & test_masks.all(0)
    xtr, xva, xte = (texture_features(m, region) for m in (train, val, test))
    centre = xtr.mean(0)
    xtr, xva, xte = xtr - centre, xva - centre, xte - centre
    median = float(np.sqrt(np.median(sq_dists(xtr[:500], xtr[:500]))))
    flat = {n: train[..., slice(*MAP_CHANNELS[n])].reshape(len(train), -1) for n in TARGETS}
    mean_maps = {n: np.repeat(flat[n].mean(0, keepdims=True), len(test), 0) for n in TARGETS}
    base = {n: score(mean_maps[n], test, test_masks, n) for n in TARGETS}

    rows = []
    for kind, widths in (("linear", (1.0,)), ("rbf", WIDTHS)):
        best = {n: (-np.inf, None, None) for n in TARGETS}
        for width in widths:
            k_va, k_te = (kernel(x, xtr, kind, width, median) for x in (xva, xte))
            ridge = Ridge(kernel(xtr, xtr, kind, width, median), flat)
            for alpha in ALPHAS:
                for n in TARGETS:
                    v = score(ridge.predict(k_va, n, alpha), val, val_masks, n)
                    if v > best[n][0]:
                        best[n] = (v, (width, alpha), ridge.predict(k_te, n, alpha))
        for n in TARGETS:
            (width, alpha), pred = best[n][1], best[n][2]
            t = score(pred, test, test_masks, n)
            rows.append((kind, n, width, alpha, best[n][0], t, t - base[n]))
    # the batched score is evaluation.metrics.psnr_region's, sample by sample
    a, b = MAP_CHANNELS["normals"]
    n_map = mean_maps["normals"][0].reshape(RES, RES, b - a)
    one = np.mean(
        [psnr_region(n_map, t[..., a:b], f) for t, f in zip(test, test_masks, strict=True)]
    )
    assert abs(float(one) - base["normals"]) < 1e-9, (one, base["normals"])

    print(f"Kernel ridge from the whole texture ({region.sum()} face texels common to every "
          f"sample, x 3) to each reflectance map; fitted on the {len(train)} train samples of "
          f"{DATA}, ridge weight (and RBF width, x the median train distance {median:.2f}) "
          f"chosen on its {len(val)} val samples, scored on its {len(test)} test samples "
          "(PSNR dB over each sample's face mask, maps in [0, 1]).\n")  # fmt: skip
    print("| map | train mean maps | linear ridge (vs mean) | RBF ridge (vs mean) | goal 1b |")
    print("|---|---|---|---|---|")
    goal = {"diffuse_albedo": "+3", "specular_albedo": "+1", "normals": "+1"}
    for n in TARGETS:
        lin = next(r for r in rows if r[0] == "linear" and r[1] == n)
        rbf = next(r for r in rows if r[0] == "rbf" and r[1] == n)
        print(f"| {n} | {base[n]:.2f} | {lin[5]:.2f} ({lin[6]:+.2f}) | {rbf[5]:.2f} "
              f"({rbf[6]:+.2f}) | {goal[n]} |")  # fmt: skip
    print(f"\nThe normal maps' spread: {normal_spread(test, test_masks, flat['normals']):.2f} "
          "degrees RMS between each test face's normals and the train mean normal map (its "
          "vectors renormalised), over the face.")  # fmt: skip
    print("\nChosen on val (kernel, map: width, ridge weight, val PSNR):\n")
    for kind, n, width, alpha, v, _, _ in rows:
        print(f"- {kind}, {n}: width {width}, alpha {alpha:g}, val {v:.2f} dB")
    print(f"\nFrom a camera's view: the linear ridge from the texels every cached input's camera "
          f"sees at the yaw ({TEST_RUN.parent}'s 32 test samples; ridge weight chosen on "
          f"{VAL_RUN.parent}'s 8 val samples), against the train mean maps and the default "
          "sampler's rows of the same run, paired by sample (PSNR dB, the evaluation's region "
          "and truth).\n")  # fmt: skip
    refl, tex = camera_view(train, region, flat)
    print("\n".join(refl))
    print("\nThe hidden texture from the same views: the same ridge to the whole texture, scored "
          "as `evaluation.multipie_table` scores it (the multi-view truth over the face texels "
          "the view does not see), against the best classical method and the default of "
          f"{TEST_RUN.parent}/multipie_table, paired by sample (PSNR dB).\n")  # fmt: skip
    print("\n".join(tex))


if __name__ == "__main__":
    main()
