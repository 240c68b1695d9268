"""The dataset's inputs, read and validated before anything is written (errors name the file)."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np

from datagen.dataset.config import DatasetError, RenderUVConfig
from datagen.subjects import Subject, list_subjects, load_subject
from envmaps.io import EnvmapError, list_envmaps, read_envmap
from envmaps.latlong import mean_radiance

__all__ = [
    "MIN_MEAN_RADIANCE",
    "byo_subject",
    "envmap_file",
    "generated_envmaps_folder",
    "head_front",
    "load_envmaps",
    "load_generated_envmaps",
    "load_given_envmaps",
    "make_generated_envmaps",
    "subject_names",
]

MIN_MEAN_RADIANCE = 1e-12
"""A map darker than this (mean radiance) cannot be normalised: it is refused as black."""


def load_envmaps(folder: Path) -> dict[str, np.ndarray]:
    """Every map of the folder, read and validated (errors name the file); black maps refused."""
    maps = {}
    for path in list_envmaps(folder):
        env = read_envmap(path)
        mean = mean_radiance(env)
        if not mean > MIN_MEAN_RADIANCE:
            raise EnvmapError(
                f"{path}: the map is black (mean radiance {mean:.3g}); it cannot be normalised "
                "to mean radiance 1 and would light nothing"
            )
        maps[path.name] = env
    return maps


GENERATED_FOLDER = "envmaps_generated"
"""The folder (inside --out) of the maps --generated-envmaps makes."""
_GENERATED_STAMP = "generated.json"


def generated_envmaps_folder(cfg: RenderUVConfig) -> Path:
    return Path(cfg.out) / GENERATED_FOLDER


def make_generated_envmaps(cfg: RenderUVConfig, progress: bool = True) -> Path | None:
    """Make (once) the --generated-envmaps maps in OUT/envmaps_generated/, seeded by --seed.

    Written into a temporary folder and renamed when complete, with a stamp of what made them;
    a folder whose stamp differs from the config is refused. Returns the folder (None with
    --generated-envmaps 0)."""
    if cfg.generated_envmaps == 0:
        return None
    from envmaps.generate import GenerateConfig, generate

    folder = generated_envmaps_folder(cfg)
    want = {"random": cfg.generated_envmaps, "res": cfg.generated_envmap_res, "seed": cfg.seed}
    stamp = folder / _GENERATED_STAMP
    if folder.exists():
        try:
            have = json.loads(stamp.read_text())
        except (OSError, ValueError):
            have = None
        if have != want:
            raise DatasetError(
                f"{folder}: holds maps made with {have}, not {want} (--generated-envmaps, "
                "--generated-envmap-res, --seed); remove the folder or use another --out"
            )
        return folder
    folder.parent.mkdir(parents=True, exist_ok=True)
    tmp = folder.parent / f".tmp-{GENERATED_FOLDER}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    config = GenerateConfig(out=tmp, res=cfg.generated_envmap_res, seed=cfg.seed,
                            random=cfg.generated_envmaps)  # fmt: skip
    generate(config, progress="envmaps" if progress else "")
    (tmp / _GENERATED_STAMP).write_text(json.dumps(want))
    try:
        tmp.rename(folder)
    except OSError:  # another shard finished first: keep its maps (the same bytes)
        shutil.rmtree(tmp, ignore_errors=True)
    return folder


def load_given_envmaps(cfg: RenderUVConfig) -> tuple[dict[str, np.ndarray], list[str]]:
    """The maps of --envmaps and of --train-envmaps (one dict), and the names of the latter."""
    maps = load_envmaps(cfg.envmaps)
    if cfg.train_envmaps is None:
        return maps, []
    if Path(cfg.train_envmaps).resolve() == Path(cfg.envmaps).resolve():
        raise DatasetError(f"--train-envmaps {cfg.train_envmaps} is the --envmaps folder")
    extra = load_envmaps(cfg.train_envmaps)
    both = sorted(set(maps) & set(extra))
    if both:
        raise DatasetError(
            f"--train-envmaps {cfg.train_envmaps}: {len(both)} file name(s) also in "
            f"--envmaps {cfg.envmaps} (first: {both[0]}); a sample names its map by file name"
        )
    return {**maps, **extra}, sorted(extra)


def load_generated_envmaps(cfg: RenderUVConfig, given: dict) -> dict[str, np.ndarray]:
    """The generated maps (none with --generated-envmaps 0), refused when a name is also one of
    ``given`` (:func:`load_given_envmaps`): a sample names its map by file name."""
    if cfg.generated_envmaps == 0:
        return {}
    generated = load_envmaps(generated_envmaps_folder(cfg))
    both = sorted(set(generated) & set(given))
    if both:
        raise DatasetError(
            f"{generated_envmaps_folder(cfg)}: {len(both)} generated map name(s) also in "
            f"--envmaps or --train-envmaps (first: {both[0]}); rename those files"
        )
    return generated


def envmap_file(cfg: RenderUVConfig, name: str) -> Path:
    """The file of the map a sample names: in --envmaps, else in --train-envmaps, else among
    the generated maps."""
    path = Path(cfg.envmaps) / name
    if path.is_file():
        return path
    if cfg.train_envmaps is not None and (Path(cfg.train_envmaps) / name).is_file():
        return Path(cfg.train_envmaps) / name
    if cfg.generated_envmaps > 0:
        return generated_envmaps_folder(cfg) / name
    return path


def head_front(cfg: RenderUVConfig, folders: dict[str, Path]) -> tuple[float, str]:
    """The largest z any subject's head reaches (metres) and that subject's name.

    For the embedded model this is its mean face, for bring-your-own subjects every mesh; the
    frontal camera of ``--view camera`` at (0, 0, --camera-distance) must lie beyond it.
    """
    if not folders:
        from datagen.face_model import FaceModel

        return float(FaceModel.default().mean_vertices[:, 2].max()), "the embedded face model"
    front, name = -np.inf, ""
    for subject_name, folder in folders.items():
        z = float(load_subject(folder).mesh.vertices[:, 2].max())
        if z > front:
            front, name = z, subject_name
    return front, name


def subject_names(cfg: RenderUVConfig) -> tuple[list[str], dict[str, Path]]:
    """The subjects' names, and the folder of each bring-your-own subject (all validated)."""
    if cfg.subjects is None:
        names = [f"face_{i:04d}" for i in range(cfg.num_subjects)]
        return names, {}
    folders = list_subjects(cfg.subjects)
    if not folders:
        raise DatasetError(f"{cfg.subjects}: no subject folders (with mesh.obj) inside")
    for folder in folders:  # validate all before anything is written
        load_subject(folder)
    return [f.name for f in folders], {f.name: f for f in folders}


def _resize(image: np.ndarray, res: int, order: int = 1) -> np.ndarray:
    if image.shape[0] == res and image.shape[1] == res:
        return image
    from skimage.transform import resize

    return resize(image, (res, res, image.shape[2]), order=order, anti_aliasing=order > 0)


def byo_subject(folder: Path, res: int) -> Subject:
    """A bring-your-own subject with its maps resampled to ``res`` (normals renormalised)."""
    s = load_subject(folder)
    normals = _resize(s.normals, res)
    normals /= np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-12)
    mask = None
    if s.face_mask is not None:
        mask = _resize(s.face_mask[..., None].astype(np.float32), res, order=0)[..., 0] > 0.5
    return Subject(
        s.name, s.mesh, _resize(s.diffuse_albedo, res).astype(np.float32),
        _resize(s.specular_albedo, res).astype(np.float32), normals.astype(np.float32), mask,
    )  # fmt: skip
