"""The shape every command's ``main`` shares: parse one typed config with tyro, run it, print
one line; a known error becomes one ``<command>: error: ...`` line on stderr and exit code 2
(no traceback)."""

from __future__ import annotations

import json
import shlex
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = [
    "cli_main",
    "config_fields",
    "environment",
    "invocation",
    "jsonable",
    "table_main",
    "write_config",
    "write_record",
]

_command: list[str] | None = None  # the command line cli_main is running, for invocation()

RECORDED_PACKAGES = ("numpy", "scipy", "scikit-image", "torch", "mitsuba", "drjit", "OpenEXR",
                     "colour-science", "trimesh", "diffusers")  # fmt: skip
"""The installed distributions whose versions an artefact's ``config.json`` records: those
whose numerics its figures rest on (the set-up installs them unpinned from the registry, so
two machines may differ; a rebuilt figure that moves in the last digit can be told apart from
a changed result)."""


def invocation() -> dict[str, str]:
    """What made an artefact: ``{"command": "python -m <command> <args>", "commit": <git
    commit of this checkout, + "-dirty" with uncommitted changes>}`` (the command is the one
    ``cli_main`` is running; "unknown" outside it or outside git)."""
    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"],
                                capture_output=True, text=True, check=True,
                                timeout=10).stdout.strip()  # fmt: skip
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain",
                                "--untracked-files=no"], capture_output=True, text=True,
                               check=True, timeout=10).stdout.strip()  # fmt: skip
        commit += "-dirty" if dirty else ""
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    command = shlex.join(["python", "-m", *_command]) if _command else "unknown"
    return {"command": command, "commit": commit}


def environment() -> dict:
    """``{"python": "3.x.y", "packages": {name: version or None (not installed)}}`` for
    ``RECORDED_PACKAGES``, read from the installed distributions' metadata (nothing is
    imported)."""
    import platform
    from importlib.metadata import PackageNotFoundError, version

    packages: dict[str, str | None] = {}
    for name in RECORDED_PACKAGES:
        try:
            packages[name] = version(name)
        except PackageNotFoundError:
            packages[name] = None
    return {"python": platform.python_version(), "packages": packages}


def jsonable(value):
    """A config value as JSON: paths as strings, tuples, lists and sets as lists, dicts by value
    (recursively); anything else as it is."""
    if isinstance(value, Path):
        return str(value)
    if isinstance(value, dict):
        return {str(k): jsonable(v) for k, v in value.items()}
    if isinstance(value, (tuple, list, set, frozenset)):
        return [jsonable(v) for v in value]
    return value


def config_fields(cfg) -> dict:
    """The dataclass ``cfg``'s fields as ``write_record``'s records hold them under ``"config"``:
    paths as strings, every other value as it is."""
    from dataclasses import asdict

    return {k: str(v) if isinstance(v, Path) else v for k, v in asdict(cfg).items()}


def write_record(path: Path, record: dict) -> None:
    """``record`` as JSON (indent 2) at ``path``, written atomically: the ``config.json`` of
    ``datagen.demo`` and ``relightify.sample``."""
    from uvmaps.image_io import atomic_path

    with atomic_path(Path(path)) as tmp:
        tmp.write_text(json.dumps(record, indent=2))


def write_config(path: Path, cfg, **extra) -> dict:
    """``path`` (a config.json) written atomically: the dataclass ``cfg``'s fields, then
    ``extra``, then ``invocation()`` (command and commit) and ``environment()`` (the Python and
    package versions). Returns the record."""
    from dataclasses import asdict

    from uvmaps.image_io import atomic_path

    record = jsonable({**asdict(cfg), **extra, **invocation(), "environment": environment()})
    with atomic_path(Path(path)) as tmp:
        tmp.write_text(json.dumps(record, indent=1, default=str) + "\n")
    return record


def cli_main(
    name: str,
    config_type: type,
    run: Callable[[Any], Any],
    report: Callable[[Any, Any], str],
    errors: tuple[type[BaseException], ...],
    argv: list[str] | None = None,
    description: str | None = None,
) -> int:
    """Parse ``argv`` into ``config_type``, call ``run(cfg)``, print ``name: report(cfg,
    result)``; return 0, or 2 after printing the message of one of ``errors``."""
    import tyro

    global _command
    _command = [name, *(sys.argv[1:] if argv is None else argv)]
    cfg = tyro.cli(config_type, args=argv, description=description)
    try:
        result = run(cfg)
    except errors as err:
        print(f"{name}: error: {err}", file=sys.stderr)
        return 2
    print(f"{name}: {report(cfg, result)}")
    return 0


def table_main(
    name: str,
    config_type: type,
    run: Callable[[Any], Path],
    errors: tuple[type[BaseException], ...],
    argv: list[str] | None = None,
    description: str | None = None,
) -> int:
    """``cli_main`` for a command whose ``run(cfg)`` returns its output folder: prints the
    folder's ``table.md``, then ``name: wrote <folder>/``."""

    def show(cfg) -> Path:
        out = run(cfg)
        print((Path(out) / "table.md").read_text())
        return out

    return cli_main(name, config_type, show, lambda _c, out: f"wrote {out}/", errors, argv,
                    description)  # fmt: skip
