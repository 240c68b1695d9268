"""``python -m evaluation.prior_checks``: two checks of a checkpoint's prior.

**Spread**: ``--prior-samples`` (64) unconditional samples of the prior
(``relightify.complete.sample_prior``, DDIM by default). For every sample and every dataset
sample, the mean colour over the layout's face region of the texture T and of the diffuse
albedo Ad (model space: both sRGB-encoded); the spread is the standard deviation of those
means over the samples (per channel, ddof 1), and the prior's spread is reported over the
data's (train and test splits). Criterion: the ratio of the channel-mean spreads in
[0.8, 1.2]. The face region is the texel-wise majority of the train split's face masks (the
layout's mask: every sample of a rendered dataset has the same one).

**Seam**: each test sample's texture observed on one side of the face only: the face
texels with u < 0.5 + ``--margin`` (u = (column + 0.5) / W; the layout is mirror-symmetric
about u = 0.5, so this is one half of the face and a strip of the other, as a three-quarter
view sees it), completed with ``relightify.complete.DEFAULT_ALGORITHM`` (observed texels pasted
back, seamlessly unless ``--no-seamless``). The colour step across the known-mask edge
(``edge_step``): along each row of texels, at every place where an observed face texel meets a
hidden face texel, the mean colour of the ``--ring`` (2) face texels just inside the observed
region against the ``--ring`` just outside it, |mean_in - mean_out| averaged over the channels
and then over every such edge of the sample. The same on the ground-truth texture at the same
places; criterion: mean step of the completions over mean step of the truths at most 1.5. For
context, the PSNR of the completed texture over the hidden face texels.

Writes ``OUT/table.md``, ``table.csv``, ``table.tex``, ``config.json``, ``per_sample.csv``
(the seam figures of every test sample) and ``prior_checks.png`` (the face-mean colour of the
prior's samples beside the data's, and a few completions with the mask edge).

    python -m evaluation.prior_checks                      # data/compact, the default
    python -m evaluation.prior_checks --data data/default --n 16 --threads 1
"""

from __future__ import annotations

import csv
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from evaluation.metrics import psnr_region
from evaluation.tables import Table, write_tables
from uvmaps.cli import write_config
from uvmaps.conventions import MAP_CHANNELS
from uvmaps.image_io import atomic_path, output_folder_problem

__all__ = [
    "PriorChecksConfig",
    "SeamResult",
    "edge_step",
    "face_mean_colours",
    "main",
    "one_sided_mask",
    "run",
    "spread",
]

SPREAD_RANGE = (0.8, 1.2)
"""The spread check's criterion: the prior's spread within 20% of the data's."""
SEAM_LIMIT = 1.5
"""The seam check's criterion: the completion's step at most 1.5 times the truth's."""
SPREAD_MAPS = ("texture", "diffuse_albedo")


@dataclass
class PriorChecksConfig:
    data: Path = Path("data/compact")
    """Dataset folder (``datagen.render_uv``): train and test splits of ``packed/``; the
    default is the shipped checkpoints' dataset, as in the other evaluation commands."""
    checkpoint: Path | None = None
    """A ``model.safetensors``; default: ``relightify.model.DEFAULT_CHECKPOINT``."""
    out: Path = Path("results/prior_checks")
    prior_samples: int = 64
    """Unconditional samples of the prior for the spread."""
    prior_algorithms: tuple[Literal["ddim", "ddpm"], ...] = ("ddim",)
    """Unconditional samplers (one table row each); ``relightify.sample --unconditional``
    uses ddpm (1,000 steps), ddim is 5 times cheaper (200 steps)."""
    steps: int | None = None
    """Reverse steps of every sampler; default: each sampler's own (200 for ddim and
    mcg_ddim, 1,000 for ddpm)."""
    n: int = 0
    """Test samples for the seam (the first n of the split); 0: all of them."""
    seamless: bool = True
    """Seam check: observed texels put back with ``seamless_paste`` (the default of
    ``relightify.complete``); --no-seamless: a plain paste."""
    margin: float = 0.05
    """The observed side: face texels with u < 0.5 + margin."""
    ring: int = 2
    """k: texels on either side of the mask edge whose mean colours are compared."""
    batch: int = 16
    """Samples per sampler call (prior and completions)."""
    seed: int = 0
    threads: int = 2
    """torch CPU threads."""
    progress: bool = True
    figure: bool = True


# ----------------------------------------------------------------------------- the measures


def _repo_relative(path: Path) -> Path:
    """``path`` relative to the repository root when it lies under it (the default checkpoint)."""
    root = Path(__file__).resolve().parents[1]
    try:
        return path.resolve().relative_to(root)
    except ValueError:
        return path


def face_mean_colours(maps: np.ndarray, face: np.ndarray) -> np.ndarray:
    """maps (N, H, W, C), face (H, W) or (N, H, W) bool -> (N, C): each sample's mean of each
    channel over its face texels."""
    maps = np.asarray(maps, np.float64)
    face = np.broadcast_to(np.asarray(face, bool), maps.shape[:3])
    counts = face.sum(axis=(1, 2))
    if np.any(counts == 0):
        raise ValueError("face_mean_colours: a sample has an empty face region")
    return (maps * face[..., None]).sum(axis=(1, 2)) / counts[:, None]


def spread(means: np.ndarray) -> np.ndarray:
    """means (N, C) -> (C,) standard deviation over the N samples (ddof 1; 0 for N = 1)."""
    means = np.asarray(means, np.float64)
    if means.shape[0] < 2:
        return np.zeros(means.shape[1])
    return means.std(axis=0, ddof=1)


def one_sided_mask(face: np.ndarray, margin: float = 0.05) -> np.ndarray:
    """face (..., H, W) bool -> the face texels with u < 0.5 + margin, u = (column + 0.5) / W
    (column 0 at u = 0): what a three-quarter view of the face sees."""
    face = np.asarray(face, bool)
    w = face.shape[-1]
    u = (np.arange(w) + 0.5) / w
    return face & (u < 0.5 + margin)


def _edges(known: np.ndarray, face: np.ndarray, ring: int):
    """Every (row, inside columns, outside columns) where, along a row, an observed face texel
    meets a hidden face texel: up to ``ring`` contiguous texels of each kind away from the
    meeting point (at least one of each)."""
    hidden = face & ~known
    known = known & face
    h, w = face.shape
    for r in range(h):
        for c in range(w - 1):
            for a, b, step in ((known, hidden, 1), (hidden, known, -1)):
                # a at c and b at c + 1: the known texel is at c (step +1) or c + 1 (step -1)
                if not (a[r, c] and b[r, c + 1]):
                    continue
                k0, h0 = (c, c + 1) if step == 1 else (c + 1, c)
                inside = _run(known[r], k0, -step, ring)
                outside = _run(hidden[r], h0, step, ring)
                yield r, inside, outside


def _run(row: np.ndarray, start: int, direction: int, ring: int) -> list[int]:
    cols = []
    c = start
    while 0 <= c < row.shape[0] and row[c] and len(cols) < ring:
        cols.append(c)
        c += direction
    return cols


def edge_step(texture: np.ndarray, known: np.ndarray, face: np.ndarray, ring: int = 2) -> float:
    """The mean colour step across the known-mask edge: texture (H, W, C), known and face
    (H, W) bool. At every place along a row where an observed face texel meets a hidden face
    texel, |mean of the ring observed texels - mean of the ring hidden texels| averaged over
    the channels; the mean over every such place. NaN when the mask has no such edge."""
    if ring < 1:
        raise ValueError(f"ring must be at least 1, got {ring}")
    texture = np.asarray(texture, np.float64)
    steps = [
        np.abs(texture[r, inside].mean(0) - texture[r, outside].mean(0)).mean()
        for r, inside, outside in _edges(np.asarray(known, bool), np.asarray(face, bool), ring)
    ]
    return float(np.mean(steps)) if steps else float("nan")


@dataclass
class SeamResult:
    """The seam check of one sample: the step of the completion and of the truth, and the
    completion's PSNR over the hidden face texels."""

    sample: str
    step_completion: float
    step_truth: float
    psnr_hidden: float


# ----------------------------------------------------------------------------- the runs


def _load(cfg: PriorChecksConfig):
    import torch

    from relightify.data import PackedSplit
    from relightify.model import DEFAULT_CHECKPOINT, LatentModel

    torch.set_num_threads(max(1, cfg.threads))
    model = LatentModel.from_checkpoint(cfg.checkpoint or DEFAULT_CHECKPOINT)
    model.eval()
    splits = {s: PackedSplit(cfg.data, s, model.res) for s in ("train", "test")}
    return model, splits


def _unit(split, indices) -> tuple[np.ndarray, np.ndarray]:
    """Maps (B, H, W, 10) in model space [0, 1] and face masks (B, H, W) bool."""
    from uvmaps.conventions import from_network

    maps, face = split.batch(indices)
    return from_network(maps).permute(0, 2, 3, 1).numpy(), face[:, 0].numpy() > 0.5


def _layout_mask(split, res: int) -> np.ndarray:
    """(res, res) bool: the texel-wise majority of the split's face masks, area-resized like
    the maps (``PackedSplit.batch``)."""
    import torch

    from relightify.data import resize_maps

    share = np.zeros(split.face_mask.shape[1:], np.float64)
    for start in range(0, len(split), 256):
        share += split.face_mask[start : start + 256].sum(0, dtype=np.float64)
    share = torch.from_numpy((share / len(split)).astype(np.float32))
    return resize_maps(share[None, None], res)[0, 0].numpy() >= 0.5


def _split_means(split, layout: np.ndarray, batch: int) -> np.ndarray:
    chans = [np.r_[slice(*MAP_CHANNELS[m])] for m in SPREAD_MAPS]
    out = []
    for start in range(0, len(split), max(batch, 64)):
        maps, _ = _unit(split, range(start, min(start + max(batch, 64), len(split))))
        out.append(face_mean_colours(maps[..., np.concatenate(chans)], layout))
    return np.concatenate(out)


def _prior_means(model, algorithm: str, cfg: PriorChecksConfig, layout, bar) -> np.ndarray:
    import torch

    from relightify.complete import default_params, sample_prior

    chans = np.concatenate([np.r_[slice(*MAP_CHANNELS[m])] for m in SPREAD_MAPS])
    params = default_params(algorithm, num_steps=cfg.steps)
    out = []
    for b, start in enumerate(range(0, cfg.prior_samples, cfg.batch)):
        n = min(cfg.batch, cfg.prior_samples - start)
        bar.set_postfix_str(f"prior {algorithm} {start + n}/{cfg.prior_samples}")
        with torch.no_grad():
            result = sample_prior(model, n, algorithm=algorithm, params=params,
                                  seed=cfg.seed * 1000 + b,
                                  callback=lambda _info: bar.update(1))  # fmt: skip
        maps = result.unit_maps().permute(0, 2, 3, 1).numpy()
        out.append(face_mean_colours(maps[..., chans], layout))
    return np.concatenate(out)


def _seam(model, split, cfg: PriorChecksConfig, bar) -> tuple[list[SeamResult], list]:
    import torch

    from relightify.complete import DEFAULT_ALGORITHM, complete, default_params
    from uvmaps.conventions import to_network

    n = len(split) if cfg.n <= 0 else min(cfg.n, len(split))
    t = slice(*MAP_CHANNELS["texture"])
    results, examples = [], []
    for b, start in enumerate(range(0, n, cfg.batch)):
        idx = list(range(start, min(start + cfg.batch, n)))
        bar.set_postfix_str(f"seam {idx[-1] + 1}/{n}")
        truth, face = _unit(split, idx)
        known = one_sided_mask(face, cfg.margin)
        partial = np.where(known[..., None], truth, 0.5).astype(np.float32)
        maps = to_network(torch.from_numpy(partial).permute(0, 3, 1, 2))
        result = complete(
            model, maps, {"texture": torch.from_numpy(known[:, None].astype(np.float32))},
            layout_mask=torch.from_numpy(face[:, None].astype(np.float32)),
            algorithm=DEFAULT_ALGORITHM, params=default_params(DEFAULT_ALGORITHM,
            num_steps=cfg.steps), seed=cfg.seed * 1000 + b, seamless=cfg.seamless,
            callback=lambda _info: bar.update(1),
        )  # fmt: skip
        done = result.unit_maps().permute(0, 2, 3, 1).detach().numpy()
        for j, i in enumerate(idx):
            tex, true_tex = done[j, ..., t], truth[j, ..., t]
            results.append(SeamResult(
                split.ids[i],
                edge_step(tex, known[j], face[j], cfg.ring),
                edge_step(true_tex, known[j], face[j], cfg.ring),
                psnr_region(tex, true_tex, face[j] & ~known[j]),
            ))  # fmt: skip
            if len(examples) < 4:
                examples.append((partial[j, ..., t], tex, true_tex, known[j]))
    return results, examples


# ----------------------------------------------------------------------------- tables


@dataclass
class _Spreads:
    data: dict[str, np.ndarray] = field(default_factory=dict)  # split -> (6,) std
    prior: dict[str, np.ndarray] = field(default_factory=dict)  # algorithm -> (6,) std
    means: dict[str, np.ndarray] = field(default_factory=dict)  # name -> (N, 6) means


def _verdict(ok: bool) -> str:
    return "pass" if ok else "fail"


def _spread_tables(s: _Spreads, cfg: PriorChecksConfig) -> list[Table]:
    tables = []
    lo, hi = SPREAD_RANGE
    header = ["samples", "n", "R", "G", "B", "mean", "ratio to train", "ratio to test",
              f"within 20% of train ({lo}-{hi})"]  # fmt: skip
    for k, name in enumerate(SPREAD_MAPS):
        c = slice(3 * k, 3 * k + 3)
        label = "texture T" if name == "texture" else "diffuse albedo Ad"
        t = Table(f"Spread of the face's mean {label} colour (std over samples, model space)",
                  header)  # fmt: skip
        ref = {split: float(v[c].mean()) for split, v in s.data.items()}
        for split, v in s.data.items():
            t.add(
                f"data: {split} split",
                len(s.means[split]),
                *v[c],
                float(v[c].mean()),
                float(v[c].mean()) / ref["train"],
                float(v[c].mean()) / ref["test"],
                "",
            )
        for alg, v in s.prior.items():
            ratio = float(v[c].mean()) / ref["train"]
            t.add(
                f"prior: {alg}",
                len(s.means[alg]),
                *v[c],
                float(v[c].mean()),
                ratio,
                float(v[c].mean()) / ref["test"],
                _verdict(lo <= ratio <= hi),
            )
        per_channel = {alg: v[c] / s.data["train"][c] for alg, v in s.prior.items()}
        t.note = (
            "Per-channel ratio prior/train: "
            + "; ".join(
                f"{alg} " + ", ".join(f"{x:.2f}" for x in r) for alg, r in per_channel.items()
            )
            + f". Face region: the train split's face mask; {cfg.prior_samples} prior samples."
        )
        tables.append(t)
    return tables


def _seam_table(rows: list[SeamResult], cfg: PriorChecksConfig, algorithm: str) -> Table:
    comp = float(np.nanmean([r.step_completion for r in rows]))
    truth = float(np.nanmean([r.step_truth for r in rows]))
    per_sample = [r.step_completion / r.step_truth for r in rows if r.step_truth > 0]
    ratio = comp / truth
    t = Table(
        f"Seam across the known-mask edge ({len(rows)} test samples, {algorithm})",
        ["measure", "value"],
    )
    t.add(f"step of the completion (ring {cfg.ring})", comp)
    t.add("step of the truth, same places", truth)
    t.add("ratio completion / truth", ratio)
    t.add("median per-sample ratio", float(np.median(per_sample)) if per_sample else np.nan)
    t.add(f"at most {SEAM_LIMIT}", _verdict(ratio <= SEAM_LIMIT))
    t.add("hidden-texture PSNR (dB)", float(np.nanmean([r.psnr_hidden for r in rows])))
    t.note = (
        f"Observed: face texels with u < 0.5 + {cfg.margin}; step: per row, |mean of {cfg.ring} "
        f"observed texels - mean of {cfg.ring} hidden texels| next to the edge, model space "
        "(sRGB-encoded T), averaged over channels, edges and samples."
    )
    return t


def _figure(path: Path, s: _Spreads, examples: list) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = max(2, len(examples))
    fig, axes = plt.subplots(4, cols, figsize=(2.4 * cols, 9.6), squeeze=False)
    for k, name in enumerate(("T", "Ad")):
        ax = axes[0][k]
        for label, means in s.means.items():
            ax.hist(means[:, 3 * k : 3 * k + 3].mean(1), bins=24, density=True,
                    histtype="step", label=label)  # fmt: skip
        ax.set_title(f"face-mean {name} (channel mean)", fontsize=8)
        ax.tick_params(labelsize=6)
    axes[0][0].legend(fontsize=6)
    for ax in axes[0][2:]:
        ax.axis("off")
    for j in range(cols):
        for i, ax in enumerate(axes[1:, j]):
            ax.axis("off")
            if j >= len(examples):
                continue
            partial, tex, truth, known = examples[j]
            ax.imshow(np.clip([partial, tex, truth][i], 0, 1))
            ax.contour(known.astype(float), levels=[0.5], colors="c", linewidths=0.5)
            ax.set_title(["observed", "completed", "truth"][i], fontsize=7)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png")
    plt.close(fig)


def run(cfg: PriorChecksConfig) -> Path:
    """Both checks; writes the tables, config, per-sample figures and the figure to cfg.out."""
    from tqdm import tqdm

    from relightify.complete import DEFAULT_ALGORITHM, default_params
    from relightify.data import manifest_sha256

    problem = output_folder_problem(cfg.out)
    if problem:
        raise ValueError(problem)
    for name in ("prior_samples", "batch", "ring"):
        if getattr(cfg, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be at least 1, got "
                             f"{getattr(cfg, name)}")  # fmt: skip
    model, splits = _load(cfg)
    layout = _layout_mask(splits["train"], model.res)
    n_test = len(splits["test"]) if cfg.n <= 0 else min(cfg.n, len(splits["test"]))
    steps = sum(
        default_params(a, num_steps=cfg.steps).model_calls(model.schedule)
        for a in cfg.prior_algorithms
    ) * -(-cfg.prior_samples // cfg.batch)
    steps += default_params(DEFAULT_ALGORITHM, num_steps=cfg.steps).model_calls(model.schedule) * -(
        -n_test // cfg.batch
    )
    bar = tqdm(total=steps, desc="prior_checks", unit="step", disable=not cfg.progress,
               dynamic_ncols=True)  # fmt: skip
    s = _Spreads()
    for split in ("train", "test"):
        s.means[split] = _split_means(splits[split], layout, cfg.batch)
        s.data[split] = spread(s.means[split])
    for alg in cfg.prior_algorithms:
        s.means[alg] = _prior_means(model, alg, cfg, layout, bar)
        s.prior[alg] = spread(s.means[alg])
    rows, examples = _seam(model, splits["test"], cfg, bar)
    bar.close()

    cfg.out.mkdir(parents=True, exist_ok=True)
    from relightify.model import DEFAULT_CHECKPOINT

    checkpoint = Path(cfg.checkpoint) if cfg.checkpoint else _repo_relative(DEFAULT_CHECKPOINT)
    preamble = (
        f"Checkpoint `{checkpoint}` on "
        f"`{cfg.data}` (manifest sha256 {manifest_sha256(cfg.data)[:16]}), seed {cfg.seed}.\n"
    )
    tables = [*_spread_tables(s, cfg), _seam_table(rows, cfg, DEFAULT_ALGORITHM)]
    write_tables(cfg.out, tables, preamble)
    with atomic_path(cfg.out / "per_sample.csv") as tmp, open(tmp, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(list(SeamResult.__dataclass_fields__))
        for r in rows:
            writer.writerow([r.sample, *(f"{v:.6g}" for v in asdict(r).values() if
                                         isinstance(v, float))])  # fmt: skip
    write_config(cfg.out / "config.json", cfg, manifest_sha256=manifest_sha256(cfg.data),
                 seam_algorithm=DEFAULT_ALGORITHM)  # fmt: skip
    if cfg.figure:
        _figure(cfg.out / "prior_checks.png", s, examples)
    return cfg.out


def main(argv: list[str] | None = None) -> int:
    from relightify.data import DataError
    from uvmaps.cli import cli_main

    def run_and_show(cfg: PriorChecksConfig) -> Path:
        out = run(cfg)
        print((out / "table.md").read_text())
        return out

    return cli_main("evaluation.prior_checks", PriorChecksConfig, run_and_show,
                    lambda _cfg, out: f"wrote {out}/", (ValueError, OSError, DataError), argv,
                    __doc__.splitlines()[0])  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
