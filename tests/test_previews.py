"""The preview commands write their contact sheets (and refuse bad input)."""

from __future__ import annotations

import json
from pathlib import Path

from datagen import preview, preview_faces
from uvmaps.image_io import read_png


def test_preview_faces(tmp_path: Path) -> None:
    out = tmp_path / "faces"
    assert preview_faces.main(["--out", str(out), "--n", "2", "--res", "16", "--spp", "2"]) == 0
    sheet = read_png(out / "faces.png")
    assert sheet.shape[0] > 100 and sheet.std() > 0.05  # a picture, not a blank page
    records = json.loads((out / "faces.json").read_text())
    assert [r["name"] for r in records] == ["face_00", "face_01"]


def test_preview_faces_bad_envmap(tmp_path: Path) -> None:
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"nope")
    assert preview_faces.main(["--out", str(tmp_path / "o"), "--envmap", str(bad)]) == 2
    assert not (tmp_path / "o").exists()


def test_dataset_preview_needs_a_manifest(tmp_path: Path) -> None:
    assert preview.main([str(tmp_path)]) == 2
