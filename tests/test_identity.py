"""dlib's face descriptors (datagen.face_detect.FaceEmbedder) and evaluation.identity: a photo
is its own person, also mirrored or rescaled, and another person is not; the command measures
a hand-made reconstruction folder whose renders are the photo, its mirror and a blank."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest
from PIL import Image

pytest.importorskip("dlib")

from datagen.face_detect import SAME_PERSON_DISTANCE, FaceEmbedder, embedding_distance
from evaluation.identity import VIEWS, main


@pytest.fixture(scope="module")
def photos():
    import matplotlib.cbook
    import skimage.data

    hopper = matplotlib.cbook.get_sample_data("grace_hopper.jpg", asfileobj=False)
    return {"astronaut": skimage.data.astronaut(),
            "hopper": np.asarray(Image.open(hopper).convert("RGB"))}  # fmt: skip


@pytest.fixture(scope="module")
def embedder():
    return FaceEmbedder()


def test_descriptor_keeps_the_person_and_tells_people_apart(photos, embedder) -> None:
    a = photos["astronaut"]
    ref = embedder.embed(a)
    assert ref.shape == (128,) and np.isfinite(ref).all()
    assert embedding_distance(ref, embedder.embed(a.copy())) < 1e-6
    mirrored = embedder.embed(np.ascontiguousarray(a[:, ::-1]))
    assert embedding_distance(ref, mirrored) < SAME_PERSON_DISTANCE
    smaller = np.asarray(Image.fromarray(a).resize((410, 410), Image.Resampling.LANCZOS))
    assert embedding_distance(ref, embedder.embed(smaller)) < SAME_PERSON_DISTANCE
    other = embedder.embed(photos["hopper"])
    assert embedding_distance(ref, other) > SAME_PERSON_DISTANCE


def test_no_face_gives_none(embedder) -> None:
    assert embedder.embed(np.full((120, 120, 3), 128, np.uint8)) is None


def _fake_reconstruction(folder, photo_path, photo: np.ndarray) -> None:
    folder.mkdir(parents=True)
    (folder / "fit.json").write_text(json.dumps({"photo": str(photo_path)}))
    renders = [photo, np.ascontiguousarray(photo[:, ::-1]), np.full_like(photo, 255)]
    for name, image in zip(VIEWS.values(), renders, strict=True):
        Image.fromarray(image).save(folder / name)


def test_command_measures_reconstruction_folders(photos, tmp_path, capsys) -> None:
    photo_path = tmp_path / "astronaut.png"
    Image.fromarray(photos["astronaut"]).save(photo_path)
    _fake_reconstruction(tmp_path / "recon" / "astronaut", photo_path, photos["astronaut"])
    (tmp_path / "recon" / ".half.partial").mkdir()  # an unfinished folder is skipped
    out = tmp_path / "identity"
    assert main(["--reconstructions", str(tmp_path / "recon"), "--out", str(out)]) == 0
    with open(out / "identity.csv") as f:
        rows = list(csv.DictReader(f))
    assert [r["view"] for r in rows] == list(VIEWS)
    assert {r["photo"] for r in rows} == {"astronaut"}
    by_view = {r["view"]: r for r in rows}
    assert float(by_view["input_view"]["distance"]) < 1e-3
    assert float(by_view["yaw30"]["distance"]) < SAME_PERSON_DISTANCE
    assert by_view["yaw30"]["under_0.6"] == "1"
    assert by_view["relit"]["distance"] == "" and by_view["relit"]["under_0.6"] == "0"
    table = (out / "table.md").read_text()
    assert "| input_view | 1 | 1 |" in table and "no face" in table
    assert Image.open(out / "identity_hist.png").size[0] > 100
    assert "wrote" in capsys.readouterr().out


def test_command_errors_are_one_line(tmp_path, capsys) -> None:
    assert main(["--out", str(tmp_path / "o")]) == 2
    assert "--reconstructions" in capsys.readouterr().err
    (tmp_path / "empty").mkdir()
    assert main(["--reconstructions", str(tmp_path / "empty"), "--out", str(tmp_path)]) == 2
    assert "no sub-folder holds a fit.json" in capsys.readouterr().err
    folder = tmp_path / "gone"
    _fake_reconstruction(folder, tmp_path / "missing.png", np.zeros((8, 8, 3), np.uint8))
    assert main(["--reconstructions", str(folder), "--out", str(tmp_path / "o")]) == 2
    assert "missing.png does not exist" in capsys.readouterr().err
