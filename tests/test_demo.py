"""The demo command: writes its files on good input, nothing on bad input."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from datagen.demo import DemoConfig, main, run
from uvmaps.image_io import read_exr


def test_demo_writes_the_render(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    summary = run(DemoConfig(out=out, res=16, spp=2, max_depth=2))
    names = {p.name for p in out.iterdir()}
    assert {"texture.exr", "texture.png", "normals.png", "contact_sheet.png"} <= names
    assert not [n for n in names if n.startswith(".")]  # no temporary files left
    texture = read_exr(out / "texture.exr")
    assert texture.shape == (16, 16, 3) and np.isfinite(texture).all()
    assert (texture > 0).sum() > 0 and summary["face_texels"] > 0


def test_bad_envmap_writes_nothing(tmp_path: Path) -> None:
    broken = tmp_path / "broken.exr"
    broken.write_bytes(b"not an exr")
    out = tmp_path / "demo"
    assert main(["--out", str(out), "--envmap", str(broken), "--res", "8"]) == 2
    assert not out.exists()
