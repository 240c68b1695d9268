"""``python -m datagen.preview_faces --out DIR``: a contact sheet of generated default faces.

One row per subject: diffuse albedo (sRGB), specular albedo, normals ((n + 1) / 2), the face
mask, the UV bake and a three-quarter camera render under a shipped environment map, with the
subject's ITA and skin-tone class. ``--retone-ita`` first re-tones every face to one skin tone
the way the dataset's skin-tone augmentation does (:func:`datagen.skin_tone.match_skin_tone`).
Writes ``DIR/faces.png`` and ``DIR/faces.json`` (the subjects' parameters), and
``DIR/faces_sheet.png``: four faces a row, each a 2 x 2 block (albedo, specular albedo /
normals, render), labelled with sex, age, ITA and beard, then the unwrapped textures of the
``--photos`` (folders of ``python -m relightify.reconstruct``: its ``texture.png`` where
``known_mask.png`` says the photo saw the texel, grey elsewhere).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from datagen.camera import Camera, render_camera
from datagen.default_faces import FaceGenerator, skin_maps
from datagen.skin_spectral import SkinTone, ita_class, melanin_for_ita
from datagen.skin_tone import match_skin_tone
from datagen.uv_bake import BakeSettings, UVBaker
from datagen.uv_raster import rasterize_uv
from envmaps.io import EnvmapError, read_envmap
from envmaps.latlong import normalise_exposure
from uvmaps.cli import cli_main
from uvmaps.conventions import camera_encode, linear_to_srgb
from uvmaps.figures import image_grid
from uvmaps.image_io import atomic_path

__all__ = ["PreviewFacesConfig", "main"]

DEFAULT_ENVMAP = Path(__file__).resolve().parents[1] / "envmaps" / "studio_3point.exr"


@dataclass
class PreviewFacesConfig:
    out: Path = Path("out/faces")
    """Output folder."""
    n: int = 6
    """Subjects to generate."""
    seed: int = 0
    res: int = 256
    """UV size of the maps."""
    envmap: Path = DEFAULT_ENVMAP
    """Environment map of the renders."""
    spp: int = 64
    retone_ita: float | None = None
    """Re-tone every face to this ITA (degrees; haemoglobin 2 %) by histogram matching, as the
    dataset's skin-tone augmentation does; unset: the faces as generated."""
    photos: tuple[Path, ...] = ()
    """Reconstruction folders (``python -m relightify.reconstruct``) whose unwrapped textures
    close the sheet, for comparison with the generated faces."""


SHEET_COLUMNS = 4
_UNSEEN = 0.5  # grey of the texels a photo did not see


def _resize(image: np.ndarray, size: int) -> np.ndarray:
    """Area-average (down) or nearest (up) an (H, W, C) image to (size, size, C)."""
    h = image.shape[0]
    if h % size == 0:
        k = h // size
        return image.reshape(size, k, size, k, -1).mean(axis=(1, 3))
    idx = np.minimum((np.arange(size) + 0.5) * h / size, h - 1).astype(np.int64)
    return image[np.ix_(idx, idx)]


def photo_texture(folder: Path, size: int) -> np.ndarray:
    """A reconstruction's unwrapped texture (size, size, 3) sRGB: its texture where the photo
    saw the texel (known_mask.png), grey elsewhere."""
    from uvmaps.image_io import read_png

    for name in ("texture.png", "known_mask.png"):
        if not (folder / name).is_file():
            raise ValueError(f"{folder / name}: missing (a relightify.reconstruct folder?)")
    texture = read_png(folder / "texture.png")[..., :3].astype(np.float64)
    known = read_png(folder / "known_mask.png")[..., :1] > 0.5
    if known.shape[:2] != texture.shape[:2]:
        known = _resize(known.astype(np.float64), texture.shape[0]) > 0.5
    shown = np.where(known, texture, _UNSEEN)
    return np.clip(_resize(shown, size), 0.0, 1.0)


def _mosaic(row: dict) -> np.ndarray:
    grey = lambda x: np.repeat(np.clip(x, 0, 1)[..., None], 3, -1)  # noqa: E731
    top = np.concatenate([row["ad"], grey(row["as"] / max(row["as"].max(), 1e-6))], 1)
    bottom = np.concatenate([row["n"], row["render"]], 1)
    return np.concatenate([top, bottom], 0)


def _sheet(cfg: PreviewFacesConfig, rows: list[dict], records: list[dict]) -> Path:
    cells = []
    for row, rec in zip(rows, records, strict=True):
        p = rec["reflectance"]
        sex = "M" if p["sex"] == "male" else "F"
        label = (
            f"{row['name']} {sex} {p['age_years']:.0f}y\nITA {row['ita']:.0f}° {p['beard_style']}"
        )
        cells.append((label, _mosaic(row)))
    size = 2 * cfg.res
    for folder in cfg.photos:
        cells.append(
            (f"photo: {Path(folder).name}\nunwrapped texture", photo_texture(Path(folder), size))
        )
    grid = [dict(cells[i : i + SHEET_COLUMNS]) for i in range(0, len(cells), SHEET_COLUMNS)]
    return image_grid(cfg.out / "faces_sheet.png", grid, panel_size=(2.6, 2.9),
                      title=f"{cfg.n} generated faces at {cfg.res} texels: albedo, specular / "
                      "normals, render")  # fmt: skip


def _camera(res: int) -> Camera:
    return Camera.look_at((0.22, 0.05, 0.5), (0.0, -0.02, 0.0), fov_x_deg=28, width=res,
                          height=res)  # fmt: skip


def run(cfg: PreviewFacesConfig) -> Path:
    if cfg.n < 1 or cfg.res < 8 or cfg.spp < 1:
        raise ValueError("--n and --spp must be positive and --res at least 8")
    for folder in cfg.photos:
        photo_texture(Path(folder), 8)  # refuse a bad folder before any work
    env = normalise_exposure(read_envmap(cfg.envmap))
    generator = FaceGenerator(cfg.res)
    rows, records, baker = [], [], None
    for i in tqdm(range(cfg.n), desc="faces", unit="face"):
        # Each face from its own stream, so that face i does not depend on the ones before it.
        rng = np.random.default_rng([cfg.seed, i])
        face = generator.generate(rng, name=f"face_{i:02d}")
        s, maps = face.subject, skin_maps(face.subject)
        raster = rasterize_uv(s.mesh, cfg.res)
        ita = face.reflectance.ita
        if cfg.retone_ita is not None:
            tone = SkinTone(float(melanin_for_ita(cfg.retone_ita, 0.02)), 0.02)
            hair = face.reflectance.hair_cover
            match = match_skin_tone(s.diffuse_albedo, raster.covered, tone, hair=hair)
            s.diffuse_albedo, ita = match.albedo, match.ita_after
            maps = skin_maps(s)
        mask = raster.covered & s.face_mask  # the sample mask of the dataset
        if baker is None:
            baker = UVBaker(s.mesh, maps, env, raster=raster)
        else:
            baker.set_subject(s.mesh, maps, raster)
        bake = baker.bake(BakeSettings(spp=cfg.spp, seed=i))
        shown = camera_encode(bake)
        render = render_camera(s.mesh, maps, env, _camera(cfg.res), spp=cfg.spp, seed=i)
        rows.append({
            "name": s.name, "ita": ita, "class": ita_class(ita),
            "ad": linear_to_srgb(s.diffuse_albedo), "as": s.specular_albedo[..., 0],
            "n": (s.normals + 1) / 2, "mask": mask.astype(np.float32), "bake": shown,
            "render": camera_encode(render.image),
        })  # fmt: skip
        records.append({"name": s.name, "ita": ita,
                        "reflectance": face.reflectance.params.to_dict()})  # fmt: skip
    image_grid(
        cfg.out / "faces.png",
        [[row[key] for key in ("ad", "as", "n", "mask", "bake", "render")] for row in rows],
        col_titles=(
            "diffuse albedo",
            "specular albedo",
            "normals",
            "face mask",
            "UV bake",
            "render",
        ),
        row_labels=[f"{row['name']}\nITA {row['ita']:.0f}°\n{row['class']}" for row in rows],
        panel_size=(2.0, 2.1),
    )
    _sheet(cfg, rows, records)
    with atomic_path(cfg.out / "faces.json") as tmp:
        tmp.write_text(json.dumps(records, indent=1))
    return cfg.out / "faces.png"


def main(argv: list[str] | None = None) -> int:
    return cli_main(
        "datagen.preview_faces", PreviewFacesConfig, run,
        lambda cfg, path: f"{cfg.n} faces -> {path}", (EnvmapError, ValueError), argv,
        __doc__.splitlines()[0],
    )  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
