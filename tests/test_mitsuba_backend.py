"""Backend selection: a broken or missing LLVM gives a clear error, never an abort."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

import mitsuba_backend as mb


def _check(env_extra: dict[str, str]) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if not k.startswith(("DRJIT_", "_RELIGHTIFY"))}
    env.pop(mb.ENV_VARIANT, None)
    env.update(env_extra)
    return subprocess.run(
        [sys.executable, "-m", "mitsuba_backend", "--check"],
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def test_missing_llvm_gives_the_fix(tmp_path: Path) -> None:
    proc = _check({mb.ENV_LLVM_SEARCH_PATH: str(tmp_path), mb.ENV_VARIANT: "llvm_ad_rgb"})
    assert proc.returncode == 1, proc.stderr
    assert "no libLLVM" in proc.stderr
    assert "apt-get install -y libllvm19" in proc.stderr


def test_broken_llvm_is_probed_not_trusted(tmp_path: Path) -> None:
    fake = tmp_path / "libLLVM-99.so.1"
    fake.write_bytes(b"not a shared library")
    proc = _check({mb.ENV_LLVM_SEARCH_PATH: str(tmp_path), mb.ENV_VARIANT: "llvm_ad_rgb"})
    assert proc.returncode == 1, proc.stderr
    assert str(fake) in proc.stderr
    assert "apt-get install -y libllvm19" in proc.stderr


def test_user_llvm_that_aborts_drjit_gives_error_not_abort() -> None:
    bad = sorted(Path("/usr/lib/x86_64-linux-gnu").glob("libLLVM-1[56].so*"))
    if not bad:
        pytest.skip("no LLVM 15/16 on this machine")
    proc = _check({"DRJIT_LIBLLVM_PATH": str(bad[0]), mb.ENV_VARIANT: "llvm_ad_rgb"})
    assert proc.returncode == 1, (proc.returncode, proc.stderr)
    assert "does not work with drjit" in proc.stderr


def test_candidates_newest_first(tmp_path: Path) -> None:
    for name in ("libLLVM-14.so.1", "libLLVM.so.19.1", "libLLVM-15.so"):
        (tmp_path / name).write_bytes(b"x")
    (tmp_path / "libLLVM-19.so").symlink_to(tmp_path / "libLLVM.so.19.1")
    names = [p.name for p in mb.llvm_candidates([str(tmp_path)])]
    assert names == ["libLLVM.so.19.1", "libLLVM-15.so", "libLLVM-14.so.1"]


def test_variant_override() -> None:
    proc = _check({mb.ENV_VARIANT: "scalar_rgb"})
    assert proc.returncode == 0, proc.stderr
    assert "scalar_rgb" in proc.stdout


def test_selected_backend_runs_kernels() -> None:
    backend = mb.select_backend()
    mi = mb.load_mitsuba()
    assert mi.variant() == backend.variant
    if backend.variant.startswith("llvm"):
        assert os.environ["DRJIT_LIBLLVM_PATH"] == backend.libllvm
        ok, detail = mb.probe_llvm(backend.libllvm)
        assert ok, detail
