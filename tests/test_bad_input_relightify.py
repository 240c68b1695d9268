"""Bad input and corrupt data through the real commands (``python -m relightify.train``,
``python -m relightify.sample`` in a subprocess): each probe exits non-zero with one line on
stderr that names the culprit (the option or the file), no traceback, and leaves no output
folder or temporary file behind. Training probes use the tiny preset on a tiny packed dataset;
sampling probes use the shipped default checkpoint, and fail before it is loaded."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from tests.inpaint_helpers import write_partial_texture
from tests.train_helpers import ROOT, ae_cfg, cli_args, write_packed_dataset
from uvmaps.image_io import write_png

RES = 64  # the shipped default checkpoint's maps


def run_module(module: str, *args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def listing(folder: Path) -> set[str]:
    return {str(p.relative_to(folder)) for p in folder.rglob("*")}


def assert_refused(proc: subprocess.CompletedProcess, command: str, *culprits: str) -> str:
    """Exit code not 0, one ``<command>: error: ...`` line naming every culprit, no traceback."""
    assert proc.returncode != 0, proc.stdout + proc.stderr
    err = proc.stderr
    assert "Traceback" not in err, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith(f"{command}: error: "), err
    for culprit in culprits:
        assert culprit in lines[0], err
    return lines[0]


# -- training: corrupt datasets ------------------------------------------------------------


@pytest.fixture
def dataset(tmp_path) -> Path:
    return write_packed_dataset(tmp_path / "data", res=16, counts=(8, 4, 2))


def train_probe(tmp_path: Path, data: Path, *extra: str) -> str:
    out = tmp_path / "run"
    before = listing(tmp_path)
    args = cli_args(ae_cfg(data, out, steps=2, checkpoint_every=2))
    proc = run_module("relightify.train", *args, *extra)
    assert not out.exists(), "an output folder was left behind"
    assert listing(tmp_path) == before, "files were left behind"
    return proc


def test_train_refuses_nan_in_a_packed_array(tmp_path, dataset) -> None:
    path = dataset / "packed" / "train.npy"
    data = np.load(path)
    data[3, 2, 5, 1] = np.nan
    data[5, 0, 0, 4] = np.inf
    np.save(path, data)
    line = assert_refused(train_probe(tmp_path, dataset), "relightify.train", str(path))
    assert "2 NaN or infinite value(s)" in line and "train_0003" in line


def test_train_refuses_values_outside_model_space(tmp_path, dataset) -> None:
    path = dataset / "packed" / "val.npy"
    data = np.load(path)
    data[1, 0, :3, 0] = [1.5, -0.25, 2.0]
    np.save(path, data)
    line = assert_refused(train_probe(tmp_path, dataset), "relightify.train", str(path))
    assert "3 outside [0, 1]" in line


def test_train_refuses_a_truncated_packed_array(tmp_path, dataset) -> None:
    path = dataset / "packed" / "train.npy"
    blob = path.read_bytes()
    path.write_bytes(blob[: len(blob) // 2])
    line = assert_refused(train_probe(tmp_path, dataset), "relightify.train", str(path))
    assert "truncated" in line


def test_train_refuses_a_manifest_that_is_not_json(tmp_path, dataset) -> None:
    path = dataset / "manifest.json"
    text = path.read_text()
    path.write_text(text[: len(text) // 2])  # truncated mid-write
    line = assert_refused(train_probe(tmp_path, dataset), "relightify.train", str(path))
    assert "not valid JSON" in line


def test_train_refuses_a_manifest_that_is_a_json_list(tmp_path, dataset) -> None:
    path = dataset / "manifest.json"
    path.write_text(json.dumps([json.loads(path.read_text())]))
    line = assert_refused(train_probe(tmp_path, dataset), "relightify.train", str(path))
    assert "list" in line and "object" in line


# -- training: options -----------------------------------------------------------------------


def test_train_refuses_threads_zero(tmp_path, dataset) -> None:
    proc = train_probe(tmp_path, dataset, "--threads", "0")  # the last --threads wins
    assert_refused(proc, "relightify.train", "--threads")


def test_train_refuses_a_device_that_is_no_device(tmp_path, dataset) -> None:
    proc = train_probe(tmp_path, dataset, "--device", "banana")
    assert_refused(proc, "relightify.train", "--device banana")


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")
def test_train_refuses_cuda_without_cuda(tmp_path, dataset) -> None:
    proc = train_probe(tmp_path, dataset, "--device", "cuda")
    assert_refused(proc, "relightify.train", "--device cuda", "CUDA is not available")


# -- sampling ------------------------------------------------------------------------------


@pytest.fixture
def inputs(tmp_path) -> dict[str, Path]:
    folder = tmp_path / "inputs"
    folder.mkdir()
    write_partial_texture(folder, RES)
    write_png(folder / "black.png", np.zeros((RES, RES), np.float32))
    return {
        "partial": folder / "partial.png",
        "mask": folder / "known_mask.png",
        "black": folder / "black.png",
    }


def sample_probe(tmp_path: Path, inputs, out: Path, *extra: str) -> subprocess.CompletedProcess:
    before = listing(tmp_path)
    proc = run_module(
        "relightify.sample", "--partial", str(inputs["partial"]),
        "--known-mask", str(inputs["mask"]), "--steps", "2", "--out", str(out), *extra,
    )  # fmt: skip
    assert listing(tmp_path) == before, "files were left behind"
    return proc


def test_sample_refuses_out_that_is_a_file(tmp_path, inputs) -> None:
    out = tmp_path / "taken.png"
    out.write_bytes(b"not a folder")
    proc = sample_probe(tmp_path, inputs, out)
    assert_refused(proc, "relightify.sample", f"--out {out}", "existing file")
    assert out.read_bytes() == b"not a folder"


def test_sample_refuses_out_that_cannot_be_written(tmp_path, inputs) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o555)
    try:
        if os.access(locked, os.W_OK):  # root ignores permissions: a parent that is a file
            locked.chmod(0o755)
            locked.rmdir()
            locked.write_bytes(b"a file")
        out = locked / "out"
        proc = sample_probe(tmp_path, inputs, out)
        assert_refused(proc, "relightify.sample", f"--out {out}")
        assert not out.exists()
    finally:
        if locked.is_dir():
            locked.chmod(0o755)


def test_sample_refuses_a_device_that_is_no_device(tmp_path, inputs) -> None:
    out = tmp_path / "out"
    proc = sample_probe(tmp_path, inputs, out, "--device", "banana")
    assert_refused(proc, "relightify.sample", "--device banana")
    assert not out.exists()


@pytest.mark.skipif(torch.cuda.is_available(), reason="CUDA is available here")
def test_sample_refuses_cuda_without_cuda(tmp_path, inputs) -> None:
    out = tmp_path / "out"
    proc = sample_probe(tmp_path, inputs, out, "--device", "cuda")
    assert_refused(proc, "relightify.sample", "--device cuda", "CUDA is not available")
    assert not out.exists()


def test_sample_refuses_an_empty_layout_mask(tmp_path, inputs) -> None:
    out = tmp_path / "out"
    proc = sample_probe(tmp_path, inputs, out, "--layout-mask", str(inputs["black"]))
    assert_refused(proc, "relightify.sample", f"--layout-mask {inputs['black']}", "empty")
    assert not out.exists()
