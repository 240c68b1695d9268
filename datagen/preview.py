"""``python -m datagen.preview DIR``: a contact sheet of random samples of a dataset.

One row per sample: T (sRGB, as the model sees it), Ad (sRGB), As and N
((n + 1) / 2), with the sample id, its environment map, rotation and exposure. Reads only what
``datagen.render_uv`` wrote; writes ``DIR/preview.png`` (or ``--out``).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from datagen.dataset.pack import pack_sample
from uvmaps.figures import image_grid
from uvmaps.image_io import ImageFileError

__all__ = ["PreviewConfig", "contact_sheet", "main"]


@dataclass
class PreviewConfig:
    dataset: tyro.conf.Positional[Path]
    """Dataset folder (holds manifest.json)."""
    n: int = 6
    """Samples to show."""
    seed: int = 0
    split: str | None = None
    """Only samples of this split (train, val or test)."""
    out: Path | None = None
    """Output PNG (default DIR/preview.png)."""


def contact_sheet(dataset: Path, ids: list[str], records: dict[str, dict], path: Path) -> None:
    rows, labels = [], []
    for sample_id in ids:
        packed, _ = pack_sample(dataset / "samples" / sample_id)
        rows.append([packed[..., 0:3], packed[..., 3:6], packed[..., 6], packed[..., 7:10]])
        r = records[sample_id]
        labels.append(
            f"{sample_id} ({r['split']})\n{Path(r['envmap']).stem}\n"
            f"rot {r['rotation_deg']:.0f}°, exp {r['exposure']:.2f}"
        )
    image_grid(
        path, rows,
        col_titles=("T (camera)", "diffuse albedo", "specular albedo", "normals"),
        row_labels=labels, panel_size=(2.0, 2.15), dpi=110, label_fontsize=7,
    )  # fmt: skip


def _error(message: str) -> int:
    print(f"datagen.preview: error: {message}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(PreviewConfig, args=argv, description=__doc__.splitlines()[0])
    if cfg.n < 1:
        return _error(f"--n must be at least 1, got {cfg.n}")
    out = cfg.out or cfg.dataset / "preview.png"
    if out.is_dir():
        return _error(f"--out {out}: is a folder; give a .png file name")
    manifest_path = cfg.dataset / "manifest.json"
    if not manifest_path.is_file():
        return _error(f"{manifest_path}: no manifest (dataset incomplete?)")
    try:
        manifest = json.loads(manifest_path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as err:
        return _error(f"{manifest_path}: not valid JSON ({type(err).__name__}: {err})")
    samples = manifest.get("samples") if isinstance(manifest, dict) else None
    if not isinstance(samples, list) or not all(
        isinstance(r, dict) and isinstance(r.get("id"), str) for r in samples
    ):
        return _error(f"{manifest_path}: not a dataset manifest (a JSON object with 'samples')")
    records = {r["id"]: r for r in samples}
    ids = sorted(i for i, r in records.items() if cfg.split in (None, r.get("split")))
    if not ids:
        return _error(f"no samples in split {cfg.split!r}")
    rng = np.random.default_rng(cfg.seed)
    chosen = sorted(rng.choice(ids, size=min(cfg.n, len(ids)), replace=False))
    try:
        contact_sheet(cfg.dataset, list(chosen), records, out)
    except (ImageFileError, OSError, KeyError) as err:
        return _error(f"{cfg.dataset}: cannot read a sample ({err})")
    print(f"datagen.preview: {len(chosen)} samples -> {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
