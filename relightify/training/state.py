"""The resumable training state, as one safetensors file (no pickles).

Tensors: ``model.<module>.<name>`` (the raw weights), ``ema.<module>.<name>`` (EMA shadow
weights), ``optim.<optimizer>.<param index>.<key>`` (AdamW moments and step counts). Metadata:
the step reached, the accumulated training time, the resolved config, each optimizer's
``param_groups`` and each EMA's step count. Every random draw of a training step is seeded by
(seed, step), so these are all a restart needs to continue exactly where the file left off.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import nn

from relightify.checkpoint import CheckpointError, load_module, read_checkpoint, write_checkpoint

__all__ = ["STATE_FORMAT", "TrainState", "load_train_state", "save_train_state"]

STATE_FORMAT = "relightify-train-state"


class TrainState:
    """What is saved and restored: named modules, optimizers and EMAs (diffusers EMAModel,
    one per module of the same name)."""

    def __init__(self, modules: dict[str, nn.Module], optimizers: dict, emas: dict) -> None:
        self.modules, self.optimizers, self.emas = modules, optimizers, emas


def _optim_tensors(name: str, opt: torch.optim.Optimizer) -> tuple[dict, list]:
    sd = opt.state_dict()
    tensors = {}
    for idx, entry in sd["state"].items():
        for key, value in entry.items():
            tensors[f"optim.{name}.{idx}.{key}"] = torch.as_tensor(value)
    return tensors, sd["param_groups"]


def save_train_state(path: Path, state: TrainState, step: int, meta: dict) -> None:
    tensors: dict[str, torch.Tensor] = {}
    groups, ema_steps = {}, {}
    for name, module in state.modules.items():
        tensors.update({f"model.{name}.{k}": v for k, v in module.state_dict().items()})
    for name, ema in state.emas.items():
        params = [n for n, _ in state.modules[name].named_parameters()]
        tensors.update(
            {f"ema.{name}.{n}": s for n, s in zip(params, ema.shadow_params, strict=True)}
        )
        ema_steps[name] = ema.optimization_step
    for name, opt in state.optimizers.items():
        t, groups[name] = _optim_tensors(name, opt)
        tensors.update(t)
    full = {**meta, "format": STATE_FORMAT, "format_version": 1, "step": step,
            "param_groups": groups, "ema_steps": ema_steps}  # fmt: skip
    write_checkpoint(path, tensors, full)


def load_train_state(path: Path, state: TrainState) -> dict:
    """Restore ``state`` in place from ``path``; returns the file's metadata."""
    tensors, meta = read_checkpoint(path, STATE_FORMAT)
    for name, module in state.modules.items():
        load_module(module, tensors, f"model.{name}", path)
    for name, ema in state.emas.items():
        for i, (n, _) in enumerate(state.modules[name].named_parameters()):
            key = f"ema.{name}.{n}"
            if key not in tensors:
                raise CheckpointError(f"{path}: missing tensor {key}")
            ema.shadow_params[i].copy_(tensors[key])
        ema.optimization_step = int(meta["ema_steps"][name])
    for name, opt in state.optimizers.items():
        prefix = f"optim.{name}."
        entries: dict[int, dict] = {}
        for key, value in tensors.items():
            if key.startswith(prefix):
                idx, field = key[len(prefix) :].split(".", 1)
                entries.setdefault(int(idx), {})[field] = value
        groups = meta.get("param_groups", {}).get(name)
        if groups is None:
            raise CheckpointError(f"{path}: missing metadata key 'param_groups.{name}'")
        opt.load_state_dict({"state": entries, "param_groups": groups})
    return meta
