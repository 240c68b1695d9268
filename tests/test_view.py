"""relightify.view: an off-screen screenshot of a small reconstruction folder (the face
model's mesh written by relightify.reconstruct.export, flat-coloured maps) shows the map's
colour where the face is, and without a display the window path fails in one line."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from relightify.view import ViewConfig, ViewError, display_problem, show

pytest.importorskip("pyvista")

RED = (220, 30, 30)
BLUE = (30, 30, 220)


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    from datagen.face_model import FaceModel
    from relightify.reconstruct.export import write_obj
    from relightify.reconstruct.texels import face_submesh

    out = tmp_path_factory.mktemp("reconstruction")
    mesh = face_submesh(FaceModel.default().mesh())
    files = {}
    for name, colour in {"texture": RED, "diffuse_albedo": BLUE, "specular_albedo": RED,
                         "normals": (128, 128, 255)}.items():  # fmt: skip
        Image.new("RGB", (32, 32), colour).save(out / f"{name}.png")
        files[name] = out / f"{name}.png"
    write_obj(out, mesh, files)
    return out


def _centre_colour(path) -> np.ndarray:
    image = np.asarray(Image.open(path).convert("RGB")).astype(int)
    h, w = image.shape[:2]
    return image[h // 2 - 4 : h // 2 + 4, w // 2 - 4 : w // 2 + 4].reshape(-1, 3).mean(0)


@pytest.mark.parametrize(("name", "colour"), [("texture", RED), ("diffuse_albedo", BLUE)])
def test_screenshot_shows_the_map_on_the_face(folder, tmp_path, name, colour) -> None:
    out = show(ViewConfig(folder, map=name, screenshot=tmp_path / "shot.png", size=(160, 120)))
    image = np.asarray(Image.open(out).convert("RGB")).astype(int)
    assert image.shape == (120, 160, 3)
    white = (image > 245).all(-1)
    assert 0.05 < 1 - white.mean() < 0.95  # the face, and background around it
    # Unlit: the middle of the face is the map's colour.
    assert np.abs(_centre_colour(out) - colour).max() < 20, _centre_colour(out)


def test_bad_folder_and_map_are_named(folder, tmp_path) -> None:
    with pytest.raises(ViewError, match=r"no mesh\.obj"):
        show(ViewConfig(tmp_path, screenshot=tmp_path / "x.png"))
    with pytest.raises(ViewError, match=r"--map shiny.*texture"):
        show(ViewConfig(folder, map="shiny", screenshot=tmp_path / "x.png"))


def test_display_problem_follows_the_environment() -> None:
    assert display_problem({}, "linux") is not None
    assert display_problem({"DISPLAY": ":0"}, "linux") is None
    assert display_problem({"WAYLAND_DISPLAY": "wayland-0"}, "linux") is None
    assert display_problem({}, "darwin") is None


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="the check is Linux's")
def test_window_without_a_display_fails_in_one_line(folder) -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    done = subprocess.run([sys.executable, "-m", "relightify.view", str(folder)], env=env,
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and "no display" in lines[0] and "--screenshot" in lines[0]
    assert "Traceback" not in done.stderr
