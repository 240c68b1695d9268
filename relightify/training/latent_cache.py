"""The autoencoder stage's latents of the training and val splits, kept for the diffusion stage.

At each checkpoint the autoencoder stage encodes the whole training split (for its latent
statistics) and the val split (for its validation) with its EMA weights; the diffusion stage
then encodes both again at start-up, with the same weights, in the same batches, before its
first step. The autoencoder stage therefore writes those unscaled posterior means beside the
autoencoders file the diffusion stage reads (``latents_file``), and the diffusion stage takes
them instead of encoding when they are bit for bit what it would compute: per map, the sha256
of the weights that made them equals that of the weights it loaded, and the dataset (as
``relightify.data.dataset_mismatch`` judges it), the split sizes, the batch size, the device
type, the CPU thread count and the torch version are the ones it runs with. Anything else (no
file, another dataset, a kill between writing the latents and the autoencoders) makes it encode
them itself, so the file can cost an encode but never change a latent or a weight. The mirrored
training split, which the autoencoder stage never encodes, is always encoded. Both stages keep
and take the latents on the CPU only, where encoding is the cost (on CUDA it takes seconds, and
cuDNN's kernels need not repeat their bits).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import torch
from torch import nn

from relightify.checkpoint import CheckpointError, read_checkpoint, write_checkpoint
from relightify.data import dataset_mismatch
from relightify.model import Autoencoders
from uvmaps.conventions import MAP_NAMES

__all__ = [
    "LATENTS_FORMAT",
    "SPLITS",
    "autoencoder_hashes",
    "encoding_context",
    "latents_file",
    "load_latents",
    "read_latents",
    "save_latents",
    "scaled_latents",
    "weights_sha256",
]

LATENTS_FORMAT = "relightify-autoencoder-latents"
SPLITS = ("train", "val")


def latents_file(autoencoders_file: str | Path) -> Path:
    """The latents file beside the autoencoders file ``X.safetensors``:
    ``X_latents.safetensors``."""
    path = Path(autoencoders_file)
    return path.with_name(f"{path.name.removesuffix('.safetensors')}_latents.safetensors")


def weights_sha256(module: nn.Module) -> str:
    """sha256 of a module's state (names, dtypes, shapes and bytes of every tensor, in order)."""
    h = hashlib.sha256()
    for key, value in module.state_dict().items():
        t = value.detach().to("cpu").contiguous()
        h.update(f"{key}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def autoencoder_hashes(autoencoders: Autoencoders) -> dict[str, str]:
    """``weights_sha256`` of each map's autoencoder."""
    return {n: weights_sha256(autoencoders.nets[n]) for n in MAP_NAMES}


def encoding_context(
    device: torch.device, batch: int, dataset: dict[str, str], counts: dict[str, int]
) -> dict:
    """What an encoding's bits depend on beyond the weights: the JSON the two stages compare.
    ``dataset`` is ``relightify.data.dataset_meta``'s dict, ``counts`` the split sizes."""
    return {
        "dataset": dict(dataset),
        "counts": {k: int(counts[k]) for k in SPLITS},
        "batch": int(batch),
        "device": torch.device(device).type,
        "threads": torch.get_num_threads(),
        "torch": torch.__version__,
    }


def save_latents(
    path: str | Path, latents: dict[str, torch.Tensor], weights: dict[str, str], context: dict
) -> None:
    """Write (atomically) the unscaled latents of each split in ``SPLITS`` (N, 12, h, w), the
    sha256 of each map's weights that made them and the ``encoding_context``."""
    if set(latents) != set(SPLITS) or set(weights) != set(MAP_NAMES):
        raise ValueError(f"need latents of {SPLITS} and weights of {MAP_NAMES}")
    meta = {"format": LATENTS_FORMAT, "weights_sha256": dict(weights), "context": context}
    write_checkpoint(path, {k: v.float() for k, v in latents.items()}, meta)


def read_latents(
    path: str | Path, context: dict
) -> tuple[dict[str, torch.Tensor], dict[str, str]] | None:
    """(unscaled latents of ``SPLITS``, sha256 of each map's weights that made them) of a file
    that ``save_latents`` wrote in ``context`` (``encoding_context``); None for no file, an
    unreadable one, or one made in another context."""
    try:
        tensors, meta = read_checkpoint(path, LATENTS_FORMAT)
    except CheckpointError:
        return None
    if set(tensors) != set(SPLITS):
        return None
    made = meta.get("context", {})
    if dataset_mismatch(made.get("dataset", {}), context["dataset"]) is not None:
        return None
    rest = {k: v for k, v in context.items() if k != "dataset"}
    if {k: v for k, v in made.items() if k != "dataset"} != rest:
        return None
    if any(tensors[k].shape[0] != context["counts"][k] for k in SPLITS):
        return None
    weights = meta.get("weights_sha256")
    if not isinstance(weights, dict) or set(weights) != set(MAP_NAMES):
        return None
    return tensors, weights


def load_latents(
    path: str | Path, weights: dict[str, str], context: dict
) -> dict[str, torch.Tensor] | None:
    """The unscaled latents of ``SPLITS`` in ``path`` when ``read_latents`` accepts the file
    and they were made by the weights of sha256 ``weights`` (per map); else None."""
    read = read_latents(path, context)
    if read is None or read[1] != weights:
        return None
    return read[0]


def scaled_latents(autoencoders: Autoencoders, z: torch.Tensor) -> torch.Tensor:
    """Unscaled latents (N, 12, h, w) times each map's scale factor: ``Autoencoders.encode``'s
    scaled output, the same float32 operation on the same values."""
    return torch.cat(
        [z[:, a:b] * autoencoders.scale_factors[n] for n, (a, b) in
         autoencoders.latent_channels.items()], 1
    )  # fmt: skip
