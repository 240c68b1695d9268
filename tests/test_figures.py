"""``uvmaps.figures.image_grid``: size, grey panels, errors that name the panel, atomic writes."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from uvmaps.figures import image_grid
from uvmaps.image_io import read_png


def _rgb(value, size=16):
    return np.full((size, size, 3), value, np.float32)


def test_grid_size_is_figsize_times_dpi(tmp_path):
    rows = [[_rgb(0.2), _rgb(0.8), np.zeros((16, 16))], [_rgb(0.5), None, _rgb(1.0)]]
    path = image_grid(
        tmp_path / "grid.png", rows, col_titles=("a", "b", "c"), row_labels=("one", "two"),
        panel_size=(1.5, 1.2), dpi=80, title="a grid",
    )  # fmt: skip
    assert path == tmp_path / "grid.png" and path.is_file()
    image = read_png(path)
    # figsize = (1.5 * 3 columns, 1.2 * 2 rows) inches at 80 dpi
    assert image.shape[:2] == (round(1.2 * 2 * 80), round(1.5 * 3 * 80))
    assert image.std() > 0.05
    assert [p.name for p in tmp_path.iterdir()] == ["grid.png"]


def test_dict_rows_may_be_ragged(tmp_path):
    rows = [{"x": _rgb(0.1), "y": _rgb(0.9)}, {"z": _rgb(0.4)}]
    image = read_png(image_grid(tmp_path / "g.png", rows, panel_size=(2.0, 1.0), dpi=50))
    assert image.shape[:2] == (100, 200)


def test_same_input_same_bytes(tmp_path):
    rows = [{"t": _rgb(0.3), "s": np.linspace(0, 1, 64).reshape(8, 8)}]
    one = image_grid(tmp_path / "1.png", rows).read_bytes()
    assert one == image_grid(tmp_path / "2.png", rows).read_bytes()
    assert b"matplotlib" not in one  # no version stamp in the file


@pytest.mark.parametrize("shape", [(32, 32), (32, 32, 1)])
def test_one_channel_panel_is_grey(tmp_path, shape):
    # A single panel filling the figure: its centre pixel is the panel's centre.
    panel = np.full(shape, 0.3, np.float32)
    image = read_png(image_grid(tmp_path / "g.png", [[panel]], panel_size=(2.0, 2.0), dpi=100))
    r, g, b = image[image.shape[0] // 2, image.shape[1] // 2, :3]
    assert r == g == b
    assert abs(r - 0.3) < 0.02


def test_colour_panel_keeps_colour(tmp_path):
    panel = np.zeros((32, 32, 3), np.float32)
    panel[..., 0] = 1.0
    image = read_png(image_grid(tmp_path / "g.png", [[panel]], panel_size=(2.0, 2.0)))
    assert np.allclose(image[100, 100, :3], [1.0, 0.0, 0.0], atol=0.02)


@pytest.mark.parametrize(
    ("rows", "named"),
    [
        ([{"texture": _rgb(0.5), "normals": np.zeros((8, 8, 2))}], "'normals' (row 0, column 1)"),
        ([[_rgb(0.5)], [_rgb(0.5), np.zeros((4, 4, 4))]], "(row 1, column 1)"),
        ([[np.zeros(8)]], "(row 0, column 0)"),
    ],
)
def test_bad_panel_shape_names_the_panel_and_leaves_nothing(tmp_path, rows, named):
    with pytest.raises(ValueError, match="panel") as err:
        image_grid(tmp_path / "sheet.png", rows)
    assert named in str(err.value)
    assert list(tmp_path.iterdir()) == []


def test_no_temp_file_when_saving_fails(tmp_path, monkeypatch):
    import matplotlib.figure

    def broken(self, *args, **kwargs):
        raise RuntimeError("disk full")

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", broken)
    with pytest.raises(RuntimeError, match="disk full"):
        image_grid(tmp_path / "sheet.png", [[_rgb(0.5)]])
    assert list(tmp_path.iterdir()) == []


def test_bad_labels(tmp_path):
    with pytest.raises(ValueError, match="row_labels"):
        image_grid(tmp_path / "g.png", [[_rgb(0.5)]], row_labels=("a", "b"))
    with pytest.raises(ValueError, match="col_titles"):
        image_grid(tmp_path / "g.png", [{"t": _rgb(0.5)}], col_titles=("a",))
    with pytest.raises(ValueError, match="non-empty"):
        image_grid(tmp_path / "g.png", [])
    assert list(tmp_path.iterdir()) == []


def test_uvmaps_imports_no_mitsuba_or_torch():
    import subprocess

    code = (
        "import sys, uvmaps.figures, uvmaps.conventions, uvmaps.image_io;"
        "bad = [m for m in ('mitsuba', 'torch', 'drjit') if m in sys.modules];"
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)
