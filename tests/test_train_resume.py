"""A training run killed with SIGKILL and started again continues from its last checkpoint
and ends with the weights of a run never interrupted (same seed, same settings)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

from relightify.train import train
from tests.train_helpers import (
    ROOT,
    ae_cfg,
    cli_args,
    diff_cfg,
    extra_cli_args,
    step_of,
    train_state,
    write_packed_dataset,
)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return write_packed_dataset(tmp_path_factory.mktemp("data"), res=16, counts=(16, 8, 4))


def _run_and_kill(cfg, after_step: int) -> int:
    """Start ``cfg`` as a subprocess, SIGKILL it as soon as a checkpoint of ``after_step`` or
    later exists; returns the step of the checkpoint it left."""
    state = cfg.out / "train_state.safetensors"
    cmd = [sys.executable, "-m", "relightify.train", *cli_args(cfg), *extra_cli_args(cfg)]
    proc = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if state.is_file() and step_of(state) >= after_step:
                os.kill(proc.pid, signal.SIGKILL)
                break
            time.sleep(0.01)
        proc.wait(30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()[-2000:]
    return step_of(state)


def _check_resume(make_cfg, tmp_path: Path) -> None:
    total = make_cfg(tmp_path).steps
    killed_at = _run_and_kill(make_cfg(tmp_path / "killed"), after_step=4)
    assert 4 <= killed_at < total, "the run ended before it could be killed"
    assert train(make_cfg(tmp_path / "killed"))["resumed_from"] == killed_at
    train(make_cfg(tmp_path / "straight"))
    resumed, straight = train_state(tmp_path / "killed"), train_state(tmp_path / "straight")
    assert resumed.keys() == straight.keys()
    for key in straight:  # the same arithmetic in the same order: equal on one CPU
        torch.testing.assert_close(resumed[key], straight[key], rtol=1e-6, atol=1e-7, msg=key)
    best = [tmp_path / d / "model_best.safetensors" for d in ("killed", "straight")]
    if best[1].is_file():  # the diffusion stage keeps its best model, and remembers it
        a, b = (load_file(str(p)) for p in best)
        assert all(torch.equal(a[k], b[k]) for k in b)
    best_json = [tmp_path / d / "autoencoders_best.json" for d in ("killed", "straight")]
    if best_json[1].is_file():  # each map's best autoencoder weights, and their steps
        assert json.loads(best_json[0].read_text()) == json.loads(best_json[1].read_text())
        a, b = (load_file(str(p.parent / "autoencoders.safetensors")) for p in best_json)
        assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in b)
    log = (tmp_path / "killed" / "log.csv").read_text().splitlines()[1:]
    assert [int(r.split(",")[0]) for r in log] == list(range(2, total + 1, 2))


def test_autoencoders_resume_after_sigkill(dataset, tmp_path):
    _check_resume(lambda out: ae_cfg(dataset, out, steps=16, checkpoint_every=4), tmp_path)


def test_autoencoders_with_mirror_and_best_per_map_resume_after_sigkill(dataset, tmp_path):
    make = lambda out: ae_cfg(dataset, out, steps=16, checkpoint_every=4, lr=0.02,  # noqa: E731
                              mirror_augment=0.5, keep_best_autoencoders=True)  # fmt: skip
    _check_resume(make, tmp_path)


def test_diffusion_resumes_after_sigkill(dataset, tmp_path):
    aes = tmp_path / "aes"
    train(ae_cfg(dataset, aes, steps=2, checkpoint_every=2))
    make = lambda out: diff_cfg(dataset, aes, out, steps=40, checkpoint_every=4)  # noqa: E731
    _check_resume(make, tmp_path)
