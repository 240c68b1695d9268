"""How much of the hidden texture a method that knew the face would get (goal 1a).

    python -m experiments.hidden_texture_face_or_light.oracle_ceiling \
        > experiments/hidden_texture_face_or_light/oracle_ceiling.md

Goal 1a asks the completed hidden texture to beat the best classical fill by 1.5 dB at yaw
30, 60 and 90. The hidden texture is the face's reflectance lit by the part of the light that
the camera's view shows least of. This probe splits the two with oracles, which are not
methods: each knows something of the truth that no completion is given.

* albedo oracle, flat light: the true diffuse albedo, times each channel's mean shading over the
observed face (observed radiance over true albedo, linear), for every hidden texel. * albedo oracle,
SH light: the true diffuse albedo, times a 9-coefficient spherical-harmonics shading per channel
(``relightify.spherical_harmonics.sh_basis`` on the true mesh's world normals) fitted by ridge least
squares to the observed shading; the ridge weight on bands 1-2 chosen on the 8 val samples of
``experiments/mcg_ddim_resampling/val/jumps4`` (every yaw pooled). This is the albedo oracle with
the light extrapolated as physically as one image allows. * albedo oracle, train mean light: the
true diffuse albedo times the train split's mean shading (its mean texture over its mean albedo,
linear), scaled per channel to the observed shading: the mean fill with the face's own albedo in
place of the mean one. * albedo oracle, train mean light x SH: the same, with the scale an SH
shading fitted as above (its own ridge weight chosen on val) instead of a constant. * albedo oracle,
learned light: the true diffuse albedo times a shading predicted by a linear ridge from the observed
shading (``LearnedLight``), fitted on the train split's 2,560 samples, its ridge weight chosen on
val. * light oracle: the train split's mean diffuse albedo, scaled per channel so that its observed
texels match the photo's (as the mean fill is), times the true shading (the multi-view truth's
radiance over the true albedo): the lighting known, the albedo not.

Linear radiance is the sRGB-decoded texture (``CAMERA_GAIN`` is 1), the albedo is decoded likewise;
the estimate is re-encoded and clipped to [0, 1], and scored as ``evaluation.multipie_table`` scores
a completion (the multi-view truth over the face texels the view does not see) on the 32 test
samples of ``experiments/default_vs_classical_32``, paired by sample with the best classical method
of that run. Nothing is sampled: the inputs come from the cache. """

from __future__ import annotations

from pathlib import Path

import numpy as np

from evaluation.compare import paired
from evaluation.methods import sh_shading_fit
from evaluation.metrics import psnr_region
from evaluation.runner import read_metrics
from experiments.albedo_level_from_texture.albedo_scale import load
from experiments.regression_reference.regression_ceiling import Ridge, kernel, run_inputs
from uvmaps.conventions import MAP_CHANNELS, linear_to_srgb, srgb_to_linear

VAL_RUN = Path("experiments/mcg_ddim_resampling/val/jumps4/multipie_table")
TEST_RUN = Path("experiments/default_vs_classical_32/multipie_table")
CLASSICAL = ("mean", "mirror", "biharmonic")
ALPHAS = (1e-6, 1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0)
RIDGE = (0.0, 1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0)
AD = slice(*MAP_CHANNELS["diffuse_albedo"])
EPS = 1e-4
SHADING_FLOOR = 0.01  # linear albedo floor of the learned light's shading


def _observed(x, yaw: int) -> np.ndarray:
    return x.known[yaw] & x.face_mask


def _shading_obs(x, yaw: int) -> tuple[np.ndarray, np.ndarray]:
    """(M, 3) observed linear radiance over the true linear albedo, and its texels' mask."""
    obs = _observed(x, yaw)
    albedo = np.maximum(srgb_to_linear(x.truth[..., AD]), EPS)
    return srgb_to_linear(x.partial[yaw])[obs] / albedo[obs], obs


def albedo_flat(x, yaw: int) -> np.ndarray:
    """The albedo oracle under each channel's mean observed shading, sRGB (res, res, 3)."""
    ratio, _ = _shading_obs(x, yaw)
    return linear_to_srgb(np.clip(srgb_to_linear(x.truth[..., AD]) * ratio.mean(0), 0, 1))


def _sh_shading(x, obs: np.ndarray, ratio: np.ndarray, ridge: float) -> np.ndarray:
    """(res, res, 3) SH shading of the true mesh's normals fitted to ``ratio`` (M, 3) on the
    texels ``obs`` (``evaluation.methods.sh_shading_fit``, as ``mean_sh`` fits it)."""
    return sh_shading_fit(x.geometry_normals, obs, ratio, ridge)


def albedo_sh(x, yaw: int, ridge: float) -> np.ndarray:
    """The albedo oracle under an SH shading fitted on the observed texels, sRGB."""
    ratio, obs = _shading_obs(x, yaw)
    shading = _sh_shading(x, obs, ratio, ridge)
    return linear_to_srgb(np.clip(srgb_to_linear(x.truth[..., AD]) * shading, 0, 1))


def albedo_mean_light(x, yaw: int, mean_maps: np.ndarray, ridge: float | None) -> np.ndarray:
    """The albedo oracle under the train split's mean shading (its mean texture over its mean
    albedo, linear), scaled per channel to the observed shading; with ``ridge`` the scale is
    an SH shading (fitted as in ``albedo_sh``) instead of a constant. sRGB."""
    mean_shading = srgb_to_linear(mean_maps[..., :3]) / np.maximum(
        srgb_to_linear(mean_maps[..., AD]), EPS
    )
    ratio, obs = _shading_obs(x, yaw)
    ratio = ratio / np.maximum(mean_shading[obs], EPS)
    scale = ratio.mean(0) if ridge is None else _sh_shading(x, obs, ratio, ridge)
    return linear_to_srgb(np.clip(srgb_to_linear(x.truth[..., AD]) * mean_shading * scale, 0, 1))


class LearnedLight:
    """The albedo oracle under a shading predicted by a linear ridge (``regression_ceiling``'s
    dual ``Ridge``) from the observed shading, fitted on the train split's whole maps: for
    each yaw, features are the shading (linear texture over linear albedo) on the texels that
    every cached input's view at that yaw sees, targets the whole shading map."""

    def __init__(self, train: np.ndarray, seen: dict[int, np.ndarray]) -> None:
        self.seen = seen
        self.shading = self._shading(train[..., :3], train[..., AD])
        flat = self.shading.reshape(len(train), -1)
        self.ridges, self.centres = {}, {}
        for yaw, texels in seen.items():
            x = self.shading[:, texels].reshape(len(train), -1)
            self.centres[yaw] = x.mean(0)
            x = x - self.centres[yaw]
            self.ridges[yaw] = (x, Ridge(kernel(x, x, "linear"), {"s": flat}))

    @staticmethod
    def _shading(texture: np.ndarray, albedo: np.ndarray) -> np.ndarray:
        lin = srgb_to_linear(texture).astype(np.float64)
        return lin / np.maximum(srgb_to_linear(albedo).astype(np.float64), SHADING_FLOOR)

    def __call__(self, x, yaw: int, alpha: float) -> np.ndarray:
        feats = self._shading(x.partial[yaw], x.truth[..., AD])[self.seen[yaw]].reshape(1, -1)
        xtr, ridge = self.ridges[yaw]
        pred = ridge.predict(kernel(feats - self.centres[yaw], xtr, "linear"), "s", alpha)
        shading = np.maximum(pred.reshape((*x.truth.shape[:2], 3)), 0.0)
        return linear_to_srgb(np.clip(srgb_to_linear(x.truth[..., AD]) * shading, 0, 1))


def light_oracle(x, yaw: int, mean_albedo: np.ndarray) -> np.ndarray:
    """The train mean albedo (scaled to the photo's colour) under the true shading, sRGB."""
    albedo = np.maximum(srgb_to_linear(x.truth[..., AD]), EPS)
    shading = srgb_to_linear(x.fused_texture) / albedo
    mean = srgb_to_linear(mean_albedo)
    obs = _observed(x, yaw)
    observed = srgb_to_linear(x.partial[yaw])[obs]
    gain = observed.mean(0) / np.maximum((mean * shading)[obs].mean(0), EPS)
    return linear_to_srgb(np.clip(mean * shading * gain, 0, 1))


def hidden(inputs: list, estimate, yaw: int) -> dict[str, float]:
    return {x.sample_id: psnr_region(estimate(x, yaw), x.fused_texture, x.hidden(yaw))
            for x in inputs}  # fmt: skip


def _choose_ridge(val_inputs: list, estimate, weights=RIDGE, yaws=None):
    """The weight of the best val hidden-texture PSNR (every val yaw, or ``yaws``, pooled)."""
    yaws = list(val_inputs[0].partial) if yaws is None else yaws
    scores = {r: float(np.mean([np.mean(list(hidden(val_inputs, lambda x, y, r=r: estimate(x, y, r),
                                                     y).values())) for y in yaws]))
              for r in weights}  # fmt: skip
    return max(scores, key=scores.get), scores


def main() -> None:
    from evaluation.runner import Evaluation, config_of_run

    test_inputs, val_inputs = run_inputs(TEST_RUN), run_inputs(VAL_RUN)
    mean_maps = Evaluation(config_of_run(TEST_RUN)).context.mean_maps
    rows = read_metrics(TEST_RUN / "metrics.csv")
    yaws = sorted({int(r["yaw"]) for r in rows})
    r_sh, val_sh = _choose_ridge(val_inputs, albedo_sh)
    r_mean, val_mean = _choose_ridge(
        val_inputs, lambda x, y, r: albedo_mean_light(x, y, mean_maps, r)
    )
    seen = {}
    for yaw in yaws:
        seen[yaw] = mean_maps[..., 0] >= 0
        for x in test_inputs + val_inputs:
            seen[yaw] &= x.known[yaw] & x.face_mask
    learned = LearnedLight(load("train")[0], seen)
    a_learned, val_learned = _choose_ridge(val_inputs, learned, ALPHAS, yaws)
    estimates = {
        "albedo oracle, flat light": albedo_flat,
        f"albedo oracle, SH light (ridge {r_sh:g})": lambda x, y: albedo_sh(x, y, r_sh),
        "albedo oracle, train mean light": lambda x, y: albedo_mean_light(x, y, mean_maps, None),
        f"albedo oracle, train mean light x SH (ridge {r_mean:g})":
            lambda x, y: albedo_mean_light(x, y, mean_maps, r_mean),
        f"albedo oracle, learned light (alpha {a_learned:g})":
            lambda x, y: learned(x, y, a_learned),
        "light oracle": lambda x, y: light_oracle(x, y, mean_maps[..., AD]),
    }  # fmt: skip

    def fmt(scores: dict[float, float]) -> str:
        return ", ".join(f"{r:g}: {v:.2f}" for r, v in scores.items())

    print(
        f"Oracles of the hidden texture (module notes): PSNR dB on the {len(test_inputs)} test "
        f"samples of {TEST_RUN.parent}, scored as evaluation.multipie_table scores a "
        "completion; in brackets the paired difference from the best classical method of "
        "that run, with its 95% interval. The SH ridge weights were chosen on the "
        f"{len(val_inputs)} val samples of {VAL_RUN.parent}, every yaw pooled (val PSNR by "
        f"weight, SH light: {fmt(val_sh)}; mean light x SH: {fmt(val_mean)}; learned light, "
        f"at yaws {yaws}: {fmt(val_learned)}).\n"
    )
    print("| yaw | best classical (method) | default (MCG+DDIM) | " + " | ".join(estimates) + " |")
    print("|---" * (len(estimates) + 3) + "|")
    for yaw in yaws:
        by = {m: {r["sample"]: float(r["psnr_hidden"]) for r in rows
                  if r["method"] == m and int(r["yaw"]) == yaw}
              for m in (*CLASSICAL, "mcg_ddim")}  # fmt: skip
        best = max(CLASSICAL, key=lambda m: np.mean(list(by[m].values())))
        columns = [by["mcg_ddim"]] + [hidden(test_inputs, e, yaw) for e in estimates.values()]
        cells = []
        for scores in columns:
            d = paired("t", by[best], scores)
            cells.append(f"{d.mean_b:.2f} ({d.diff:+.2f} [{d.low:+.2f}, {d.high:+.2f}])")
        print(f"| {yaw} | {d.mean_a:.2f} ({best}) | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
