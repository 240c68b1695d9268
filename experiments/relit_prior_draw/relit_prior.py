"""Does the prior's completion add anything once the light is extrapolated physically?

    python -m experiments.relit_prior_draw.relit_prior > experiments/relit_prior_draw/relit_prior.md

``experiments/hidden_texture_face_or_light/oracle_ceiling.md`` found the hidden texture to be almost
all light, and ``mean_sh`` (the train mean texture relit to the view by a spherical-harmonics
shading fitted to the observed texels, ``evaluation.methods.mean_sh_texture``) above the default
sampler at every yaw. This probe asks whether the prior's draw is a better base for that relighting
than the train mean texture: the default sampler (MCG+DDIM at its defaults, the default checkpoint,
the seeds of ``experiments/default_vs_classical_32``) is run again on the 32 test samples without
putting the observed texels back (``sampler_draws(..., paste_known=False)``), so that its texture on
the observed texels says how its light differs from the photo's; ``mean_sh_texture`` then relights
the draw's texture instead of the mean texture (the same ridge), and the hidden texture is scored as
``evaluation.multipie_table`` scores it, paired by sample with ``mean_sh``, the best of the three
classical methods of goal 1a, and the default (pasted) of ``experiments/default_vs_classical_32``.

The draws are kept in ``out/relit_prior/`` (not committed; about 25 min on 2 CPU threads to
make, seconds to score once there).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from evaluation.compare import paired
from evaluation.methods import mean_sh_texture, sampler_draws
from evaluation.metrics import psnr_region
from evaluation.runner import Evaluation, batch_of, config_of_run, read_metrics
from experiments.blend_with_classical_fill.blend_classical import CLASSICAL, TEST_RUN
from experiments.regression_reference.regression_ceiling import cell

DRAWS = Path("out/relit_prior")


def draws(ev: Evaluation, inputs, index: int) -> np.ndarray:
    """(yaws, res, res, 10) unpasted draws of the default sampler for one input, cached."""
    path = DRAWS / f"{inputs.sample_id}.npz"
    if path.is_file():
        return np.load(path)["maps"]
    out, _ = sampler_draws("mcg_ddim", batch_of(inputs), ev.context, ev.sample_seed(index),
                           paste_known=False)  # fmt: skip
    maps = out[:, 0]
    DRAWS.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".tmp.npz")
    np.savez_compressed(tmp, maps=maps)
    tmp.rename(path)
    return maps


def main() -> None:
    from tqdm import tqdm

    ev = Evaluation(replace(config_of_run(TEST_RUN), methods=("mcg_ddim",)))
    rows = read_metrics(TEST_RUN / "metrics.csv")
    inputs = [ev.inputs(r, i) for i, r in enumerate(ev.records)]
    yaws = list(inputs[0].partial)
    relit: dict[int, dict[str, float]] = {y: {} for y in yaws}
    raw: dict[int, dict[str, float]] = {y: {} for y in yaws}
    for index, x in enumerate(tqdm(inputs, desc="draws", unit="sample")):
        d = draws(ev, x, index)
        for j, yaw in enumerate(yaws):
            known = x.known[yaw] & x.face_mask
            texture = d[j][..., :3]
            fill = mean_sh_texture(x.partial[yaw], known, x.normals(yaw), texture)
            relit[yaw][x.sample_id] = psnr_region(fill, x.fused_texture, x.hidden(yaw))
            raw[yaw][x.sample_id] = psnr_region(texture, x.fused_texture, x.hidden(yaw))
    print(
        f"The default sampler's draw relit to the view (module notes): hidden-texture PSNR dB on "
        f"the {len(inputs)} test samples of {TEST_RUN.parent}; in brackets the paired "
        "difference, with its 95% interval.\n"
    )
    print("| yaw | best of mean, mirror, biharmonic | mean_sh | default (pasted) | the draw, "
          "unpasted | the draw relit | relit - mean_sh | relit - default |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for yaw in yaws:
        by = {m: {r["sample"]: float(r["psnr_hidden"]) for r in rows
                  if r["method"] == m and int(r["yaw"]) == yaw}
              for m in (*CLASSICAL, "mean_sh", "mcg_ddim")}  # fmt: skip
        best = max(CLASSICAL, key=lambda m: np.mean(list(by[m].values())))
        cells = []
        for a in ("mean_sh", "mcg_ddim"):
            d = paired("t", by[a], relit[yaw])
            cells.append(cell(d))
        vs_best = paired("t", by[best], relit[yaw])
        print(
            f"| {yaw} | {vs_best.mean_a:.2f} ({best}) | {np.mean(list(by['mean_sh'].values())):.2f}"
            f" | {np.mean(list(by['mcg_ddim'].values())):.2f} | "
            f"{np.mean(list(raw[yaw].values())):.2f} | {vs_best.mean_b:.2f} "
            f"({vs_best.diff:+.2f} over the best) | " + " | ".join(cells) + " |"
        )


if __name__ == "__main__":
    main()
