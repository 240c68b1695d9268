"""A nonlinear reference: a small conv net regressing the whole quadruple from a camera view
(goals 1a and 1b; a probe, not a method of the toolkit).

    python -m experiments.nonlinear_regression_reference.cnn_reference \
        > experiments/nonlinear_regression_reference/cnn_reference.md

``regression_ceiling`` and ``learning_curve`` measured what a *linear* map from a camera's view gets
on this data. This asks the same of a nonlinear one: a small U-Net (three levels, 16 / 32 / 64
channels, GroupNorm and SiLU, skip connections), input the partial texture, its known mask and the
face mask (5 channels at the model's 64 px), output the four maps (10 channels), its output a
residual to the train mean maps (the last layer starts at zero), trained by the mean squared error
over the face (each channel weighted by one over its train variance, so that the normals' small
variance counts as much as the texture's) on ``data/compact``'s 2,560 train samples: each step a
batch of train quadruples, each mirrored with probability 1/2 (``mirror_maps``), its texture masked
by a known mask drawn from the 8 val inputs' views (every yaw, mirrored at random: the same camera
geometry as the protocol's, none of its test samples). Its estimate is a conditional mean (the MSE's
minimiser), so it is compared with the ridge, not with a draw. Every ``EVAL_EVERY`` steps the net is
scored on the 8 val inputs (the protocol's camera textures; the mean of the hidden-texture PSNR over
yaws and the three reflectance PSNRs); the best step's weights are scored on the 32 test samples of
``experiments/default_vs_classical_32`` as ``regression_ceiling`` scores the ridge, paired by sample
with the default and the best classical method. Seeded; about 20 minutes on the 2-core CPU. """

from __future__ import annotations

import copy
import time

import numpy as np
import torch
from torch import nn

from evaluation.compare import paired
from evaluation.metrics import psnr_region
from evaluation.runner import read_metrics
from experiments.albedo_level_from_texture.albedo_scale import load
from experiments.regression_reference.regression_ceiling import (
    SHORT,
    TARGETS,
    TEST_RUN,
    VAL_RUN,
    cell,
    run_inputs,
)
from relightify.data import mirror_maps
from uvmaps.conventions import MAP_CHANNELS

STEPS = 6000
EVAL_EVERY = 500
BATCH = 16
LR = 1e-3
SEED = 0
CLASSICAL = ("mean", "mirror", "biharmonic")


def _block(cin: int, cout: int) -> nn.Module:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1), nn.GroupNorm(8, cout), nn.SiLU(),
        nn.Conv2d(cout, cout, 3, padding=1), nn.GroupNorm(8, cout), nn.SiLU(),
    )  # fmt: skip


class UNet(nn.Module):
    """(B, 5, 64, 64) -> (B, 10, 64, 64): three levels and a bottleneck, skips by concatenation."""

    def __init__(
        self, mean: torch.Tensor, cin: int = 5, cout: int = 10, ch: tuple[int, ...] = (16, 32, 64)
    ) -> None:
        super().__init__()
        self.register_buffer("mean", mean)  # (1, 10, H, W): the output is a residual to it
        self.down = nn.ModuleList()
        c = cin
        for w in ch:
            self.down.append(_block(c, w))
            c = w
        self.mid = _block(c, c * 2)
        self.up = nn.ModuleList()
        self.lift = nn.ModuleList()
        c = c * 2
        for w in reversed(ch):
            self.lift.append(nn.ConvTranspose2d(c, w, 2, stride=2))
            self.up.append(_block(w * 2, w))
            c = w
        self.out = nn.Conv2d(c, cout, 1)
        nn.init.zeros_(self.out.weight)  # starts as the train mean maps
        nn.init.zeros_(self.out.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        skips = []
        for block in self.down:
            x = block(x)
            skips.append(x)
            x = nn.functional.avg_pool2d(x, 2)
        x = self.mid(x)
        for lift, block, skip in zip(self.lift, self.up, reversed(skips), strict=True):
            x = block(torch.cat([lift(x), skip], 1))
        return self.mean + self.out(x)


def net_input(texture: torch.Tensor, known: torch.Tensor, face: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) texture in [0, 1], (B, 1, H, W) known and face masks -> the net's input."""
    return torch.cat([texture * known * 2.0 - 1.0, known, face], 1)


def predict(net: nn.Module, inputs: list, yaw: int) -> np.ndarray:
    """(N, 64, 64, 10) maps in [0, 1] from each input's ``yaw`` view, the observed texels
    pasted back (as every method of the protocol)."""
    tex = torch.from_numpy(np.stack([i.partial[yaw] for i in inputs])).permute(0, 3, 1, 2)
    known = torch.from_numpy(np.stack([i.known[yaw] & i.face_mask for i in inputs]))[:, None]
    face = torch.from_numpy(np.stack([i.face_mask for i in inputs]))[:, None]
    known, face = known.float(), face.float()
    with torch.no_grad():
        out = net(net_input(tex.float(), known, face)).clamp(0.0, 1.0)
    out[:, :3] = torch.where(known > 0, tex.float(), out[:, :3])
    return out.permute(0, 2, 3, 1).numpy()


def scores(pred: np.ndarray, inputs: list, yaw: int) -> dict[str, dict[str, float]]:
    """{measure: {sample: PSNR}}: the hidden texture and (from this view) each map."""
    out: dict[str, dict[str, float]] = {"hidden": {}}
    for p, i in zip(pred, inputs, strict=True):
        out["hidden"][i.sample_id] = psnr_region(p[..., :3], i.fused_texture, i.hidden(yaw))
        for n in TARGETS:
            c = slice(*MAP_CHANNELS[n])
            out.setdefault(n, {})[i.sample_id] = psnr_region(p[..., c], i.truth[..., c],
                                                             i.face_mask)  # fmt: skip
    return out


def val_figure(net: nn.Module, inputs: list) -> float:
    """The model choice: the mean over the val views of the hidden-texture PSNR and the three
    reflectance PSNRs (each yaw's hidden texture and the 0-degree view's maps)."""
    parts = []
    for yaw in inputs[0].partial:
        s = scores(predict(net, inputs, yaw), inputs, yaw)
        parts.append(np.mean(list(s["hidden"].values())))
        if yaw == 0:
            parts += [np.mean(list(s[n].values())) for n in TARGETS]
    return float(np.mean(parts))


def main() -> None:
    torch.manual_seed(SEED)
    torch.set_num_threads(2)
    rng = np.random.default_rng(SEED)
    train, _ = load("train")
    tests, vals = run_inputs(TEST_RUN), run_inputs(VAL_RUN)
    maps = torch.from_numpy(np.ascontiguousarray(train.transpose(0, 3, 1, 2)))
    masks = torch.from_numpy(np.stack([v.known[y] for v in vals for y in v.partial]))
    masks = torch.cat([masks, masks.flip(-1)]).float()[:, None]
    face = torch.from_numpy(vals[0].face_mask).float()[None, None]  # the layout's, every sample
    mean_maps = train.mean(0)
    net = UNet(torch.from_numpy(mean_maps.transpose(2, 0, 1).copy())[None])
    # each map's channels weighted by 1 / their variance over the train split: every map counts
    weight = torch.from_numpy(1.0 / train.reshape(-1, 10).var(0)).float().view(1, 10, 1, 1)
    opt = torch.optim.AdamW(net.parameters(), lr=LR, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, STEPS)
    best = (-np.inf, 0, None)
    log = []
    t0 = time.perf_counter()
    for step in range(1, STEPS + 1):
        idx = torch.from_numpy(rng.integers(0, len(maps), BATCH))
        flip = torch.from_numpy(rng.random(BATCH) < 0.5)
        y, _ = mirror_maps(maps[idx], torch.zeros(BATCH, 1, 64, 64), flip)
        known = masks[torch.from_numpy(rng.integers(0, len(masks), BATCH))] * face
        pred = net(net_input(y[:, :3], known, face.expand(BATCH, -1, -1, -1)))
        loss = (((pred - y) ** 2) * weight * face).sum() / (face.sum() * BATCH * 10)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        sched.step()
        if step % EVAL_EVERY == 0:
            net.eval()
            v = val_figure(net, vals)
            net.train()
            log.append((step, float(loss.detach()), v, time.perf_counter() - t0))
            if v > best[0]:
                best = (v, step, copy.deepcopy(net.state_dict()))
    net.load_state_dict(best[2])
    net.eval()

    rows = read_metrics(TEST_RUN / "metrics.csv")
    texture_rows = read_metrics(TEST_RUN.parent / "multipie_table" / "metrics.csv")
    print(f"A small U-Net ({sum(p.numel() for p in net.parameters()):,} parameters) from the "
          f"camera's view to the whole quadruple, trained {STEPS} steps of {BATCH} on the "
          f"{len(maps)} train samples of data/compact (masks from {len(vals)} val views), the "
          f"step of the best val figure ({best[1]}) scored on the {len(tests)} test samples of "
          f"{TEST_RUN.parent}; PSNR dB, 95% intervals paired by sample. Trained in "
          f"{log[-1][3] / 60:.1f} min.\n")  # fmt: skip
    print(
        "| yaw | measure | best classical or train mean maps | default (MCG+DDIM) | U-Net | "
        "U-Net - best classical or mean maps | U-Net - default |"
    )
    print("|---|---|---|---|---|---|---|")
    for yaw in tests[0].partial:
        s = scores(predict(net, tests, yaw), tests, yaw)
        by = {m: {r["sample"]: float(r["psnr_hidden"]) for r in texture_rows
                  if r["method"] == m and int(r["yaw"]) == yaw}
              for m in (*CLASSICAL, "mcg_ddim")}  # fmt: skip
        top = max(CLASSICAL, key=lambda m: np.mean(list(by[m].values())))
        refs = {"hidden": (by[top], by["mcg_ddim"], f"hidden T ({top})")}
        here = [r for r in rows if r["method"] == "mcg_ddim" and int(r["yaw"]) == yaw]
        for n in TARGETS:
            c = slice(*MAP_CHANNELS[n])
            mean_s = {i.sample_id: psnr_region(mean_maps[..., c], i.truth[..., c], i.face_mask)
                      for i in tests}  # fmt: skip
            refs[n] = (mean_s, {r["sample"]: float(r[f"psnr_{n}"]) for r in here}, SHORT[n])
        for key, (ref, default, label) in refs.items():
            a, b = paired(key, ref, s[key]), paired(key, default, s[key])
            cells = [cell(d) for d in (a, b)]
            print(
                f"| {yaw} | {label} | {a.mean_a:.2f} | {b.mean_a:.2f} | {a.mean_b:.2f} | "
                f"{cells[0]} | {cells[1]} |"
            )
    print("\nTraining log (step, train loss, val figure, minutes):\n")
    for step, loss, v, sec in log:
        print(f"- {step}: {loss:.5f}, {v:.3f}, {sec / 60:.1f}")


if __name__ == "__main__":
    main()
