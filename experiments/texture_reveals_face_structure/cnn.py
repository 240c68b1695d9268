"""Can a small CNN infer each face's maps from its whole texture where a linear ridge cannot?

    python -m experiments.texture_reveals_face_structure.cnn data/compact \
        > experiments/texture_reveals_face_structure/cnn.md

The U-Net of ``experiments.nonlinear_regression_reference`` (0.48 M parameters, three levels),
from the whole texture ``T`` and the face mask to the residual of (Ad, As, N) from the train
split's mean maps, trained on the train split (``--steps`` of batches of 16, Adam 1e-3, each
channel's squared error over the face region weighted by one over its variance about the mean
maps), the step of the best val loss (checked every 250 steps) scored on the test split with
``datagen.variety``'s figures (Ad up to one gain per channel, As, N), beside the train mean
maps. Seeded; about 0.25 s a step on the 2-core CPU.
"""

from __future__ import annotations

import argparse
import copy
import time
from pathlib import Path

import numpy as np
import torch

from datagen.variety import figures, mean_maps
from experiments.nonlinear_regression_reference.cnn_reference import UNet
from experiments.texture_reveals_face_structure.ceiling import SHORT, TARGETS, split

BATCH = 16
MAPS = slice(3, 10)  # Ad (3), As (1), N (3) of the packed channels


def tensors(x: np.ndarray, m: np.ndarray) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    t = torch.from_numpy(x).float().permute(0, 3, 1, 2)
    face = torch.from_numpy(m).float()[:, None]
    return torch.cat([t[:, :3] * 2.0 - 1.0, face], 1), t[:, MAPS], face


def predict(net: torch.nn.Module, inputs: torch.Tensor, like: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        out = torch.cat([net(inputs[i : i + 64]) for i in range(0, len(inputs), 64)])
    pred = like.copy()
    pred[..., MAPS] = out.clamp(0, 1).permute(0, 2, 3, 1).double().numpy()
    return pred


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", type=Path)
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--threads", type=int, default=2)
    args = parser.parse_args()
    torch.manual_seed(0)
    torch.set_num_threads(args.threads)
    (tr, tr_m, _), (va, va_m, _), (te, te_m, _) = (
        split(args.data, s) for s in ("train", "val", "test")
    )
    mean = mean_maps(tr)
    xt, yt, ft = tensors(tr, tr_m)
    xv, yv, fv = tensors(va, va_m)
    xe, _, _ = tensors(te, te_m)
    mean_t = torch.from_numpy(mean).float().permute(2, 0, 1)[None, MAPS]
    var = (((yt - mean_t) ** 2) * ft).sum((0, 2, 3)) / (ft.sum() + 1e-9)
    weight = (1.0 / var.clamp_min(1e-8))[None, :, None, None]
    net = UNet(mean_t, cin=4, cout=7)
    opt = torch.optim.Adam(net.parameters(), lr=1e-3)
    rng = np.random.default_rng(0)

    def loss_of(x, y, f) -> torch.Tensor:
        return (((net(x) - y) ** 2) * weight * f).sum() / (f.sum() * 7 + 1e-9)

    best, best_state, log, t0 = None, None, [], time.perf_counter()
    for step in range(1, args.steps + 1):
        idx = torch.from_numpy(rng.integers(0, len(xt), BATCH))
        loss = loss_of(xt[idx], yt[idx], ft[idx])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 250 == 0 or step == args.steps:
            with torch.no_grad():
                val = float(sum(loss_of(xv[i : i + 64], yv[i : i + 64], fv[i : i + 64])
                                for i in range(0, len(xv), 64)))  # fmt: skip
            log.append((step, float(loss), val, time.perf_counter() - t0))
            if best is None or val < best[1]:
                best, best_state = (step, val), copy.deepcopy(net.state_dict())
    net.load_state_dict(best_state)
    pred = predict(net, xe, te)
    cnn, base = figures(te, te_m, pred), figures(te, te_m, mean)
    print("# A small CNN from the whole texture to each map\n")
    counts = f"{len(tr)} train / {len(va)} val / {len(te)} test samples"
    print(f"`{args.data}`, {counts}; {args.steps} steps in {log[-1][3]:.0f} s; "
          f"best val loss at step {best[0]}.\n")  # fmt: skip
    print("| map | train mean | CNN from T | CNN - mean |\n|---|---|---|---|")
    for name, key in TARGETS.items():
        m, c = float(np.mean(base[key])), float(np.mean(cnn[key]))
        print(f"| {SHORT[name]} | {m:.2f} | {c:.2f} | {c - m:+.2f} |")
    print("\n| step | train loss | val loss | seconds |\n|---|---|---|---|")
    for step, tl, vl, sec in log:
        print(f"| {step} | {tl:.4f} | {vl:.4f} | {sec:.0f} |")


if __name__ == "__main__":
    main()
