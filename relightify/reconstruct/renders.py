"""The images written for a reconstruction: the renders from the photo's camera
(``render_input_view.png``, ``render_yaw30.png``, ``render_relit.png``), ``preview.png`` and
``turntable.gif`` (views through :mod:`relightify.reconstruct.views`)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from relightify.reconstruct.views import (
    HOLE_GREY,
    relit_render,
    square_camera,
    textured_view,
    turned_camera,
)
from uvmaps.conventions import MAP_CHANNELS

__all__ = ["draw_points", "write_renders"]


def write_renders(
    out: Path, photo, fit, mesh, final: dict, partial_hi, known_hi, region_hi, std, cfg
) -> list[str]:
    """render_input_view.png, render_yaw30.png, render_relit.png (the photo's size, from the
    fitted camera), preview.png and turntable.gif; returns the file names. ``std``: the
    (res, res, 10) standard deviation of the completions, or None for one completion."""
    image = photo.image.astype(np.float32) / 255.0
    centre = mesh.vertices.mean(0).astype(np.float64)
    radius = float(np.linalg.norm(mesh.vertices - centre, axis=1).max())
    names = _photo_camera_renders(out, image, fit.camera, mesh, final, centre, cfg)
    rows = _preview_rows(image, fit, mesh, final, partial_hi, known_hi, region_hi, std, cfg,
                         square_camera(fit.camera, centre, 256, radius), centre)  # fmt: skip
    from uvmaps.figures import image_grid

    image_grid(out / "preview.png", rows, title=f"{photo.path.name}: reconstruction")
    names.append("preview.png")
    if cfg.turntable_frames > 0:
        _turntable(out / "turntable.gif", fit.camera, mesh, final["texture"], centre, radius,
                   cfg.turntable_frames)  # fmt: skip
        names.append("turntable.gif")
    return names


def _photo_camera_renders(out: Path, image, camera, mesh, final: dict, centre, cfg) -> list[str]:
    """The textured views from the fitted camera (over the photo) and turned 30 degrees, and
    the relit render over the photo."""
    from uvmaps.image_io import write_png

    texture = final["texture"]
    input_view = textured_view(mesh, texture, camera, background=image)
    write_png(out / "render_input_view.png", input_view)
    yaw30 = textured_view(mesh, texture, turned_camera(camera, centre, 30.0), 1.0)
    write_png(out / "render_yaw30.png", yaw30)
    relit = relit_render(mesh, final, camera, cfg.relight_envmap, cfg.render_spp, image)
    write_png(out / "render_relit.png", relit)
    return ["render_input_view.png", "render_yaw30.png", "render_relit.png"]


def _preview_rows(
    image, fit, mesh, final: dict, partial_hi, known_hi, region_hi, std, cfg, head, centre
) -> list[dict]:
    """The rows of ``preview.png``: the photo and its fit, the maps, the completions' spread
    (with ``std``) and relit and turned views through ``head``, a square camera on the head."""
    overlay = image.copy()
    fitted = np.asarray(fit.fitted_landmarks)
    detected = np.asarray(fit.detected_landmarks)
    draw_points(overlay, detected, (0.1, 1.0, 0.1))
    draw_points(overlay, fitted, (1.0, 0.2, 0.2))
    texture = final["texture"]
    # The preview's and turntable's views paint the holes through the face dark (the mesh has
    # no eyeballs or mouth interior); render_yaw30.png and render_relit.png keep what is behind
    # them, as the identity evaluation measures them (README).
    thumbs = [relit_render(mesh, final, head, name, cfg.render_spp, holes=HOLE_GREY)
              for name in cfg.preview_envmaps]  # fmt: skip
    shown = region_hi[..., None]
    row1 = {"input": image, "landmarks (green) / fit (red)": overlay,
            "partial texture": np.where(known_hi[..., None], partial_hi, 0.0),
            "completed texture": np.where(shown, texture, 0.0)}  # fmt: skip
    row2 = {"diffuse albedo": np.where(shown, final["diffuse_albedo"], 0.0),
            "specular albedo": np.where(region_hi, final["specular_albedo"][..., 0], 0.0),
            "normals": np.where(shown, final["normals"], 0.0)}  # fmt: skip
    row3: dict = {}
    if std is not None:
        for name, (c0, c1) in MAP_CHANNELS.items():
            s = std[..., c0:c1].mean(-1)
            row3[f"{name} std (x4)"] = np.clip(4.0 * s, 0.0, 1.0)
    row4 = {f"relit: {n}": t for n, t in zip(cfg.preview_envmaps, thumbs, strict=True)}
    row4["textured, 30 deg"] = textured_view(mesh, texture, turned_camera(head, centre, 30.0),
                                              holes=HOLE_GREY)  # fmt: skip
    return [row1, row2, *([row3] if row3 else []), row4]


def _turntable(path: Path, camera, mesh, texture, centre, radius: float, n_frames: int) -> None:
    """The textured head turning from -60 to 60 degrees of yaw and back, as a looping GIF."""
    from PIL import Image

    frames = []
    size = min(256, max(camera.width, camera.height))
    cam = square_camera(camera, centre, size, radius)
    for yaw in np.linspace(-60.0, 60.0, n_frames):
        view = textured_view(mesh, texture, turned_camera(cam, centre, float(yaw)), 1.0,
                             HOLE_GREY)  # fmt: skip
        frames.append(Image.fromarray((np.clip(view, 0, 1) * 255 + 0.5).astype(np.uint8)))
    frames += frames[-2:0:-1]
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=60, loop=0)


def draw_points(
    image: np.ndarray, points: np.ndarray, colour, size_fraction: float = 1 / 300
) -> None:
    """Paint a square of half-width ``size_fraction`` x the image's longer side (at least 1
    pixel) at each (x, y) pixel position inside the image, in place (landmark overlays)."""
    h, w = image.shape[:2]
    half = max(1, round(max(h, w) * size_fraction))
    for x, y in np.asarray(points, np.float64):
        cx, cy = int(x), int(y)
        if 0 <= cx < w and 0 <= cy < h:
            image[max(0, cy - half) : cy + half + 1, max(0, cx - half) : cx + half + 1] = colour
