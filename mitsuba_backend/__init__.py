"""Choose Mitsuba's variant, and drjit's libLLVM, once, before mitsuba is imported.

drjit 1.5 picks an LLVM on its own (one already in the process, else ``$DRJIT_LIBLLVM_PATH``
with no fallback, else ``libLLVM.so``, else the last ``libLLVM*.so.*`` in the system folders)
and aborts the whole process, uncatchably, on the first kernel with a float min/max when that
LLVM is 15 or 16 (14 it refuses). So every candidate is probed in a subprocess first, newest
version first, and the one that works is pinned through ``DRJIT_LIBLLVM_PATH`` so that drjit
cannot fall back to a broken one.

Order: ``$RELIGHTIFY_MITSUBA_VARIANT`` if set; else ``cuda_ad_rgb`` when a CUDA driver is present
and a probe kernel runs; else ``llvm_ad_rgb`` with the newest libLLVM that passes the probe.
Nothing works: :class:`BackendError`, whose message names the fix.

Use :func:`load_mitsuba` instead of ``import mitsuba`` everywhere in the project.
"""

from __future__ import annotations

import ctypes.util
import glob
import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType

__all__ = [
    "ENV_LLVM_SEARCH_PATH",
    "ENV_VARIANT",
    "Backend",
    "BackendError",
    "llvm_candidates",
    "load_mitsuba",
    "probe_llvm",
    "select_backend",
]

ENV_VARIANT = "RELIGHTIFY_MITSUBA_VARIANT"
"""Force a Mitsuba variant, e.g. ``llvm_ad_rgb``, ``cuda_ad_rgb`` or ``scalar_rgb``."""
ENV_LLVM_SEARCH_PATH = "RELIGHTIFY_LLVM_SEARCH_PATH"
"""Colon-separated folders searched for ``libLLVM*.so*`` instead of the system folders."""
_ENV_CHOSEN = "_RELIGHTIFY_BACKEND"  # set for child processes, so that they skip the probes

DEFAULT_LLVM_DIRS = (
    "/usr/lib/x86_64-linux-gnu",
    "/usr/lib/aarch64-linux-gnu",
    "/usr/lib64",
    "/usr/lib",
    "/usr/local/lib",
    "/usr/lib/llvm-*/lib",
    "/opt/homebrew/opt/llvm/lib",
    "/usr/local/opt/llvm/lib",
)
FIX = (
    "Install a working LLVM (version 17 or newer; 19 is tested): on Debian/Ubuntu run\n"
    "    sudo apt-get install -y libllvm19\n"
    "or point DRJIT_LIBLLVM_PATH at such a libLLVM.so. drjit 1.5 aborts with LLVM 15 and 16\n"
    "and refuses 14. Alternatively set RELIGHTIFY_MITSUBA_VARIANT=scalar_rgb (camera renders\n"
    "only, about 3x slower; the UV bake needs a vectorised variant)."
)
PROBE_TIMEOUT_S = 60.0

# A kernel with float min/max: the operation that LLVM 15/16 cannot select.
_LLVM_PROBE = """
import drjit as dr
from drjit.llvm import Float
x = Float([1.0, 2.0, 3.0])
y = dr.minimum(x, 2.0) + dr.maximum(x, 1.5)
dr.eval(y)
assert [float(v) for v in y] == [2.5, 4.0, 5.0], y
print("ok")
"""
_CUDA_PROBE = """
import drjit as dr
from drjit.cuda import Float
y = dr.minimum(Float([1.0, 3.0]), 2.0)
dr.eval(y)
assert [float(v) for v in y] == [1.0, 2.0]
print("ok")
"""


class BackendError(RuntimeError):
    """No usable Mitsuba backend; the message says what was tried and how to fix it."""


@dataclass(frozen=True)
class Backend:
    variant: str
    libllvm: str | None
    """The libLLVM pinned for drjit (None for CUDA and scalar variants)."""
    reason: str


def _llvm_version(path: Path) -> tuple[int, ...]:
    """Version from a file name such as ``libLLVM-19.so.1`` or ``libLLVM.so.19.1``."""
    numbers = re.findall(r"\d+", path.name.replace("libLLVM", ""))
    return tuple(int(n) for n in numbers) or (0,)


def llvm_candidates(dirs: list[str] | None = None) -> list[Path]:
    """Distinct libLLVM files in ``dirs`` (default: the system folders), newest version first."""
    if dirs is None:
        env = os.environ.get(ENV_LLVM_SEARCH_PATH)
        dirs = env.split(":") if env is not None else list(DEFAULT_LLVM_DIRS)
    found: dict[Path, Path] = {}
    for pattern in dirs:
        for folder in glob.glob(pattern):
            for name in glob.glob(os.path.join(folder, "libLLVM*.so*")):
                path = Path(name)
                real = path.resolve()
                if real.is_file():
                    # Prefer the most descriptive name for the version (the real file's).
                    found.setdefault(real, real)
    return sorted(found, key=_llvm_version, reverse=True)


def _run_probe(code: str, env_extra: dict[str, str]) -> tuple[bool, str]:
    env = dict(os.environ)
    env.update(env_extra)
    env.pop(_ENV_CHOSEN, None)
    try:
        proc = subprocess.run(
            [sys.executable, "-c", code],
            env=env,
            capture_output=True,
            text=True,
            timeout=PROBE_TIMEOUT_S,
        )
    except subprocess.TimeoutExpired:
        return False, f"probe timed out after {PROBE_TIMEOUT_S:.0f} s"
    if proc.returncode == 0 and proc.stdout.strip().endswith("ok"):
        return True, "ok"
    lines = (proc.stderr or proc.stdout).strip().splitlines()
    detail = lines[-1] if lines else ""
    if proc.returncode < 0:
        return False, f"probe killed by signal {-proc.returncode} {detail}".strip()
    return False, f"probe exited {proc.returncode}: {detail}"


def probe_llvm(path: str | os.PathLike) -> tuple[bool, str]:
    """Run a min/max kernel with drjit on this libLLVM in a subprocess: (works, detail)."""
    return _run_probe(_LLVM_PROBE, {"DRJIT_LIBLLVM_PATH": str(path)})


def _cuda_driver_present() -> bool:
    return ctypes.util.find_library("cuda") is not None or bool(
        glob.glob("/usr/lib/*/libcuda.so*") + glob.glob("/usr/lib64/libcuda.so*")
    )


def _loaded_llvm() -> list[str]:
    """libLLVM files already mapped into this process (drjit would use those first)."""
    try:
        maps = Path("/proc/self/maps").read_text()
    except OSError:
        return []
    return sorted({line.split()[-1] for line in maps.splitlines() if "libLLVM" in line})


def _select_llvm() -> tuple[str, str]:
    user = os.environ.get("DRJIT_LIBLLVM_PATH")
    if user:
        ok, detail = probe_llvm(user)
        if not ok:
            raise BackendError(
                f"DRJIT_LIBLLVM_PATH={user} does not work with drjit ({detail}); drjit does not "
                f"fall back from it, so neither do we.\n{FIX}"
            )
        return user, "DRJIT_LIBLLVM_PATH"
    tried = []
    for candidate in llvm_candidates():
        ok, detail = probe_llvm(candidate)
        if ok:
            return str(candidate), "newest libLLVM that passed the probe"
        tried.append(f"  {candidate}: {detail}")
    where = os.environ.get(ENV_LLVM_SEARCH_PATH) or ", ".join(DEFAULT_LLVM_DIRS)
    listing = "\n".join(tried) if tried else f"  no libLLVM*.so* found in {where}"
    raise BackendError(
        f"No usable LLVM for Mitsuba's llvm_ad_rgb variant. Tried:\n{listing}\n{FIX}"
    )


_selected: Backend | None = None


def select_backend() -> Backend:
    """Decide the variant (and pin the LLVM) for this process and its children; cached."""
    global _selected
    if _selected is not None:
        return _selected
    inherited = os.environ.get(_ENV_CHOSEN)
    if inherited:
        variant, _, llvm = inherited.partition("|")
        if llvm:
            os.environ["DRJIT_LIBLLVM_PATH"] = llvm
        _selected = Backend(variant, llvm or None, "inherited from the parent process")
        return _selected

    forced = os.environ.get(ENV_VARIANT)
    if forced:
        variant, reason = forced, f"${ENV_VARIANT}"
    elif _cuda_driver_present() and _run_probe(_CUDA_PROBE, {})[0]:
        variant, reason = "cuda_ad_rgb", "a CUDA GPU passed the probe"
    else:
        variant, reason = "llvm_ad_rgb", "no usable CUDA GPU"

    llvm = None
    if variant.startswith("llvm_"):
        llvm, why = _select_llvm()
        reason = f"{reason}; LLVM {llvm} ({why})"
        already = [p for p in _loaded_llvm() if Path(p).resolve() != Path(llvm).resolve()]
        if already:
            raise BackendError(
                f"another libLLVM is already loaded in this process ({', '.join(already)}), "
                "and drjit would use it instead of the one that works. This happens when "
                "pyvista/VTK (through Mesa) is imported first: call "
                "mitsuba_backend.load_mitsuba() before importing pyvista."
            )
        os.environ["DRJIT_LIBLLVM_PATH"] = llvm
    os.environ[_ENV_CHOSEN] = f"{variant}|{llvm or ''}"
    _selected = Backend(variant, llvm, reason)
    return _selected


def load_mitsuba(variant: str | None = None) -> ModuleType:
    """Import mitsuba with the selected variant set (or ``variant``, if given) and return it."""
    backend = select_backend()
    import mitsuba as mi

    wanted = variant or backend.variant
    if mi.variant() != wanted:
        if wanted not in mi.variants():
            raise BackendError(f"Mitsuba variant {wanted!r} is not available; have {mi.variants()}")
        mi.set_variant(wanted)
    return mi
