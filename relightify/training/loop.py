"""The training loop both stages share: resume, learning-rate schedule, logging, progress,
checkpoints.

A stage (``autoencoders.AutoencoderStage``, ``diffusion.DiffusionStage``) provides the
networks and one training step; the loop owns everything around it. Every ``checkpoint_every``
steps (and at the end) the main process writes the stage's model file with its validation
figures, then ``log.csv``, ``loss.png``, ``val.csv`` and ``train_state.safetensors`` (what a
restart continues from); a stage that names a ``best_metric`` also keeps the model of its
lowest value so far (``model_best.safetensors`` for the diffusion stage), and a stage with a
``keep_best`` method keeps best models of its own (the autoencoder stage's best weights per
map, ``--keep-best-autoencoders``); either way the best values and their steps are remembered
in the train state. A run killed at any moment and started again with the same command
continues from its last checkpoint and ends with the same weights as a run never interrupted:
every random draw of step s is seeded by (seed, s) (the mirror augmentation's flags too,
``mirror_flags``), the data order by (seed, epoch), and the learning rate is a function of s.
"""

from __future__ import annotations

import dataclasses
import json
import math
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Protocol

import numpy as np
import torch
from tqdm import tqdm

from relightify.presets import PresetName
from relightify.training.logs import CsvLog, plot_losses
from relightify.training.runtime import Runtime
from relightify.training.state import TrainState, load_train_state, save_train_state
from uvmaps.image_io import atomic_path

__all__ = [
    "ConfigMismatchError",
    "Stage",
    "TrainCommon",
    "batch_indices",
    "best_file",
    "improves",
    "lr_factor",
    "mirror_flags",
    "run_loop",
    "step_generator",
]

STATE_FILE = "train_state.safetensors"
# Settings that may differ when a run is resumed: they change its speed, not its weights
# (stats_batch moves the val figures in about the sixth digit, as a summation order does).
RUN_ONLY_FIELDS = ("progress", "threads", "stats_batch")
# Settings left out of config.json and of every checkpoint's metadata while at their default
# (given here): the shipped checkpoints' run folders (checkpoints/compact_60min, compact_long)
# do not name them, so that their recorded commands rebuild the same bytes and resume there.
OMIT_AT_DEFAULT: dict[str, object] = {
    "mirror_augment": 0.0,
    "keep_best_autoencoders": False,
    "loss_weighting": "eps",
}
MIRROR_STREAM = 4


@dataclass
class TrainCommon:
    """Settings both stages share; None means the preset's value."""

    data: Path = Path("data/default")
    """Dataset folder written by ``datagen.render_uv`` (reads ``manifest.json``, ``packed/``)."""
    preset: PresetName = "compact"
    """Model sizes and training defaults (``relightify.presets``)."""
    steps: int | None = None
    """Optimizer steps."""
    batch_size: int | None = None
    """Global batch, split evenly over the data-parallel processes."""
    lr: float | None = None
    """Peak AdamW learning rate (linear warm-up, then cosine decay to lr * lr_min_ratio)."""
    warmup_steps: int | None = None
    """Steps of the linear learning-rate warm-up."""
    lr_min_ratio: float = 0.1
    """The learning rate at the end of the cosine decay, over the peak."""
    weight_decay: float = 0.0
    """AdamW decoupled weight decay."""
    grad_clip: float = 1.0
    """Clip each network's gradient to this global L2 norm."""
    ema_decay: float = 0.999
    """Cap of the EMA decay (diffusers EMAModel with warm-up: 1 - (1 + step) ** -ema_power)."""
    ema_power: float = 0.75
    """Power of the EMA decay's warm-up."""
    checkpoint_every: int | None = None
    """Steps between checkpoints (a restart loses at most this many)."""
    log_every: int = 10
    """Steps per row of log.csv (the mean of those steps' losses)."""
    seed: int = 0
    device: str = "auto"
    """auto (CUDA when available, else CPU), cpu or cuda; checked before any work."""
    precision: Literal["auto", "fp32", "bf16"] = "auto"
    """bf16 autocast on CUDA by default, fp32 on CPU."""
    threads: int | None = None
    """torch CPU threads per process, >= 1 (default: torch's, or cores / processes under
    torchrun)."""
    progress: bool = True
    """Show a progress bar (loss, iterations per second)."""
    mirror_augment: float = 0.0
    """Probability per training sample of a left-right mirror of its maps (columns reversed,
    normals' x negated, face mask flipped: ``relightify.data.mirror_maps``), drawn from (seed,
    step); never on validation. The diffusion stage encodes the mirrored training split once
    too. 0 turns it off."""


class ConfigMismatchError(ValueError):
    """A run folder made with other settings than the command resuming it."""


class Stage(Protocol):
    name: str
    state: TrainState
    base_lrs: dict[str, float]
    """Peak learning rate of each optimizer in ``state.optimizers``."""
    loss_columns: list[str]
    model_file: str
    """The model checkpoint written in the run folder at every checkpoint."""
    best_metric: str | None
    """A validation figure (lower is better): the model of its lowest value so far is kept
    as ``best_file(model_file)``; None keeps none."""

    def train_step(self, step: int) -> dict[str, float]:
        """One optimizer step; this process's mean losses."""
        ...

    def checkpoint(self, step: int, meta: dict) -> dict[str, float]:
        """Write the model file (main process only); returns its validation figures."""
        ...


def best_file(model_file: str) -> str:
    """``model.safetensors`` -> ``model_best.safetensors``."""
    stem, _, suffix = model_file.partition(".")
    return f"{stem}_best.{suffix}"


def config_dict(cfg) -> dict:
    """The resolved config as JSON values, without the ``OMIT_AT_DEFAULT`` settings that are
    at their default."""
    d = dataclasses.asdict(cfg)
    d = {k: v for k, v in d.items() if not (k in OMIT_AT_DEFAULT and v == OMIT_AT_DEFAULT[k])}
    return json.loads(json.dumps(d, default=str))


def lr_factor(step: int, total: int, warmup: int, min_ratio: float) -> float:
    """Linear warm-up over ``warmup`` steps, then cosine decay from 1 to ``min_ratio``."""
    warm = min(1.0, (step + 1) / max(1, warmup))
    progress = min(1.0, max(0.0, (step - warmup) / max(1, total - warmup)))
    return warm * (min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * progress)))


def batch_indices(seed: int, step: int, n: int, batch: int) -> np.ndarray:
    """The global batch of ``step``: epoch e = step // (n // batch) walks a permutation of the
    n samples drawn from (seed, e), dropping the remainder."""
    per_epoch = n // batch
    if per_epoch < 1:
        raise ValueError(f"batch size {batch} is larger than the {n} training samples")
    epoch, k = divmod(step, per_epoch)
    perm = np.random.default_rng([seed, 0x5EED, epoch]).permutation(n)
    return perm[k * batch : (k + 1) * batch]


def step_generator(seed: int, stream: int, step: int) -> torch.Generator:
    """A CPU generator for the random draws of one step (the same on every process)."""
    state = np.random.SeedSequence([seed, stream, step]).generate_state(2, np.uint64)
    return torch.Generator().manual_seed(int(state[0] >> np.uint64(1)))


def mirror_flags(seed: int, step: int, batch: int, p: float) -> torch.Tensor:
    """(batch,) bool: which samples of ``step``'s global batch are mirrored, each with
    probability ``p`` (all for p = 1, none for p = 0), from (seed, step)."""
    if p <= 0.0:
        return torch.zeros(batch, dtype=torch.bool)
    return torch.rand(batch, generator=step_generator(seed, MIRROR_STREAM, step)) < p


def improves(record: dict, value: float, step: int, higher_is_better: bool = False) -> bool:
    """Whether ``value`` beats the best so far, ``record`` (``{"value", "step"}``, empty for
    none yet); if so ``record`` becomes (value, step). The comparison is strict: the earliest
    of equal values is kept."""
    if "value" in record and math.isfinite(record["value"]):
        better = value > record["value"] if higher_is_better else value < record["value"]
    else:
        better = math.isfinite(value)
    if better:
        record.update(value=float(value), step=int(step))
    return better


def _check_resume(out: Path, resolved: dict) -> None:
    path = out / "config.json"
    if not path.is_file():
        return
    old = json.loads(path.read_text())
    diff = sorted(
        k for k in set(old) | set(resolved)
        if k not in RUN_ONLY_FIELDS and old.get(k) != resolved.get(k)
    )  # fmt: skip
    if diff:
        raise ConfigMismatchError(
            f"{path}: the run in {out} was made with other settings ({', '.join(diff)}); use "
            "the same settings to resume it, or another --out"
        )


def run_loop(stage: Stage, cfg, rt: Runtime, out: Path, total: int, every: int) -> dict:
    """Train ``stage`` for ``total`` steps in ``out``, resuming from its train state."""
    resolved = config_dict(cfg)
    _check_resume(out, resolved)
    rt.barrier()
    if rt.is_main:
        out.mkdir(parents=True, exist_ok=True)
        with atomic_path(out / "config.json") as tmp:
            tmp.write_text(json.dumps(resolved, indent=1, sort_keys=True))
    start, train_s, wall_s = 0, 0.0, 0.0
    best = {"value": math.inf, "step": 0}
    if (out / STATE_FILE).is_file():
        meta = load_train_state(out / STATE_FILE, stage.state)
        start, train_s, wall_s = meta["step"], meta["train_seconds"], meta["wall_seconds"]
        best = dict(meta.get("best", best))
    log = CsvLog(out / "log.csv", keep_until_step=start)
    val_log = CsvLog(out / "val.csv", keep_until_step=start)
    bar = tqdm(total=total, initial=start, desc=stage.name, unit="it", dynamic_ncols=True,
               disable=not (rt.is_main and cfg.progress))  # fmt: skip
    window: list[dict[str, float]] = []
    t_wall = time.perf_counter()
    for step in range(start, total):
        factor = lr_factor(step, total, cfg.warmup_steps, cfg.lr_min_ratio)
        for name, opt in stage.state.optimizers.items():
            for group in opt.param_groups:
                group["lr"] = stage.base_lrs[name] * factor
        t0 = time.perf_counter()
        losses = stage.train_step(step)
        train_s += time.perf_counter() - t0
        keys = sorted(losses)
        values = rt.mean(torch.tensor([losses[k] for k in keys], dtype=torch.float64))
        window.append(dict(zip(keys, values.tolist(), strict=True)))
        bar.update(1)
        bar.set_postfix(loss=f"{window[-1]['loss']:.4g}", refresh=False)
        done = step + 1
        if done % cfg.log_every == 0 or done == total:
            names = sorted({k for w in window for k in w})  # D's losses start at disc_start
            mean = {k: float(np.mean([w[k] for w in window if k in w])) for k in names}
            log.append({"step": done, "lr": stage.base_lrs[next(iter(stage.base_lrs))] * factor,
                        "train_seconds": train_s, **mean})  # fmt: skip
            window = []
        if done % every == 0 or done == total:
            wall = wall_s + time.perf_counter() - t_wall
            if rt.is_main:
                _checkpoint(stage, out, done, resolved, train_s, wall, log, val_log, best)
            rt.barrier()
    bar.close()
    wall_s += time.perf_counter() - t_wall
    return {"steps": total, "resumed_from": start, "train_seconds": train_s,
            "wall_seconds": wall_s}  # fmt: skip


def _checkpoint(stage, out, step, resolved, train_s, wall_s, log, val_log, best) -> None:
    """Model file (and its copy as the best so far), then logs, then the train state: whatever
    a kill interrupts, the state a restart finds is never newer than the logs it truncates
    back to, nor than the best model it remembers."""
    meta = {"config": resolved, "step": step, "train_seconds": train_s, "wall_seconds": wall_s}
    val = stage.checkpoint(step, meta)
    if stage.best_metric is not None and improves(best, val[stage.best_metric], step):
        model = out / stage.model_file
        with atomic_path(out / best_file(stage.model_file)) as tmp:
            shutil.copyfile(model, tmp)
    keep_best = getattr(stage, "keep_best", None)
    if keep_best is not None:  # writes its best models (atomically) and records them in best
        keep_best(step, meta, val, best)
    meta["best"] = dict(best)
    val_log.append({"step": step, **val})
    val_log.write()
    log.write()
    plot_losses(log.rows, stage.loss_columns, out / "loss.png", f"{stage.name} ({out.name})")
    save_train_state(out / STATE_FILE, stage.state, step, meta)
