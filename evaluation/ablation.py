"""``python -m evaluation.ablation``: what a sampler's paste and draw choices are worth, on the
protocol's inputs (``docs/protocol.md``), beside the classical methods.

Each test sample's partial textures (all yaws in one batch) are completed ``--draws`` (K) times
by the sampler (``--methods``; MCG+DDIM by default)
with ``paste_known=False``, so that the decoded draws are cached once
(``results/cache/.../ablation-*``) and every variant is made from the same draws:

    one draw, plain paste       draw 0, the observed texels replaced (the paper's setting)
    one draw, seamless paste    draw 0, ``seamless_paste`` (Poisson: the completion's own
                                differences kept, its level taken from the observed texels)
    mean of K, plain paste      the per-texel mean of the K draws (the posterior mean, the
                                least-squares estimate), then a plain paste
    mean of K, seamless paste   the same with the seamless paste

Scored like ``evaluation.multipie_table`` and ``evaluation.reflectance_psnr`` (``runner.score``)
with the classical methods (mean, mirror, biharmonic) and the train split's mean maps on the
same inputs. Writes ``OUT/metrics.csv``, ``table.md`` / ``.csv`` / ``.tex`` (hidden-texture
PSNR by yaw and its margin over the best classical method; reflectance PSNR from the yaw-0
view and its margin over the train mean maps), ``psnr_by_yaw.png`` and ``config.json``.

    python -m evaluation.ablation --samples 8 --draws 4
    python -m evaluation.ablation --quick --out /tmp/ablation
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from evaluation import methods as M
from evaluation.runner import (
    EvalConfig,
    Evaluation,
    batch_of,
    command_main,
    read_cached,
    read_metrics,
    samples_noun,
    score,
    write_cached,
    write_metrics,
)
from evaluation.tables import Table, mean_of, plot_by_yaw, write_tables
from uvmaps.cli import write_config
from uvmaps.conventions import MAP_CHANNELS
from uvmaps.image_io import output_folder_problem

__all__ = ["VARIANTS", "AblationConfig", "main", "make_tables", "variant_maps"]

VARIANTS = ("one draw, plain paste", "one draw, seamless paste", "mean of K, plain paste",
            "mean of K, seamless paste")  # fmt: skip
TRAIN_MEAN = "train mean maps"


@dataclass
class AblationConfig(EvalConfig):
    samples: int = 8
    """Test samples (one per subject, the split's maps alternating)."""
    methods: tuple[str, ...] = ("mcg_ddim",)
    """The sampler whose variants are compared (one)."""
    draws: int = 4
    """K: draws per input (the mean-of-K variants average them)."""


def _label(variant: str, k: int) -> str:
    return variant.replace("K", str(k))


def variant_maps(draws: np.ndarray, partial: np.ndarray, known: np.ndarray,
                 layout: np.ndarray, variant: str) -> np.ndarray:  # fmt: skip
    """draws (N, K, res, res, 10) decoded in model space, partial (N, res, res, 3), known (N,
    res, res), layout (res, res) -> (N, res, res, 10) the variant's maps, in [0, 1]."""
    import torch

    from relightify.inpaint.latent_constraint import paste_observed, seamless_paste

    chosen = draws[:, 0] if variant.startswith("one draw") else draws.mean(1)
    maps = torch.from_numpy(np.ascontiguousarray(chosen.transpose(0, 3, 1, 2))).double()
    given = torch.zeros_like(maps)
    a, b = MAP_CHANNELS["texture"]
    given[:, a:b] = torch.from_numpy(partial.transpose(0, 3, 1, 2)).double()
    observed = {"texture": torch.from_numpy(known[:, None].astype(np.float64))}
    if variant.endswith("seamless paste"):
        region = torch.from_numpy(layout[None, None].astype(np.float64))
        out = seamless_paste(maps, given, observed, MAP_CHANNELS, region)
    else:
        out = paste_observed(maps, given, observed, MAP_CHANNELS)
    return out.clamp(0.0, 1.0).permute(0, 2, 3, 1).numpy().astype(np.float32)


def _draws(ev: Evaluation, sampler: str, inputs, index: int, k: int) -> np.ndarray:
    """(yaws, K, res, res, 10): the sampler's K decoded draws per yaw, no paste (cached)."""
    folder = ev.method_dirs[sampler].with_name(ev.method_dirs[sampler].name + f"-ablation-k{k}")
    path = folder / f"{inputs.sample_id}.npz"
    seed = ev.sample_seed(index)
    cached = read_cached(path, seed)
    if cached is not None:
        return cached["draws"]
    draws, _ = M.sampler_draws(sampler, batch_of(inputs), ev.context, seed, samples=k,
                               paste_known=False)  # fmt: skip
    write_cached(path, {"draws": draws}, seed)
    return draws


def evaluate_variants(cfg: AblationConfig) -> list:
    from tqdm import tqdm

    if len(cfg.methods) != 1 or cfg.methods[0] not in M.SAMPLERS:
        raise ValueError(f"--methods takes one sampler of {', '.join(M.SAMPLERS)}")
    if cfg.draws < 2:
        raise ValueError(f"--draws must be at least 2 (the mean of K draws), got {cfg.draws}")
    sampler = cfg.methods[0]
    ev = Evaluation(replace(cfg, methods=(*M.CLASSICAL, sampler), seamless=False,
                            posterior_samples=1))  # fmt: skip
    rows = []
    bar = tqdm(ev.records, desc="ablation", unit="sample", disable=not cfg.progress,
               dynamic_ncols=True)  # fmt: skip
    for index, record in enumerate(bar):
        inputs = ev.inputs(record, index)
        yaws = list(inputs.partial)
        for method in M.CLASSICAL:
            done = ev.completions(method, inputs, index)
            rows += [score(inputs, y, method, done["maps"][j], 0.0, 0.0)
                     for j, y in enumerate(yaws)]  # fmt: skip
        rows += [score(inputs, y, TRAIN_MEAN, ev.context.mean_maps, 0.0, 0.0) for y in yaws]
        draws = _draws(ev, sampler, inputs, index, cfg.draws)
        batch = batch_of(inputs)
        for variant in VARIANTS:
            maps = variant_maps(draws, batch.partial, batch.known, ev.context.layout_mask, variant)
            label = _label(variant, cfg.draws)
            rows += [score(inputs, y, label, maps[j], 0.0, 0.0) for j, y in enumerate(yaws)]
    return rows


def make_tables(rows: list[dict], sampler: str, k: int, noun: str = "test samples") -> list[Table]:
    yaws = sorted({abs(r["yaw"]) for r in rows})
    samples = len({r["sample"] for r in rows})
    variants = [_label(v, k) for v in VARIANTS]

    def hidden(method: str, a: int) -> float:
        return mean_of(rows, "psnr_hidden", method=method, yaw=lambda y: abs(y) == a)

    best = {a: max(hidden(m, a) for m in M.CLASSICAL) for a in yaws}
    heads = [f"±{a}°" if a else "0°" for a in yaws]
    t = Table(f"Hidden-texture PSNR (dB) against the multi-view truth by yaw ({sampler}, "
              f"{samples} {noun})", ["method", *heads, *[f"{h} vs best classical"
                                                             for h in heads]])  # fmt: skip
    for m in [*M.CLASSICAL, *variants]:
        values = [hidden(m, a) for a in yaws]
        t.add(m, *values, *[v - best[a] for v, a in zip(values, yaws, strict=True)])
    t.note = f"Best classical: the highest of {', '.join(M.CLASSICAL)} at that yaw."
    maps = ("diffuse_albedo", "specular_albedo", "normals")
    r = Table(f"Reflectance PSNR (dB) from the 0° view ({samples} {noun})",
              ["method", "Ad", "As", "N", "Ad vs train mean", "As vs train mean",
               "N vs train mean"])  # fmt: skip

    def refl(method: str, name: str) -> float:
        return mean_of(rows, f"psnr_{name}", method=method, yaw=0)

    base = [refl(TRAIN_MEAN, n) for n in maps]
    for m in [TRAIN_MEAN, *variants]:
        values = [refl(m, n) for n in maps]
        r.add(m, *values, *[v - b for v, b in zip(values, base, strict=True)])
    full = Table("Full face texture PSNR (dB, observed texels kept) by yaw",
                 ["method", *heads])  # fmt: skip
    for m in [*M.CLASSICAL, *variants]:
        full.add(m, *[mean_of(rows, "psnr", method=m, yaw=lambda y, a=a: abs(y) == a)
                      for a in yaws])  # fmt: skip
    return [t, r, full]


def run(cfg: AblationConfig) -> Path:
    out = cfg.out or Path("out/ablation")
    problem = output_folder_problem(out)
    if problem:
        raise ValueError(problem)
    if not cfg.from_metrics:
        rows = evaluate_variants(cfg)
        out.mkdir(parents=True, exist_ok=True)
        write_metrics(rows, out / "metrics.csv")
        write_config(out / "config.json", cfg)
    rows = read_metrics(out / "metrics.csv")
    write_tables(out, make_tables(rows, cfg.methods[0], cfg.draws, samples_noun(cfg, out)))
    methods = list(dict.fromkeys(r["method"] for r in rows if r["method"] != TRAIN_MEAN))
    plot_by_yaw(out / "psnr_by_yaw.png", rows, methods, sorted({r["yaw"] for r in rows}),
                [("psnr_hidden", "hidden face texels vs multi-view truth"),
                 ("psnr", "full face texture vs multi-view truth")])  # fmt: skip
    return out


def main(argv: list[str] | None = None) -> int:
    return command_main("evaluation.ablation", AblationConfig, run, __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
