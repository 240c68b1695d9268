"""The preview commands write their contact sheets (and refuse bad input)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from datagen import preview, preview_faces
from uvmaps.image_io import read_png


def test_preview_faces(tmp_path: Path) -> None:
    out = tmp_path / "faces"
    assert preview_faces.main(["--out", str(out), "--n", "2", "--res", "16", "--spp", "2"]) == 0
    sheet = read_png(out / "faces.png")
    assert sheet.shape[0] > 100 and sheet.std() > 0.05  # a picture, not a blank page
    records = json.loads((out / "faces.json").read_text())
    assert [r["name"] for r in records] == ["face_00", "face_01"]


def test_the_sheet_shows_a_photo_s_texture_where_it_was_seen_and_grey_elsewhere(
    tmp_path: Path,
) -> None:
    """photo_texture: the reconstruction's texture on its known texels, grey on the others,
    area-averaged to the sheet's size; the sheet is written beside faces.png; a folder without
    the files is refused before any face is made."""
    from uvmaps.image_io import read_png, write_png

    photo = tmp_path / "photo"
    photo.mkdir()
    rng = np.random.default_rng(0)
    texture = rng.random((32, 32, 3))
    known = np.zeros((32, 32))
    known[:, :16] = 1.0
    write_png(photo / "texture.png", texture)
    write_png(photo / "known_mask.png", known)
    shown = preview_faces.photo_texture(photo, 16)
    stored = read_png(photo / "texture.png")[..., :3]
    expected = stored[:, :16].reshape(16, 2, 8, 2, 3).mean((1, 3))
    np.testing.assert_allclose(shown[:, :8], expected, atol=1e-6)
    np.testing.assert_allclose(shown[:, 8:], 0.5)
    out = tmp_path / "o"
    args = ["--out", str(out), "--n", "2", "--res", "16", "--spp", "2", "--photos", str(photo)]
    assert preview_faces.main(args) == 0
    assert (out / "faces_sheet.png").is_file()
    assert preview_faces.main([*args[:-1], str(tmp_path / "none")]) == 2


def test_preview_faces_bad_envmap(tmp_path: Path) -> None:
    bad = tmp_path / "bad.exr"
    bad.write_bytes(b"nope")
    assert preview_faces.main(["--out", str(tmp_path / "o"), "--envmap", str(bad)]) == 2
    assert not (tmp_path / "o").exists()


def test_dataset_preview_needs_a_manifest(tmp_path: Path) -> None:
    assert preview.main([str(tmp_path)]) == 2
