"""Stage 2: the latent diffusion UNet on the four autoencoders' concatenated latents.

The training split is encoded once with the autoencoders' EMA weights (posterior means, each
map's latents times its scale factor, 1 / std over the training split, from the autoencoders'
checkpoint); the training and val latents are read instead from the autoencoder stage's latents
file when it holds exactly these weights' latents (``relightify.training.latent_cache``; the
model's metadata says which, ``latents_from``). Each step then follows DDPM's Algorithm 1
(Ho et al. 2020) with LDM's schedule:
t ~ U{0, ..., T - 1}, eps ~ N(0, I), z_t = sqrt(alpha_bar_t) z_0 + sqrt(1 - alpha_bar_t) eps
(``NoiseSchedule.q_sample``), loss = mean (eps - eps_theta(z_t, t))^2, with eps_theta formed
from the UNet's output as ``unet_output`` says (``relightify.model.eps_from_output``; the
default "eps_skip" adds the linear guess sqrt(1 - alpha_bar_t) z_t). With ``loss_weighting``
"v" each sample's eps MSE is divided by alpha_bar_t, which makes it the MSE of the velocity
v = sqrt(alpha_bar_t) eps - sqrt(1 - alpha_bar_t) z_0 implied by eps_theta (Salimans & Ho 2022,
"Progressive Distillation", Sec. 4 and App. D: v - v_theta = (eps - eps_theta) /
sqrt(alpha_bar_t)), so the noisiest levels, where an eps error says little about z_0, weigh
as much as the rest. t and eps of step s are drawn from (seed, s) for the whole global batch,
so that any split over processes sees the same draws. The validation loss is the eps MSE
(with "v", also the v MSE) on the val split's latents with draws fixed once (``val_draws`` per
sample), so that checkpoints compare on equal terms. With ``mirror_augment`` the mirrored
training split (``relightify.data.mirror_maps``) is encoded once too, and each training
sample's z_0 is its mirror's latents with that probability
(``relightify.training.loop.mirror_flags``); validation is never mirrored.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import torch
import torch.nn.functional as F

from relightify.checkpoint import CheckpointError, file_sha256, read_checkpoint
from relightify.data import PackedSplit, dataset_mismatch
from relightify.model import (
    AUTOENCODERS_FORMAT,
    MODEL_FORMAT,
    Autoencoders,
    LatentModel,
    eps_from_output,
)
from relightify.networks import build_unet, unet_kwargs
from relightify.presets import Preset, get_preset
from relightify.schedule import NoiseSchedule, linear_schedule
from relightify.training.latent_cache import (
    autoencoder_hashes,
    encoding_context,
    latents_file,
    load_latents,
    scaled_latents,
)
from relightify.training.loop import TrainCommon, batch_indices, mirror_flags, step_generator
from relightify.training.runtime import Runtime
from relightify.training.state import TrainState

__all__ = [
    "DiffusionStage",
    "DiffusionTrainConfig",
    "diffusion_loss",
    "encode_split",
    "latent_stats_difference",
    "level_weights",
    "load_autoencoders",
    "predict_eps",
]

_NOISE_STREAM, _VAL_STREAM = 2, 3


@dataclass
class DiffusionTrainConfig(TrainCommon):
    """``python -m relightify.train diffusion``: train the latent UNet."""

    autoencoders: Path | None = None
    """The autoencoders' run folder (or its autoencoders.safetensors), or a whole model's
    model.safetensors whose autoencoders are taken (e.g. a shipped checkpoint's, to train
    another UNet on them); required unless --init-from gives them."""
    out: Path = Path("out/diffusion")
    """Run folder (config.json, model.safetensors, train_state.safetensors, logs)."""
    betas: tuple[float, float] = (0.9, 0.999)
    """AdamW betas."""
    unet_output: Literal["eps", "eps_skip"] = "eps_skip"
    """What the UNet's output F means (``relightify.model.eps_from_output``): eps itself, or
    the residual of eps_theta = sqrt(1 - alpha_bar) z_t + sqrt(alpha_bar) F. The loss is the
    eps MSE either way, its levels weighted as --loss-weighting says."""
    loss_weighting: Literal["eps", "v"] = "eps"
    """How the levels are weighted in the loss (``level_weights``): "eps", DDPM's simple loss
    (every level alike); "v", each sample's eps MSE over alpha_bar_t, the MSE of the implied
    v = sqrt(alpha_bar) eps - sqrt(1 - alpha_bar) z_0 (Salimans & Ho 2022). Validation reports
    the eps MSE either way, and with "v" also the val v MSE (``val_loss_v``), which then
    chooses the best model."""
    val_draws: int = 8
    """(t, eps) draws per val sample for the validation loss."""
    stats_batch: int = 16
    """Batch size of encoding and validation (no effect on training: the latents are
    bit-identical at any batch size on the CPU; 16 is faster than 32 on 2 CPU cores,
    ``benchmarks/bench_stats_batch.py``)."""
    init_from: Path | None = None
    """Fine-tune a whole model (its ``model.safetensors``): the UNet starts from its weights,
    and its autoencoders and latent scale factors are used (so --autoencoders is not given).
    --data may be another dataset than the model's (e.g. more lighting); the model's file and
    dataset hashes are recorded under ``init_from`` in the metadata."""


def load_autoencoders(path: Path) -> tuple[Autoencoders, dict, str]:
    """(autoencoders, their metadata as the autoencoder stage wrote it, the sha256 of their
    ``autoencoders.safetensors``) of that file, or of a ``model.safetensors``: a model records
    its autoencoders' validation figures, latent statistics, config and file hash, and its
    dataset is theirs (the diffusion stage refuses any other) unless it was fine-tuned with
    --init-from, which is refused here: its UNet's dataset need not be its autoencoders'."""
    tensors, m = read_checkpoint(path, (AUTOENCODERS_FORMAT, MODEL_FORMAT))
    autoencoders = Autoencoders.from_tensors(tensors, m, path).eval().requires_grad_(False)
    if m["format"] == AUTOENCODERS_FORMAT:
        return autoencoders, m, file_sha256(path)
    if m.get("init_from"):
        raise CheckpointError(
            f"{path}: a fine-tuned model (--init-from), whose autoencoders were trained on "
            "another dataset than its UNet; give --autoencoders the model it was fine-tuned from"
        )
    meta, sha256 = _autoencoders_record(m)
    meta.update({k: m[k] for k in ("dataset_sha256", "manifest_sha256") if k in m})
    return autoencoders, meta, sha256


def _autoencoders_record(model_meta: dict) -> tuple[dict, str]:
    """What a model's metadata keeps of its autoencoders, as the autoencoder stage's metadata
    names it (validation figures, latent statistics, config), and their file's sha256."""
    meta = {"val": model_meta.get("autoencoders_val", {}),
            "latent_stats": model_meta.get("autoencoders_latent_stats", {}),
            "config": model_meta.get("autoencoders_config", {})}  # fmt: skip
    return meta, model_meta.get("autoencoders_sha256", "")


LATENT_STATS_TOLERANCE = 1e-6
"""Largest difference, in units of each map's latent std, between the per-map latent mean and
std that an autoencoders checkpoint recorded over its training split and those of the split
at hand, for the two to count as the same training data (float rounding: about 1e-8; one
changed sample of 2,560 moves a figure by about 1e-4, ``checkpoints/compact_60min``)."""


def _judged_by_latents(meta: dict) -> bool:
    """Whether an autoencoders' metadata has no dataset content hash (as the shipped
    checkpoints' has none: ``dataset_mismatch`` then compares manifest bytes, which a rebuild at
    another commit changes) and records latent statistics, so that its dataset can be
    recognised by them."""
    return not meta.get("dataset_sha256") and bool(meta.get("latent_stats"))


def latent_stats_difference(
    autoencoders: Autoencoders, z_scaled: torch.Tensor, recorded: dict[str, dict]
) -> float:
    """The worst |difference| over the maps between the recorded mean and std of the unscaled
    latents (``autoencoders.latent_statistics``) and those of ``z_scaled`` (N, 12, h, w, this
    split's scaled latents), each divided by the recorded std."""
    worst = 0.0
    for name, (a, b) in autoencoders.latent_channels.items():
        rec = recorded.get(name)
        if not rec or not rec.get("std"):
            return math.inf
        z = z_scaled[:, a:b].double().cpu() / autoencoders.scale_factors[name]
        for value, key in ((float(z.mean()), "mean"), (float(z.std()), "std")):
            worst = max(worst, abs(value - rec[key]) / rec["std"])
    return worst


@torch.no_grad()
def encode_split(
    autoencoders: Autoencoders, split: PackedSplit, batch: int, device, mirror: bool = False
):
    """Scaled latents of a whole split: (N, 12, h, w) float32 on ``device`` (of its mirrored
    maps when ``mirror``)."""
    out = []
    for start in range(0, len(split), batch):
        idx = range(start, min(start + batch, len(split)))
        maps, _ = split.batch(idx, mirror=[True] * len(idx) if mirror else None)
        out.append(autoencoders.encode(maps.to(device)))
    return torch.cat(out)


def predict_eps(unet, schedule: NoiseSchedule, z_t, t, unet_output: str) -> torch.Tensor:
    """eps_theta (B, 12, h, w) float32 of z_t (B, 12, h, w) at levels t (B,) long."""
    out = unet(z_t, t).sample.float()
    return eps_from_output(out, z_t.float(), t, schedule, unet_output)


def level_weights(schedule: NoiseSchedule, t: torch.Tensor, kind: str) -> torch.Tensor:
    """(B,) float32 weights of the per-sample eps MSE at levels t (B,) long: ones for "eps",
    1 / alpha_bar_t for "v" (the eps MSE so weighted is the MSE of v)."""
    if kind == "eps":
        return torch.ones(t.shape, dtype=torch.float32, device=t.device)
    if kind != "v":
        raise ValueError(f"unknown loss weighting {kind!r}; expected 'eps' or 'v'")
    return 1.0 / schedule.alpha_bar(t, torch.empty(t.shape, device=t.device))


def diffusion_loss(
    unet, schedule: NoiseSchedule, z0: torch.Tensor, t: torch.Tensor, eps: torch.Tensor,
    unet_output: str, weighting: str = "eps",
) -> torch.Tensor:  # fmt: skip
    """DDPM's simple loss: z0, eps (B, 12, h, w), t (B,) long -> mean squared error of the
    predicted noise (per-sample means averaged over the batch), each sample's weighted by
    ``level_weights`` (``weighting`` "v": the MSE of v)."""
    z_t = schedule.q_sample(z0, t, eps)
    eps_theta = predict_eps(unet, schedule, z_t, t, unet_output)
    if weighting == "eps":  # the shipped checkpoints' loss, bit for bit
        return F.mse_loss(eps_theta, eps)
    per_sample = ((eps_theta - eps) ** 2).flatten(1).mean(1)
    return (per_sample * level_weights(schedule, t, weighting)).mean()


def _draws(gen: torch.Generator, batch: int, shape, num_steps: int):
    t = torch.randint(0, num_steps, (batch,), generator=gen)
    return t, torch.randn((batch, *shape), generator=gen)


class DiffusionStage:
    """Stage 2 for ``run_loop``: the UNet on the latents of ``cfg.autoencoders`` (trained on
    the same dataset) or fine-tuned from ``cfg.init_from``'s model; every checkpoint records
    the dataset's identity ``dataset`` (``relightify.data.dataset_meta``)."""

    name = "diffusion"

    def __init__(self, cfg: DiffusionTrainConfig, rt: Runtime, dataset: dict[str, str]) -> None:
        self.cfg, self.rt, self.dataset_meta = cfg, rt, dataset
        preset = get_preset(cfg.preset)
        init, ae_path, problem = self._take_autoencoders()
        self.autoencoders.to(rt.device)
        if self.autoencoders.res != preset.res:
            raise CheckpointError(
                f"{ae_path}: autoencoders for {self.autoencoders.res} px maps, preset "
                f"{cfg.preset!r} uses {preset.res} px"
            )
        self.schedule_spec = {"num_steps": preset.schedule.num_steps,
                              "beta_start": preset.schedule.beta_start,
                              "beta_end": preset.schedule.beta_end}  # fmt: skip
        self.schedule = linear_schedule(**self.schedule_spec)
        train_split = PackedSplit(cfg.data, "train", preset.res)
        val_split = PackedSplit(cfg.data, "val", preset.res)
        self._take_latents(train_split, val_split, None if init is not None else ae_path)
        self.dataset_identity: str | None = None
        if problem is not None:
            self._recognise_dataset(ae_path, problem)
        self.z_train_mirror = None
        if cfg.mirror_augment > 0:
            self.z_train_mirror = encode_split(self.autoencoders, train_split, cfg.stats_batch,
                                               rt.device, mirror=True)  # fmt: skip
        self._build_unet(preset, init)
        self.loss_columns = ["loss"]
        self.model_file = "model.safetensors"
        self.best_metric = "val_loss" if cfg.loss_weighting == "eps" else "val_loss_v"

    def _take_autoencoders(self) -> tuple[LatentModel | None, Path, str | None]:
        """Load the run's autoencoders (``self.autoencoders``, ``ae_meta``, ``ae_sha256``,
        ``init_meta``) from --init-from's model or from --autoencoders, refusing autoencoders
        of another dataset; returns (the model to fine-tune or None, the file they came from,
        the dataset mismatch left to ``_recognise_dataset`` or None)."""
        cfg = self.cfg
        self.init_meta = {}
        if cfg.init_from is not None:
            return self._load_init(cfg.init_from), cfg.init_from, None
        ae_path = cfg.autoencoders
        ae_path = ae_path / "autoencoders.safetensors" if ae_path.is_dir() else ae_path
        self.autoencoders, self.ae_meta, self.ae_sha256 = load_autoencoders(ae_path)
        problem = dataset_mismatch(self.ae_meta, self.dataset_meta)
        if problem is not None and not _judged_by_latents(self.ae_meta):
            raise CheckpointError(
                f"{ae_path}: trained on another dataset than {cfg.data} ({problem})"
            )
        return None, ae_path, problem

    def _take_latents(self, train_split: PackedSplit, val_split: PackedSplit,
                      ae_path: Path | None) -> None:  # fmt: skip
        """``z_train``, ``z_val``: the splits' scaled latents, from the latents file beside
        ``ae_path`` when it holds exactly what encoding would give (``latent_cache``; CPU
        only, None: never), else encoded here; ``latents_from`` says which."""
        b, device = self.cfg.stats_batch, self.rt.device
        cached = None
        if ae_path is not None and device.type == "cpu":
            counts = {"train": len(train_split), "val": len(val_split)}
            context = encoding_context(device, b, self.dataset_meta, counts)
            weights = autoencoder_hashes(self.autoencoders)
            cached = load_latents(latents_file(ae_path), weights, context)
        # "autoencoder stage": its latents file held these weights' latents (latent_cache)
        self.latents_from = "encoded" if cached is None else "autoencoder stage"
        if cached is not None:
            self.z_train = scaled_latents(self.autoencoders, cached["train"]).to(device)
            self.z_val = scaled_latents(self.autoencoders, cached["val"]).to(device)
        else:
            self.z_train = encode_split(self.autoencoders, train_split, b, device)
            self.z_val = encode_split(self.autoencoders, val_split, b, device)

    def _recognise_dataset(self, ae_path: Path, problem: str) -> None:
        """Autoencoders without a dataset content hash (the shipped checkpoints'): made from
        this dataset if its training split encodes to their recorded latent statistics, else
        refused."""
        worst = latent_stats_difference(self.autoencoders, self.z_train,
                                        self.ae_meta["latent_stats"])  # fmt: skip
        if not worst <= LATENT_STATS_TOLERANCE:
            raise CheckpointError(
                f"{ae_path}: trained on another dataset than {self.cfg.data} ({problem}; its "
                f"training split's latent statistics differ from the recorded ones by "
                f"{worst:.2e} of a std)"
            )
        self.dataset_identity = "latent statistics"

    def _build_unet(self, preset: Preset, init: LatentModel | None) -> None:
        """The UNet (from ``init``'s weights when fine-tuning), its optimizer and EMA."""
        cfg = self.cfg
        shape = self.autoencoders.latent_shape
        self.unet_arch = unet_kwargs(preset.unet, shape[0], shape[1])
        self.unet = build_unet(self.unet_arch, seed=cfg.seed)
        if init is not None:
            self._start_from(init, cfg.init_from)
        self.unet = self.unet.to(self.rt.device).train()
        self.wrapped = self.rt.wrap(self.unet)
        opt = torch.optim.AdamW(self.unet.parameters(), lr=cfg.lr, betas=cfg.betas,
                                weight_decay=cfg.weight_decay)  # fmt: skip
        from diffusers.training_utils import EMAModel

        ema = EMAModel(self.unet.parameters(), decay=cfg.ema_decay, use_ema_warmup=True,
                       power=cfg.ema_power)  # fmt: skip
        self.state = TrainState({"unet": self.unet}, {"unet": opt}, {"unet": ema})
        self.base_lrs = {"unet": cfg.lr}

    def _load_init(self, path: Path) -> LatentModel:
        """The model to fine-tune; its autoencoders (and their metadata) become this run's."""
        model = LatentModel.from_checkpoint(path)
        meta = model.meta
        self.autoencoders = model.autoencoders
        self.ae_meta, self.ae_sha256 = _autoencoders_record(meta)
        self.init_meta = {"init_from": {
            "sha256": file_sha256(path),
            "dataset_sha256": meta.get("dataset_sha256"),
            "manifest_sha256": meta.get("manifest_sha256"),
            "step": meta.get("step"),
        }}  # fmt: skip
        return model

    def _start_from(self, model: LatentModel, path: Path) -> None:
        """Copy ``model``'s UNet into this run's, after checking that they are alike."""
        if json.loads(json.dumps(model.unet_arch)) != json.loads(json.dumps(self.unet_arch)):
            raise CheckpointError(
                f"--init-from {path}: its UNet ({model.unet_arch}) is not the preset "
                f"{self.cfg.preset!r}'s ({self.unet_arch})"
            )
        if model.schedule_spec != self.schedule_spec or model.unet_output != self.cfg.unet_output:
            raise CheckpointError(
                f"--init-from {path}: its schedule {model.schedule_spec} and UNet output "
                f"{model.unet_output!r} differ from this run's {self.schedule_spec} and "
                f"{self.cfg.unet_output!r}"
            )
        self.unet.load_state_dict(model.unet.state_dict())

    def train_step(self, step: int) -> dict[str, float]:
        cfg, rt = self.cfg, self.rt
        idx = batch_indices(cfg.seed, step, len(self.z_train), cfg.batch_size)
        part = rt.local_slice(cfg.batch_size)
        gen = step_generator(cfg.seed, _NOISE_STREAM, step)
        t, eps = _draws(gen, cfg.batch_size, self.z_train.shape[1:], self.schedule.num_steps)
        rows = torch.as_tensor(idx[part], device=rt.device)
        z0 = self.z_train[rows]
        if self.z_train_mirror is not None:
            flip = mirror_flags(cfg.seed, step, cfg.batch_size, cfg.mirror_augment)[part]
            z0 = torch.where(flip.to(rt.device).view(-1, 1, 1, 1), self.z_train_mirror[rows], z0)
        with rt.autocast():
            loss = diffusion_loss(self.wrapped, self.schedule, z0, t[part].to(rt.device),
                                  eps[part].to(rt.device), cfg.unet_output,
                                  cfg.loss_weighting)  # fmt: skip
        opt = self.state.optimizers["unet"]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(self.unet.parameters(), cfg.grad_clip)
        opt.step()
        self.state.emas["unet"].step(self.unet.parameters())
        return {"loss": float(loss.detach())}

    @torch.no_grad()
    def validation_loss(self, unet) -> dict[str, float]:
        """Mean val eps MSE, overall and by quarter of the schedule (t in [0, T/4), ...); with
        a loss weighting other than "eps", also the mean val loss so weighted
        (``val_loss_v``)."""
        gen = step_generator(self.cfg.seed, _VAL_STREAM, 0)
        n, b, num_steps = len(self.z_val), self.cfg.stats_batch, self.schedule.num_steps
        per_t: list[torch.Tensor] = []
        ts: list[torch.Tensor] = []
        for _ in range(self.cfg.val_draws):
            t, eps = _draws(gen, n, self.z_val.shape[1:], num_steps)
            for s in range(0, n, b):
                tt, ee = t[s : s + b].to(self.rt.device), eps[s : s + b].to(self.rt.device)
                z_t = self.schedule.q_sample(self.z_val[s : s + b], tt, ee)
                err = (predict_eps(unet, self.schedule, z_t, tt, self.cfg.unet_output) - ee) ** 2
                per_t.append(err.flatten(1).mean(1).cpu())
            ts.append(t)
        err, t = torch.cat(per_t), torch.cat(ts)
        out = {"val_loss": float(err.mean())}
        if self.cfg.loss_weighting != "eps":
            w = level_weights(self.schedule, t, self.cfg.loss_weighting)
            out[f"val_loss_{self.cfg.loss_weighting}"] = float((err * w).mean())
        for q in range(4):
            sel = (t >= q * num_steps // 4) & (t < (q + 1) * num_steps // 4)
            out[f"val_loss_t{q}"] = float(err[sel].mean())
        return out

    def checkpoint(self, step: int, meta: dict) -> dict[str, float]:
        unet = copy.deepcopy(self.unet).eval()
        self.state.emas["unet"].copy_to(unet.parameters())
        val = self.validation_loss(unet)
        model = LatentModel(self.autoencoders, unet, self.unet_arch, self.schedule,
                            self.schedule_spec, unet_output=self.cfg.unet_output)  # fmt: skip
        model.save(
            self.cfg.out / self.model_file,
            {**meta, **self.dataset_meta, "weights": "ema",
             "preset": get_preset(self.cfg.preset).to_dict(), "val": val,
             "autoencoders_val": self.ae_meta.get("val", {}),
             "autoencoders_latent_stats": self.ae_meta.get("latent_stats", {}),
             "autoencoders_config": self.ae_meta.get("config", {}),
             "autoencoders_sha256": self.ae_sha256, "latents_from": self.latents_from,
             **({"dataset_identity": self.dataset_identity} if self.dataset_identity else {}),
             **self.init_meta},
        )  # fmt: skip
        return val
