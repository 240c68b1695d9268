"""``python -m relightify.view DIR``: look at a reconstruction folder (``relightify.reconstruct``)
in an interactive pyvista window: ``mesh.obj`` with ``texture.png`` (the lit appearance of the
photo) or another of its maps (``--map diffuse_albedo``, ``specular_albedo``, ``normals``,
``texture_std``, ...).

The window needs a display ($DISPLAY or $WAYLAND_DISPLAY on Linux); without one the command
says so in one line and exits with 2. ``--screenshot PNG`` renders off-screen instead (EGL or
OSMesa, no display needed) and writes the image, which is how the command is tested.

pyvista (the ``viz`` extra) is imported inside :func:`show` only: Mitsuba must be loaded
before pyvista in a process that uses both, and this module loads neither at import.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path

import tyro

__all__ = ["ViewConfig", "ViewError", "display_problem", "main", "show"]

MESH_FILE = "mesh.obj"


class ViewError(ValueError):
    """A folder or option that cannot be shown; the message names it."""


@dataclass
class ViewConfig:
    """Options of ``python -m relightify.view``."""

    folder: tyro.conf.Positional[Path]
    """A reconstruction folder (holds mesh.obj and the maps as PNG)."""
    map: str = "texture"
    """Which PNG of the folder to put on the mesh (its name without .png)."""
    screenshot: Path | None = None
    """Render off-screen into this PNG instead of opening a window (no display needed)."""
    size: tuple[int, int] = (800, 800)
    """Window or screenshot size in pixels (width, height)."""
    yaw: float = 0.0
    """Degrees the camera turns about the vertical axis from the front view."""


def display_problem(
    environ: dict[str, str] | None = None, platform: str | None = None
) -> str | None:
    """Why no interactive window can open, as one line, or None when one can: on Linux a
    window needs $DISPLAY (X11) or $WAYLAND_DISPLAY; other platforms always have a display."""
    environ = os.environ if environ is None else environ
    platform = sys.platform if platform is None else platform
    if not platform.startswith("linux"):
        return None
    if environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"):
        return None
    return ("no display ($DISPLAY and $WAYLAND_DISPLAY are unset): an interactive window needs "
            "one; use --screenshot PNG to render off-screen, or ssh -X")  # fmt: skip


def _inputs(cfg: ViewConfig) -> tuple[Path, Path]:
    folder = Path(cfg.folder)
    if not folder.is_dir():
        raise ViewError(f"{folder}: not a folder (expected one made by relightify.reconstruct)")
    mesh = folder / MESH_FILE
    if not mesh.is_file():
        raise ViewError(f"{folder}: has no {MESH_FILE} (not a relightify.reconstruct folder?)")
    texture = folder / f"{cfg.map}.png"
    if not texture.is_file():
        have = sorted(
            p.stem for p in folder.glob("*.png") if not p.stem.startswith(("render", "preview"))
        )
        raise ViewError(f"--map {cfg.map}: {texture} does not exist; the folder has {have}")
    if min(cfg.size) < 16:
        raise ViewError(f"--size {cfg.size}: each side must be at least 16 pixels")
    return mesh, texture


def show(cfg: ViewConfig) -> Path | None:
    """Open the window (blocks until it is closed) or, with ``cfg.screenshot``, write the
    off-screen render there and return its path. Raises :class:`ViewError` for a bad folder
    or map, and for a window without a display."""
    mesh_path, texture_path = _inputs(cfg)
    off_screen = cfg.screenshot is not None
    no_display = display_problem()
    if not off_screen and no_display:
        raise ViewError(no_display)
    if off_screen and no_display:
        # Go straight to EGL: VTK would first try X and log a warning about it.
        os.environ.setdefault("VTK_DEFAULT_OPENGL_WINDOW", "vtkEGLRenderWindow")
    import pyvista as pv

    mesh = pv.read(mesh_path)
    if mesh.active_texture_coordinates is None:
        raise ViewError(f"{mesh_path}: has no texture coordinates")
    texture = pv.read_texture(texture_path)
    plotter = pv.Plotter(off_screen=off_screen, window_size=list(cfg.size),
                         title=f"relightify.view: {cfg.folder} ({cfg.map})")  # fmt: skip
    plotter.set_background("white")
    # The maps hold light already (texture) or are data (albedo, normals): no shading on top.
    plotter.add_mesh(mesh, texture=texture, lighting=False)
    # The face looks towards +Z with +Y up (relightify.reconstruct.export).
    plotter.camera_position = "xy"
    plotter.camera.azimuth = cfg.yaw
    plotter.reset_camera()
    if not off_screen:
        plotter.show()
        return None
    out = Path(cfg.screenshot)
    out.parent.mkdir(parents=True, exist_ok=True)
    from uvmaps.image_io import atomic_path

    with atomic_path(out) as tmp:
        plotter.screenshot(str(tmp))
    plotter.close()
    return out


def main(argv: list[str] | None = None) -> int:
    from uvmaps.cli import cli_main

    def report(cfg: ViewConfig, out: Path | None) -> str:
        return f"wrote {out}" if out is not None else f"closed the window of {cfg.folder}"

    return cli_main("relightify.view", ViewConfig, show, report, (ViewError, OSError), argv,
                    __doc__.splitlines()[0])  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
