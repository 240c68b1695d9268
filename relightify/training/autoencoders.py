"""Stage 1: the four KL-regularised autoencoders (texture 3, diffuse albedo 3, specular albedo
1, normals 3 channels; a 3-channel latent each).

Loss per map (LDM's ``LPIPSWithDiscriminator`` without LPIPS, which needs downloaded VGG
weights; SSIM is the structural term that works offline):

    rec  = mean |x - x~| + ssim_weight * mean (1 - SSIM(x, x~))          (x, x~ in [-1, 1])
    kl   = KL(q(z|x) || N(0, I)) summed over the latent, divided by the map's element count
    loss = rec + kl_weight * kl [+ disc_weight * (-mean D(x~)) once step >= disc_start]

Dividing both the L1 sum and the KL sum by the element count keeps ``kl_weight`` in LDM's
units (LDM sums both per image: kl_weight 1e-6 for kl-f8; here 1e-4, see below). The decoder sees z
= mu + sigma * eps with eps drawn per step from (seed, step). The texture alone is colour-augmented
(random per-channel gains, ``texture_gain_aug``): the val and test splits are lit by environment
maps no training sample uses, and without it the compact texture autoencoder returned the training
split's mean colour for every input (measured: docs/training.md).
The optional discriminator is a PatchGAN per map with the hinge loss (LDM ``hinge_d_loss``) and a
fixed weight instead of LDM's adaptive one. At each checkpoint the EMA
weights are validated on the val split (PSNR and SSIM per map over the face region, in [0, 1]) and
their latent statistics measured on the whole training split: mean and std of the posterior means,
and the scale factor 1 / std stored with them.

Best weights per map (``keep_best_autoencoders``, off by default): the four autoencoders peak at
different steps (docs/training.md), so with the flag the stage's
final ``autoencoders.safetensors`` (the file the diffusion stage reads) holds, for each map, the
EMA weights of its highest val PSNR over the run, with that step's latent statistics and val
figures; its metadata (``best_steps``) and ``autoencoders_best.json`` beside it say which step
each map's weights come from, and the current EMA weights go to
``autoencoders_last.safetensors`` at every checkpoint. The best values and steps are kept in the
train state (as the diffusion stage's ``model_best``), so the choice survives a kill and resume.
Mirror augmentation (``mirror_augment``, off by default): ``relightify.data.mirror_maps`` on the
training batches, per sample with that probability (``relightify.training.loop.mirror_flags``).

KL weight: LDM's 1e-6 and 1e-4 gave the same texture autoencoder on the compact preset
(measured: docs/training.md): at these weights the KL term is far
below the reconstruction terms either way. 1e-4 is the default, the larger of two equally good
values, as a bound on the latent scale; the latent std of every autoencoder is logged at each
checkpoint (``val.csv``) and divided out by its scale factor.
"""

from __future__ import annotations

import copy
import json
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from relightify.checkpoint import CheckpointError
from relightify.data import PackedSplit, to_unit
from relightify.image_metrics import masked_mean, psnr, ssim_map
from relightify.model import Autoencoders
from relightify.networks import PatchDiscriminator
from relightify.presets import get_preset
from relightify.training.latent_cache import (
    autoencoder_hashes,
    encoding_context,
    latents_file,
    read_latents,
    save_latents,
    weights_sha256,
)
from relightify.training.loop import (
    TrainCommon,
    batch_indices,
    improves,
    mirror_flags,
    step_generator,
)
from relightify.training.runtime import Runtime
from relightify.training.state import TrainState
from uvmaps.conventions import MAP_CHANNELS, MAP_NAMES
from uvmaps.image_io import atomic_path

__all__ = [
    "AutoencoderStage",
    "AutoencoderTrainConfig",
    "augment_texture",
    "autoencoder_losses",
    "latent_statistics",
    "validate_autoencoders",
]

_NOISE_STREAM = 1
FINAL_FILE, LAST_FILE, BEST_JSON = (
    "autoencoders.safetensors",
    "autoencoders_last.safetensors",
    "autoencoders_best.json",
)


@dataclass
class AutoencoderTrainConfig(TrainCommon):
    """``python -m relightify.train autoencoders``: train the four map autoencoders."""

    out: Path = Path("out/autoencoders")
    """Run folder (config.json, autoencoders.safetensors, train_state.safetensors, logs)."""
    kl_weight: float = 1e-4
    """KL weight in LDM's units (see the module docstring; LDM used 1e-6 for kl-f8)."""
    ssim_weight: float = 0.5
    """Weight of the structural term (1 - SSIM) beside the L1 term (weight 1)."""
    disc_start: int = -1
    """Step from which the patch discriminator trains (-1: no discriminator)."""
    disc_weight: float = 0.1
    """Weight of the generator's adversarial loss."""
    betas: tuple[float, float] = (0.9, 0.99)
    """AdamW betas (of the discriminator's optimizer too)."""
    texture_gain_aug: float = 0.5
    """Colour augmentation of T alone: each sample's channels are multiplied by gains
    exp(U(-a, a)) (in [0, 1] sRGB, then clipped), so that the texture autoencoder learns
    lighting colours beyond the training split's environment maps (the val and test splits
    are lit by other maps). 0 turns it off."""
    stats_batch: int = 16
    """Batch size of validation and latent statistics (no effect on training: the latents and
    their statistics are bit-identical at any batch size on the CPU, the val figures the same
    to about six digits; 16 is faster than 32 on 2 CPU cores,
    ``benchmarks/bench_stats_batch.py``)."""
    keep_best_autoencoders: bool = False
    """Write, as autoencoders.safetensors, each map's EMA weights of its best val PSNR over the
    run (steps in its metadata and autoencoders_best.json); the current EMA weights then go to
    autoencoders_last.safetensors. Off: autoencoders.safetensors holds the last EMA weights."""


def augment_texture(maps: torch.Tensor, gains: torch.Tensor) -> torch.Tensor:
    """maps (B, 10, H, W) in [-1, 1] with T (channels 0-2, sRGB) times gains (B, 3, 1, 1) in
    [0, 1] space, clipped: the lighting colours the texture autoencoder must represent."""
    t = (to_unit(maps[:, :3]) * gains).clamp(0.0, 1.0) * 2.0 - 1.0
    return torch.cat([t, maps[:, 3:]], 1)


class _Reconstruct(nn.Module):
    """x (B, c, H, W) and eps (B, 3, h, w) -> (x~, mu, logvar): one autoencoder's training
    forward pass with the reparameterised sample z = mu + sigma * eps (so that the noise of a
    sample does not depend on how a batch is split over processes)."""

    def __init__(self, ae: nn.Module) -> None:
        super().__init__()
        self.ae = ae

    def forward(self, x: torch.Tensor, eps: torch.Tensor):
        post = self.ae.encode(x).latent_dist
        z = post.mean + post.std * eps
        return self.ae.decode(z).sample, post.mean, post.logvar


def autoencoder_losses(
    x: torch.Tensor, recon: torch.Tensor, mu: torch.Tensor, logvar: torch.Tensor
) -> dict[str, torch.Tensor]:
    """Per-batch means: x, recon (B, c, H, W) in [-1, 1]; mu, logvar (B, 3, h, w). Returns
    ``l1``, ``ssim`` (1 - SSIM) and ``kl`` (nats per map element)."""
    recon = recon.float()
    l1 = (recon - x).abs().mean()
    dssim = (1.0 - ssim_map(to_unit(recon), to_unit(x))).mean()
    mu, logvar = mu.float(), logvar.float()
    kl = 0.5 * (mu**2 + logvar.exp() - 1.0 - logvar).flatten(1).sum(1) / x[0].numel()
    return {"l1": l1, "ssim": dssim, "kl": kl.mean()}


@torch.no_grad()
def validate_autoencoders(
    autoencoders: Autoencoders,
    split: PackedSplit,
    batch: int,
    device,
    latents: list[torch.Tensor] | None = None,
) -> dict[str, float]:
    """Per map, means over the split's samples of the face-region PSNR (dB) and SSIM of the
    posterior-mean reconstruction, in [0, 1], and of the L1 error in [-1, 1]. Appends each
    batch's unscaled posterior means (B, 12, h, w, on the CPU) to ``latents`` if given."""
    sums: dict[str, float] = {}
    for start in range(0, len(split), batch):
        maps, face = split.batch(range(start, min(start + batch, len(split))))
        maps, face = maps.to(device), face.to(device)
        z = autoencoders.encode(maps, scaled=False)
        if latents is not None:
            latents.append(z.cpu())
        recon = autoencoders.decode(z)
        for name, (a, b) in MAP_CHANNELS.items():
            x, y = to_unit(maps[:, a:b]), to_unit(recon[:, a:b])
            figures = {
                f"psnr_{name}": psnr(y, x, face),
                f"ssim_{name}": masked_mean(ssim_map(y, x), face),
                f"l1_{name}": masked_mean((recon[:, a:b] - maps[:, a:b]).abs(), face),
            }
            for k, v in figures.items():
                sums[k] = sums.get(k, 0.0) + float(v.sum())
    return {k: v / len(split) for k, v in sums.items()}


@torch.no_grad()
def latent_statistics(
    autoencoders: Autoencoders,
    split: PackedSplit,
    batch: int,
    device,
    latents: list[torch.Tensor] | None = None,
) -> dict[str, dict[str, float]]:
    """Per map: mean and std of the unscaled posterior means over the whole split (all
    latent channels and positions pooled), and the scale factor 1 / std. Appends each batch's
    posterior means (B, 12, h, w, float32 on the CPU) to ``latents`` if given."""
    zs: dict[str, list[torch.Tensor]] = {name: [] for name in MAP_NAMES}
    for start in range(0, len(split), batch):
        maps, _ = split.batch(range(start, min(start + batch, len(split))))
        z = autoencoders.encode(maps.to(device), scaled=False).cpu()
        if latents is not None:
            latents.append(z)
        z = z.double()
        for name, (a, b) in autoencoders.latent_channels.items():
            zs[name].append(z[:, a:b])
    stats = {}
    for name in MAP_NAMES:
        z = torch.cat(zs[name])
        std = float(z.std())
        stats[name] = {"mean": float(z.mean()), "std": std, "scale_factor": 1.0 / std}
    return stats


class AutoencoderStage:
    """Stage 1 for ``run_loop``: the four autoencoders (and their discriminators) on
    ``cfg.data``, whose identity ``dataset`` (``relightify.data.dataset_meta``) every
    checkpoint records."""

    name = "autoencoders"

    def __init__(self, cfg: AutoencoderTrainConfig, rt: Runtime, dataset: dict[str, str]) -> None:
        self.cfg, self.rt, self.dataset_meta = cfg, rt, dataset
        preset = get_preset(cfg.preset)
        self.train = PackedSplit(cfg.data, "train", preset.res)
        self.val = PackedSplit(cfg.data, "val", preset.res)
        self.aes = Autoencoders.build(cfg.preset, cfg.seed).to(rt.device).train()
        self.wrapped = {n: rt.wrap(_Reconstruct(self.aes.nets[n])) for n in MAP_NAMES}
        modules: dict[str, nn.Module] = {n: self.aes.nets[n] for n in MAP_NAMES}
        self.discs: dict[str, nn.Module] = {}
        if cfg.disc_start >= 0:
            # pix2pix's 3 strided layers (70 px patches) from 128 px maps, fewer below
            layers = max(1, min(3, preset.res.bit_length() - 5))
            for i, (n, (a, b)) in enumerate(MAP_CHANNELS.items()):
                with torch.random.fork_rng(devices=[]):
                    torch.manual_seed(cfg.seed * 16 + 8 + i)
                    self.discs[n] = PatchDiscriminator(b - a, layers=layers).to(rt.device)
                modules[f"disc_{n}"] = self.discs[n]
            self.wrapped_discs = {n: rt.wrap(d) for n, d in self.discs.items()}
        optimizers = {
            k: torch.optim.AdamW(m.parameters(), lr=cfg.lr, betas=cfg.betas,
                                 weight_decay=cfg.weight_decay)
            for k, m in modules.items()
        }  # fmt: skip
        from diffusers.training_utils import EMAModel

        emas = {
            n: EMAModel(self.aes.nets[n].parameters(), decay=cfg.ema_decay,
                        use_ema_warmup=True, power=cfg.ema_power)
            for n in MAP_NAMES
        }  # fmt: skip
        self.state = TrainState(modules, optimizers, emas)
        self.base_lrs = dict.fromkeys(optimizers, cfg.lr)
        self.best_metric = None
        self.model_file = LAST_FILE if cfg.keep_best_autoencoders else FINAL_FILE
        # the loop calls keep_best after each checkpoint (see _keep_best_per_map)
        self.keep_best = self._keep_best_per_map if cfg.keep_best_autoencoders else None
        self._last: tuple[Autoencoders, dict, dict, dict | None, dict | None] | None = None
        self.loss_columns = ["loss"] + [f"l1_{n}" for n in MAP_NAMES] + [f"kl_{n}" for n in
                                                                         MAP_NAMES]  # fmt: skip

    def _draws(self, step: int, batch: int) -> tuple[torch.Tensor, torch.Tensor]:
        """The posterior noise (B, 12, h, w) and the texture gains (B, 3, 1, 1) of a step."""
        gen = step_generator(self.cfg.seed, _NOISE_STREAM, step)
        eps = torch.randn((batch, *self.aes.latent_shape), generator=gen)
        a = self.cfg.texture_gain_aug
        gains = torch.empty(batch, 3, 1, 1).uniform_(-a, a, generator=gen).exp()
        return eps, gains

    def train_batch(self, step: int) -> tuple[torch.Tensor, torch.Tensor]:
        """This process's part of step's training batch (B, 10, res, res) in [-1, 1] on the
        device, mirrored where ``mirror_flags`` says, with its face masks (B, 1, res, res)."""
        cfg, rt = self.cfg, self.rt
        idx = batch_indices(cfg.seed, step, len(self.train), cfg.batch_size)
        part = rt.local_slice(cfg.batch_size)
        flip = None
        if cfg.mirror_augment > 0:
            flip = mirror_flags(cfg.seed, step, cfg.batch_size, cfg.mirror_augment)[part]
        maps, face = self.train.batch(idx[part], mirror=flip)
        return maps.to(rt.device), face.to(rt.device)

    def train_step(self, step: int) -> dict[str, float]:
        cfg, rt = self.cfg, self.rt
        part = rt.local_slice(cfg.batch_size)
        maps, _ = self.train_batch(step)
        eps, gains = self._draws(step, cfg.batch_size)
        eps = eps[part].to(rt.device)
        maps = augment_texture(maps, gains[part].to(rt.device))
        adversarial = bool(self.discs) and step >= cfg.disc_start
        logs: dict[str, float] = {}
        for name, (a, b) in MAP_CHANNELS.items():
            za, zb = self.aes.latent_channels[name]
            logs.update(self._map_step(name, maps[:, a:b], eps[:, za:zb], adversarial))
        logs["loss"] = sum(logs[f"loss_{n}"] for n in MAP_NAMES)
        return logs

    def _map_step(self, name: str, x, eps, adversarial: bool) -> dict[str, float]:
        cfg, net = self.cfg, self.aes.nets[name]
        with self.rt.autocast():
            recon, mu, logvar = self.wrapped[name](x, eps)
        terms = autoencoder_losses(x, recon, mu, logvar)
        loss = terms["l1"] + cfg.ssim_weight * terms["ssim"] + cfg.kl_weight * terms["kl"]
        out = {f"{k}_{name}": float(v.detach()) for k, v in terms.items()}
        if adversarial:
            disc = self.discs[name]
            disc.requires_grad_(False)  # the generator's loss must not train D
            with self.rt.autocast():
                g_loss = -disc(recon).float().mean()
            disc.requires_grad_(True)
            loss = loss + cfg.disc_weight * g_loss
            out[f"g_adv_{name}"] = float(g_loss.detach())
        self._optimize(name, net, loss)
        self.state.emas[name].step(net.parameters())
        if adversarial:
            out[f"d_{name}"] = self._disc_step(name, x, recon.detach())
        out[f"loss_{name}"] = float(loss.detach())
        return out

    def _optimize(self, key: str, module: nn.Module, loss: torch.Tensor) -> None:
        opt = self.state.optimizers[key]
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(module.parameters(), self.cfg.grad_clip)
        opt.step()

    def _disc_step(self, name: str, real: torch.Tensor, fake: torch.Tensor) -> float:
        """Hinge loss (LDM ``hinge_d_loss``) on one forward pass of real and fake together."""
        with self.rt.autocast():
            logits = self.wrapped_discs[name](torch.cat([real, fake])).float()
        d_real, d_fake = logits.chunk(2)
        loss = 0.5 * (F.relu(1.0 - d_real).mean() + F.relu(1.0 + d_fake).mean())
        self._optimize(f"disc_{name}", self.discs[name], loss)
        return float(loss.detach())

    def ema_autoencoders(self) -> Autoencoders:
        """A copy of the autoencoders holding the EMA weights, in eval mode."""
        nets = {}
        for name in MAP_NAMES:
            nets[name] = copy.deepcopy(self.aes.nets[name]).eval()
            self.state.emas[name].copy_to(nets[name].parameters())
        return Autoencoders(nets, self.aes.arch, self.aes.res).requires_grad_(False)

    def _context(self) -> dict:
        """What the latents' bits depend on beyond the weights (``latent_cache``)."""
        return encoding_context(self.rt.device, self.cfg.stats_batch, self.dataset_meta,
                                {"train": len(self.train), "val": len(self.val)})  # fmt: skip

    def checkpoint(self, step: int, meta: dict) -> dict[str, float]:
        aes = self.ema_autoencoders()
        dev, b = self.rt.device, self.cfg.stats_batch
        keep = dev.type == "cpu"  # latent_cache: kept on the CPU only
        zs: dict[str, list[torch.Tensor]] = {"train": [], "val": []}
        val = validate_autoencoders(aes, self.val, b, dev, latents=zs["val"] if keep else None)
        stats = latent_statistics(aes, self.train, b, dev,
                                  latents=zs["train"] if keep else None)  # fmt: skip
        latents = {k: torch.cat(v) for k, v in zs.items()} if keep else None
        hashes = autoencoder_hashes(aes) if keep else None
        aes.scale_factors = {n: stats[n]["scale_factor"] for n in MAP_NAMES}
        figures = {**val, **{f"latent_std_{n}": stats[n]["std"] for n in MAP_NAMES},
                   **{f"latent_mean_{n}": stats[n]["mean"] for n in MAP_NAMES}}  # fmt: skip
        if self.keep_best is None and latents is not None:  # first: a kill leaves them unused
            save_latents(latents_file(self.cfg.out / FINAL_FILE), latents, hashes,
                         self._context())  # fmt: skip
        aes.save(
            self.cfg.out / self.model_file,
            {**meta, **self.dataset_meta, "latent_stats": stats,
             "val": val, "weights": "ema"},
        )  # fmt: skip
        if self.keep_best is not None:
            self._last = (aes, stats, val, latents, hashes)
        return figures

    def _write_final_latents(
        self, latents: dict | None, hashes: dict | None, prev: Autoencoders | None, kept: list[str]
    ) -> None:
        """Before the final file is rewritten: its latents (``latent_cache``), each map's from
        this checkpoint or, for the kept maps, from the latents file of the final file before
        (removed when that one does not hold them: the diffusion stage then encodes)."""
        path = latents_file(self.cfg.out / FINAL_FILE)
        if latents is None or hashes is None:  # not kept off the CPU
            return
        if kept:
            old = self._kept_latents(prev, kept)
            if old is None:
                path.unlink(missing_ok=True)
                return
            channels = self.aes.latent_channels
            tensors, weights = old
            for n in kept:
                a, b = channels[n]
                for k in latents:
                    latents[k][:, a:b] = tensors[k][:, a:b]
                hashes[n] = weights[n]
        save_latents(path, latents, hashes, self._context())

    def _kept_latents(self, prev: Autoencoders, kept: list[str]) -> tuple[dict, dict] | None:
        """``read_latents``'s (latents, weight hashes) of the final file's latents file when it
        holds those of the kept maps' weights in ``prev`` (the final file before this
        checkpoint), else None."""
        read = read_latents(latents_file(self.cfg.out / FINAL_FILE), self._context())
        if read is None or any(read[1][n] != weights_sha256(prev.nets[n]) for n in kept):
            return None
        return read

    def _keep_best_per_map(self, step: int, meta: dict, val: dict, best: dict) -> None:
        """After ``checkpoint``: each map whose val PSNR beats its best so far (the records in
        ``best["autoencoders"]``, which the loop saves in the train state) takes this step's
        EMA weights; the others keep theirs from the previous final file. Rewrites the final
        file and its JSON only when some map improved. Re-running a checkpoint that a kill cut
        short gives the same file (the same maps improve, the others are read back)."""
        if self._last is None:
            raise RuntimeError("_keep_best_per_map before checkpoint")
        aes, stats, ae_val, latents, hashes = self._last
        self._last = None
        records = best.setdefault("autoencoders", {})
        improved = {
            n
            for n in MAP_NAMES
            if improves(records.setdefault(n, {}), val[f"psnr_{n}"], step, True)
        }
        if not improved:
            return
        final = self.cfg.out / FINAL_FILE
        kept = [n for n in MAP_NAMES if n not in improved and "step" in records[n]]
        prev = prev_meta = None
        if kept:
            if not final.is_file():
                raise CheckpointError(f"{final}: missing, but the train state's best weights "
                                      f"of {kept} are in it")  # fmt: skip
            prev, prev_meta = Autoencoders.from_checkpoint(final)
        nets, latent_stats, figures = {}, {}, {}
        for n in MAP_NAMES:
            from_prev = n in kept
            nets[n] = prev.nets[n] if from_prev else aes.nets[n]
            latent_stats[n] = prev_meta["latent_stats"][n] if from_prev else stats[n]
            source = prev_meta["val"] if from_prev else ae_val
            figures.update({k: source[k] for k in source if k.endswith(f"_{n}")})
        chosen = {n: {"step": records[n].get("step"), "psnr": records[n].get("value")}
                  for n in MAP_NAMES}  # fmt: skip
        self._write_final_latents(latents, hashes, prev, kept)
        out = Autoencoders(nets, aes.arch, aes.res,
                           {n: latent_stats[n]["scale_factor"] for n in MAP_NAMES})  # fmt: skip
        out.save(
            final,
            {**meta, **self.dataset_meta, "latent_stats": latent_stats,
             "val": figures, "weights": "ema_best_val_psnr_per_map",
             "best_steps": {n: chosen[n]["step"] for n in MAP_NAMES}},
        )  # fmt: skip
        record = {"file": FINAL_FILE, "weights": "EMA weights of each map's highest val PSNR",
                  "written_at_step": step, "maps": chosen}  # fmt: skip
        with atomic_path(self.cfg.out / BEST_JSON) as tmp:
            tmp.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
