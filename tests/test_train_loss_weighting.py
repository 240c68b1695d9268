"""The diffusion stage's --loss-weighting: "v" is the MSE of the velocity v = sqrt(a) eps -
sqrt(1 - a) z0 implied by the predicted noise (checked against v computed from z0 directly),
"eps" is DDPM's simple loss, and a "v" run records the weighting and chooses its best model by
the val v MSE."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from relightify.model import LatentModel
from relightify.schedule import linear_schedule
from relightify.train import train
from relightify.training.diffusion import diffusion_loss, level_weights
from tests.train_helpers import ae_cfg, diff_cfg, write_packed_dataset


class _Out:
    def __init__(self, sample: torch.Tensor) -> None:
        self.sample = sample


class _FixedNet(torch.nn.Module):
    """A seeded 3x3 convolution plus a per-level offset: an eps (or eps_skip) network whose
    output depends on z_t and t."""

    def __init__(self, channels: int, levels: int) -> None:
        super().__init__()
        torch.manual_seed(3)
        self.conv = torch.nn.Conv2d(channels, channels, 3, padding=1)
        self.offset = torch.nn.Parameter(torch.randn(levels) * 0.1)

    def forward(self, z_t: torch.Tensor, t: torch.Tensor) -> _Out:
        return _Out(self.conv(z_t) + self.offset[t].view(-1, 1, 1, 1))


@pytest.mark.parametrize("unet_output", ["eps", "eps_skip"])
def test_v_weighting_is_the_mse_of_the_implied_velocity(unet_output):
    schedule = linear_schedule(1000)
    gen = torch.Generator().manual_seed(0)
    z0 = torch.randn(6, 4, 8, 8, generator=gen, dtype=torch.float64)
    eps = torch.randn(6, 4, 8, 8, generator=gen, dtype=torch.float64)
    t = torch.tensor([0, 10, 250, 500, 900, 999])
    net = _FixedNet(4, 1000).double()
    with torch.no_grad():
        got = diffusion_loss(net, schedule, z0, t, eps, unet_output, weighting="v")
        plain = diffusion_loss(net, schedule, z0, t, eps, unet_output)

    a = torch.as_tensor(schedule.alphas_cumprod, dtype=torch.float64)[t].view(-1, 1, 1, 1)
    z_t = a.sqrt() * z0 + (1 - a).sqrt() * eps
    with torch.no_grad():
        out = net(z_t, t).sample
    eps_theta = out if unet_output == "eps" else (1 - a).sqrt() * z_t + a.sqrt() * out
    z0_theta = (z_t - (1 - a).sqrt() * eps_theta) / a.sqrt()
    v = a.sqrt() * eps - (1 - a).sqrt() * z0
    v_theta = a.sqrt() * eps_theta - (1 - a).sqrt() * z0_theta
    expected = ((v - v_theta) ** 2).flatten(1).mean(1).mean()
    assert float(got) == pytest.approx(float(expected), rel=1e-6)  # predict_eps runs in float32
    # the default is DDPM's eps MSE, unweighted
    assert float(plain) == pytest.approx(float(F.mse_loss(eps_theta, eps)), rel=1e-6)
    assert float(got) > float(plain)  # 1 / alpha_bar > 1 at every level


def test_level_weights():
    schedule = linear_schedule(1000)
    t = torch.tensor([0, 999])
    assert torch.equal(level_weights(schedule, t, "eps"), torch.ones(2))
    w = level_weights(schedule, t, "v")
    assert w.tolist() == pytest.approx((1.0 / schedule.alphas_cumprod[[0, 999]]).tolist())
    with pytest.raises(ValueError, match="loss weighting"):
        level_weights(schedule, t, "snr")


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> tuple[Path, Path]:
    data = write_packed_dataset(tmp_path_factory.mktemp("data"), res=16, counts=(16, 8, 4))
    ae = tmp_path_factory.mktemp("ae")
    train(ae_cfg(data, ae, steps=2, checkpoint_every=2))
    return data, ae


def test_a_v_run_records_its_weighting_and_chooses_by_val_v_loss(runs, tmp_path):
    data, ae = runs
    out_v, out_eps = tmp_path / "v", tmp_path / "eps"
    train(diff_cfg(data, ae, out_v, steps=4, checkpoint_every=1, loss_weighting="v"))
    train(diff_cfg(data, ae, out_eps, steps=1, checkpoint_every=1))
    assert json.loads((out_v / "config.json").read_text())["loss_weighting"] == "v"
    # at its default the field stays out of config.json (OMIT_AT_DEFAULT: the shipped runs resume)
    assert "loss_weighting" not in json.loads((out_eps / "config.json").read_text())
    rows = [r.split(",") for r in (out_v / "val.csv").read_text().splitlines()]
    col = rows[0].index("val_loss_v")
    values = [float(r[col]) for r in rows[1:]]
    best = LatentModel.from_checkpoint(out_v / "model_best.safetensors")
    assert best.meta["step"] == 1 + values.index(min(values))
    assert best.meta["val"]["val_loss_v"] == pytest.approx(min(values))
    # the val v MSE weighs the same draws' eps errors by 1 / alpha_bar >= 1
    assert best.meta["val"]["val_loss_v"] > best.meta["val"]["val_loss"]
    eps_cols = (out_eps / "val.csv").read_text().splitlines()[0].split(",")
    assert "val_loss_v" not in eps_cols
