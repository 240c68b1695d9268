"""``python -m datagen.demo``: a UV-space render of a default face under a shipped map.

Writes, into ``--out``: ``texture.exr`` (linear radiance T), ``texture.png`` (T as a camera
records it: auto-exposed, sRGB), ``diffuse_albedo.png``, ``specular_albedo.png``,
``normals.png``, ``face_mask.png``, ``contact_sheet.png`` and ``config.json``. Inputs are all
checked before anything is written, and every file is written atomically.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datagen.default_faces import FaceGenerator, skin_maps
from datagen.uv_bake import BakeSettings, render_uv
from datagen.uv_raster import rasterize_uv
from envmaps.io import EnvmapError, list_envmaps, read_envmap
from envmaps.latlong import normalise_exposure
from uvmaps.cli import cli_main, config_fields, write_record
from uvmaps.conventions import camera_encode, linear_to_srgb
from uvmaps.figures import image_grid
from uvmaps.image_io import write_exr, write_png

__all__ = ["DemoConfig", "main"]

DEFAULT_ENVMAPS = Path(__file__).resolve().parents[1] / "envmaps"


@dataclass
class DemoConfig:
    out: Path = Path("out/demo")
    """Output folder."""
    envmap: Path | None = None
    """An environment map file; default: the first map in envmaps/."""
    res: int = 256
    """UV size (square)."""
    spp: int = 64
    """Path-traced samples per texel."""
    max_depth: int = 4
    """Longest light path, as Mitsuba's ``max_depth`` counts it."""
    rotation_deg: float = 0.0
    """Rotation of the environment map about the vertical axis, in degrees."""
    seed: int = 0
    """Seed of the face and of the renderer's samples."""


def run(cfg: DemoConfig) -> dict:
    if cfg.res < 1:
        raise ValueError(f"--res must be a positive integer, got {cfg.res}")
    env_path = cfg.envmap or list_envmaps(DEFAULT_ENVMAPS)[0]
    envmap = normalise_exposure(read_envmap(env_path))
    face = FaceGenerator(cfg.res).generate(np.random.default_rng(cfg.seed), name="demo")
    mesh, maps = face.subject.mesh, skin_maps(face.subject)
    raster = rasterize_uv(mesh, cfg.res)
    t0 = time.perf_counter()
    settings = BakeSettings(spp=cfg.spp, max_depth=cfg.max_depth, seed=cfg.seed)
    texture = render_uv(
        mesh, maps, envmap, rotation_deg=cfg.rotation_deg, settings=settings, raster=raster
    )
    seconds = time.perf_counter() - t0
    shown = camera_encode(texture)

    out = cfg.out
    write_exr(out / "texture.exr", texture)
    write_png(out / "texture.png", shown)
    write_png(out / "diffuse_albedo.png", linear_to_srgb(maps.diffuse_albedo))
    write_png(out / "specular_albedo.png", maps.specular_albedo)
    write_png(out / "normals.png", (maps.normals + 1) / 2)
    write_png(out / "face_mask.png", raster.face_mask.astype(np.float32))
    panels = {
        "T (camera)": shown,
        "diffuse albedo": linear_to_srgb(maps.diffuse_albedo),
        "specular albedo": maps.specular_albedo[..., 0],
        "normals": (maps.normals + 1) / 2,
    }
    image_grid(out / "contact_sheet.png", [panels], panel_size=(3.0, 3.3))
    summary = {
        "config": config_fields(cfg),
        "envmap": str(env_path),
        "bake_seconds": round(seconds, 3),
        "face_texels": int(raster.face_mask.sum()),
    }
    write_record(out / "config.json", summary)
    return summary


def _report(cfg: DemoConfig, summary: dict) -> str:
    return (
        f"baked {summary['face_texels']} texels at {cfg.spp} spp in "
        f"{summary['bake_seconds']} s under {summary['envmap']}; wrote {cfg.out}/"
    )


def main(argv: list[str] | None = None) -> int:
    return cli_main("datagen.demo", DemoConfig, run, _report, (EnvmapError, ValueError), argv)


if __name__ == "__main__":
    raise SystemExit(main())
