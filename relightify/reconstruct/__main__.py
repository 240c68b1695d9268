"""``python -m relightify.reconstruct PHOTO [PHOTO ...] --out DIR``: a relightable face from
each photo (``relightify.reconstruct.pipeline`` says what each step does and writes)."""

from __future__ import annotations

import os

# The fit's small linear solves run fastest on one BLAS thread (measured: 0.2 s, against 1.4-3 s
# with OpenBLAS's threads on two busy cores); set before numpy is first imported.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys
from dataclasses import dataclass, field
from pathlib import Path

import tyro

from relightify.reconstruct.pipeline import ReconstructConfig, reconstruct

__all__ = ["main"]


@dataclass
class Command:
    photos: tyro.conf.Positional[list[Path]]
    """Photos, or folders of photos."""
    out: Path = Path("results/reconstruct")
    """Output folder: one sub-folder per photo (and face)."""
    options: tyro.conf.OmitArgPrefixes[ReconstructConfig] = field(default_factory=ReconstructConfig)


def main(argv: list[str] | None = None) -> int:
    cmd = tyro.cli(Command, args=argv, description=__doc__.splitlines()[0])
    try:
        summary = reconstruct(cmd.photos, cmd.out, cmd.options)
    except ValueError as err:
        print(f"relightify.reconstruct: error: {err}", file=sys.stderr)
        return 2
    lines = [f"relightify.reconstruct: {len(summary.written)} face(s) written to {cmd.out}/"]
    for r in summary.written:
        stages = ", ".join(f"{k} {v:.1f} s" for k, v in r.stage_seconds.items())
        lines.append(f"  {r.folder.name}: landmark error {r.landmark_error_px:.2f} px; {stages}")
    if summary.failed:
        lines.append(f"  {len(summary.failed)} photo(s) failed:")
        lines += [f"    {message}" for message in summary.failed.values()]
    print("\n".join(lines))
    return 1 if summary.failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
