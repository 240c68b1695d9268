"""``python -m evaluation.reflectance_psnr``: reflectance from one view (the paper's Tables 2,
3 and 4).

PSNR and SSIM of the diffuse albedo, the specular albedo and the normals (model space: Ad
sRGB-encoded, As linear, N as (n + 1) / 2; face region) against the test split's ground truth,
completed from the partial texture of the yaw-0 view (``--yaw`` for another), per sampler, with
baselines on the same inputs: the train split's mean maps; a classical delighting of the partial
texture (``evaluation.methods.delight``) with the mean specular albedo; and the geometry's flat
normal (0, 0, 1). Also the run time per completion of each sampler on this machine (Table 3).
Shares its inputs and completions with ``evaluation.multipie_table`` (the cache). Writes
``OUT/metrics.csv``, ``table.md``, ``table.csv``, ``table.tex``, ``config.json`` and
``psnr_by_yaw.png`` (each map's PSNR against the view's yaw).

    python -m evaluation.reflectance_psnr
    python -m evaluation.reflectance_psnr --quick --out /tmp/refl
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from evaluation import methods as M
from evaluation.runner import EvalConfig, command_main, metrics_rows, read_fits, samples_noun
from evaluation.tables import Table, fit_note, fit_table, mean_of, plot_by_yaw, write_tables
from uvmaps.conventions import MAP_CHANNELS

__all__ = ["ReflectanceConfig", "main", "make_tables"]

# Relightify Table 4 (its Table 2's "Ours" row is MCG), and Table 3's run times (RTX 2080 Ti).
PUBLISHED = {
    "score_sde": (20.80, 0.808, 26.69, 0.845, 26.86, 0.784),
    "repaint": (20.08, 0.813, 26.65, 0.848, 27.27, 0.801),
    "mcg": (22.47, 0.825, 27.17, 0.853, 26.69, 0.781),
    "mcg_ddim": (21.94, 0.817, 26.88, 0.846, 26.45, 0.774),
    "AvatarMe++ (Table 2)": (18.30, float("nan"), 19.77, float("nan"), 27.26, float("nan")),
}
PAPER_SECONDS = {"score_sde": "17 s", "repaint": "3 min", "mcg": "1 min", "mcg_ddim": "12 s"}
COLUMNS = [f"{m}_{n}" for n in ("diffuse_albedo", "specular_albedo", "normals")
           for m in ("psnr", "ssim")]  # fmt: skip
COLUMNS += ["psnr_si_diffuse_albedo", "psnr_wb_diffuse_albedo"]


@dataclass
class ReflectanceConfig(EvalConfig):
    methods: tuple[str, ...] = M.SAMPLERS
    """Samplers to run (the baselines are always scored)."""
    yaw: int = 0
    """The view whose partial texture is completed."""


def _mean_maps(inputs, yaw, context) -> np.ndarray:
    return context.mean_maps.copy()


def _delighting(inputs, yaw, context) -> np.ndarray:
    maps = context.mean_maps.copy()
    a, b = MAP_CHANNELS["diffuse_albedo"]
    mean_albedo = context.mean_maps[..., a:b]
    maps[..., a:b] = M.delight(inputs.partial[yaw], inputs.known[yaw], inputs.normals(yaw),
                               inputs.face_mask, mean_albedo, context.layout_mask)  # fmt: skip
    a, b = MAP_CHANNELS["normals"]
    maps[..., a:b] = M.flat_normals(maps.shape[:2])
    return maps


BASELINES = {"train mean maps": _mean_maps, "delighting + flat normal": _delighting}


def make_tables(
    rows: list[dict], yaw: int, fits: list[dict] | None = None, noun: str = "test samples"
) -> list[Table]:
    """The tables of ``table.md`` for the ``yaw`` view; ``fits`` (``fits.csv``, a fitted
    geometry): a note on the reflectance table and the fit table; ``noun``: what the samples
    are (``runner.samples_noun``)."""
    rows = [r for r in rows if r["yaw"] == yaw]
    methods = list(dict.fromkeys(r["method"] for r in rows))
    samples = len({r["sample"] for r in rows})
    header = ["method", "Ad PSNR", "Ad SSIM", "As PSNR", "As SSIM", "N PSNR", "N SSIM"]
    gains = ["Ad PSNR up to exposure", "Ad PSNR up to exposure and light colour"]
    t = Table(f"Reflectance from the {yaw}° view (face region, {samples} {noun})",
              [*header, *gains])  # fmt: skip
    for m in methods:
        t.add(m, *[mean_of(rows, c, method=m) for c in COLUMNS])
    t.note = ("The last two columns score the diffuse albedo after the least-squares linear "
              "gain onto the truth (one scalar; one per channel): a photo fixes the albedo "
              "only up to the camera's exposure and the light's colour "
              "(evaluation/metrics.py).")  # fmt: skip
    p = Table("Published figures on other data (Relightify Tables 2 and 4; not ours)", header)
    for name, figures in PUBLISHED.items():
        p.add(name, *figures)
    timing = Table("Run time per completion on this machine (Table 3)",
                   ["sampler", "model calls", "seconds", "paper (RTX 2080 Ti)"])  # fmt: skip
    for m in methods:
        if m in M.SAMPLERS:
            timing.add(m, mean_of(rows, "model_calls", method=m),
                       mean_of(rows, "seconds", method=m), PAPER_SECONDS[m])  # fmt: skip
    timing.note = ("Model calls: denoiser calls of one completion (a batch of all yaws of a "
                   "sample is completed in as many calls). Seconds: the sampling loop of that "
                   "batch over its size, CPU threads as configured.")  # fmt: skip
    if fits:
        t.note += " " + fit_note([f for f in fits if f["yaw"] == yaw])
        return [t, timing, fit_table(fits), p]
    return [t, timing, p]


def run(cfg: ReflectanceConfig) -> Path:
    out = cfg.out or Path("results/reflectance_psnr")
    yaws = cfg.protocol().yaws
    if cfg.yaw not in yaws:
        raise ValueError(f"--yaw {cfg.yaw} is not a protocol view; choose one of {list(yaws)}")
    rows = metrics_rows(cfg, out, BASELINES)
    write_tables(out, make_tables(rows, cfg.yaw, read_fits(out), samples_noun(cfg, out)))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    panels = [("psnr_diffuse_albedo", "diffuse albedo"),
              ("psnr_specular_albedo", "specular albedo"), ("psnr_normals", "normals")]  # fmt: skip
    plot_by_yaw(out / "psnr_by_yaw.png", rows, methods, sorted({r["yaw"] for r in rows}), panels)
    return out


def main(argv: list[str] | None = None) -> int:
    return command_main("evaluation.reflectance_psnr", ReflectanceConfig, run, __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
