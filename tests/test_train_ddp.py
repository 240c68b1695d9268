"""Data-parallel training: ``torchrun --nproc_per_node 2`` (gloo, CPU, localhost) gives the
same result as one process with the same global batch."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
import torch

from relightify.train import train
from tests.train_helpers import ROOT, ae_cfg, cli_args, train_state, write_packed_dataset


def test_two_gloo_processes_match_one_with_the_same_global_batch(tmp_path):
    data = write_packed_dataset(tmp_path / "data", res=16, counts=(16, 8, 4))
    one = ae_cfg(data, tmp_path / "one", steps=2, batch_size=4, checkpoint_every=2)
    two = ae_cfg(data, tmp_path / "two", steps=2, batch_size=4, checkpoint_every=2)
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node",
           "2", "-m", "relightify.train", *cli_args(two)]  # fmt: skip
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    train(one)
    a, b = train_state(tmp_path / "one"), train_state(tmp_path / "two")
    assert a.keys() == b.keys()
    for key in a:
        if key.endswith((".exp_avg", ".exp_avg_sq")):
            # Adam's moments are linear in the gradients (and their squares): a sum instead
            # of a mean over processes, or no all-reduce at all, would show here (the
            # weights would not: Adam's update is invariant to the gradient's scale).
            scale = float(a[key].abs().max())
            torch.testing.assert_close(b[key], a[key], rtol=1e-3, atol=1e-3 * scale, msg=key)
        elif key.startswith(("model.", "ema.")):
            # float sums in another order; far below one step's size (lr 1e-3)
            torch.testing.assert_close(b[key], a[key], rtol=0, atol=1e-4, msg=key)
    rows = [(tmp_path / d / "log.csv").read_text().splitlines() for d in ("one", "two")]
    header = rows[0][0].split(",")
    for col in ("loss", "l1_texture", "kl_normals"):
        i = header.index(col)
        x, y = (float(r[1].split(",")[i]) for r in rows)
        assert y == pytest.approx(x, rel=1e-5), col
