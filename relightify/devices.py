"""The ``--device`` option of every command: a torch device this torch can use, or one line
saying why not."""

from __future__ import annotations

import torch

__all__ = ["torch_device"]


def torch_device(name: str) -> torch.device:
    """The torch device ``--device`` names ("auto": CUDA where there is one, else the CPU), or
    ``ValueError`` naming the option when it is no device or one this torch cannot use."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, ValueError, TypeError):
        raise ValueError(f"--device {name}: not a torch device (e.g. cpu, cuda, cuda:1)") from None
    if device.type == "cuda":
        if not torch.cuda.is_available():
            build = "a CPU-only build" if torch.version.cuda is None else "no GPU visible"
            raise ValueError(
                f"--device {name}: CUDA is not available (torch {torch.__version__}, {build})"
            )
        if device.index is not None and device.index >= torch.cuda.device_count():
            raise ValueError(
                f"--device {name}: there are {torch.cuda.device_count()} CUDA device(s)"
            )
        return device
    try:
        torch.empty(1, device=device)
    except (RuntimeError, AssertionError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise ValueError(f"--device {name}: cannot be used ({first})") from None
    return device
