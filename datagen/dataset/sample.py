"""One subject's samples: its maps (after skin-tone augmentation), rendered and written atomically.

A sample folder is written under a temporary name (``.tmp-<id>-<host>-<pid>``) and renamed when
complete, so it appears complete or not at all; :func:`clean_stale_tmp` removes the temporary
folders of dead processes on this host.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import json
import os
import shutil
import socket
import sys
from pathlib import Path

import numpy as np

from datagen.dataset.config import DatasetError, RenderUVConfig
from datagen.dataset.inputs import byo_subject, envmap_file
from datagen.dataset.plan import FACE, SKIN, SamplePlan, rng
from datagen.default_faces import FaceGenerator
from datagen.subjects import Subject
from envmaps.io import read_envmap
from envmaps.latlong import mean_radiance
from uvmaps.conventions import FACE_MASK_CHANNEL, MAPS
from uvmaps.image_io import ImageFileError, read_exr, read_png, write_exr, write_png

__all__ = [
    "check_sample",
    "clean_stale_tmp",
    "is_done",
    "make_subject",
    "remove_sample",
    "render_subject",
    "sample_dir",
]

_RANGE_TOL = 1e-6  # written maps lie in their ranges exactly; this only absorbs float rounding
_NORMAL_TOL = 1e-2  # |n| of a written normal is 1 to float32 precision


@functools.cache
def _face_generator(res: int) -> FaceGenerator:
    return FaceGenerator(res)


_BAKER: list = []  # this process's UVBaker, reused across subjects (kernel reuse)


def _baker(subject: Subject, raster, env: np.ndarray, max_depth: int):
    from datagen.default_faces import skin_maps
    from datagen.uv_bake import UVBaker

    maps = skin_maps(subject)
    if _BAKER and _BAKER[0].max_depth == max_depth:
        _BAKER[0].set_subject(subject.mesh, maps, raster)
    else:
        _BAKER[:] = [UVBaker(subject.mesh, maps, env, raster=raster, max_depth=max_depth)]
    return _BAKER[0]


def make_subject(cfg: RenderUVConfig, index: int, name: str, folders: dict[str, Path]):
    """The subject's mesh and maps, after skin-tone augmentation, and its record."""
    from datagen.skin_spectral import ita_degrees
    from datagen.skin_tone import ToneReference, match_skin_tone, sample_target_tone
    from datagen.uv_raster import rasterize_uv

    record: dict = {"name": name}
    hair = None  # the hair cover of the diffuse albedo, where known
    face = None
    if name in folders:
        subject = byo_subject(folders[name], cfg.res)
        record["source"] = str(folders[name])
    else:
        face = _face_generator(cfg.res).generate(rng(cfg.seed, FACE, index), name=name)
        subject = face.subject
        hair = face.reflectance.hair_cover
        record.update(
            source="embedded face model",
            identity=np.round(face.identity, 6).tolist(),
            expression=np.round(face.expression, 6).tolist(),
            reflectance=face.reflectance.params.to_dict(),
        )
    raster = rasterize_uv(subject.mesh, cfg.res)
    face_mask = raster.face_mask
    if subject.face_mask is not None:
        # The subject's own mask on the texels with geometry: for generated faces the model's
        # smoothed face region (FaceModel.face_mask_texture), not the triangles' jagged one.
        face_mask = raster.covered & subject.face_mask
    raster.face_mask = face_mask
    skin = rng(cfg.seed, SKIN, index)
    augment = bool(skin.random() < cfg.augment_skin)
    target = sample_target_tone(skin)
    ita_before = float(ita_degrees(subject.diffuse_albedo, face_mask))
    ita_after = ita_before
    if augment:
        # Re-tone all of the head's skin (every covered texel), not only the face region:
        # the albedo map is learnt over the whole layout, and a seam at the face-mask edge
        # would be learnt with it. Brows and stubble keep their hair colour (hair=).
        reference = target
        if face is not None:  # the same face at the target tone: it keeps its own spread
            albedo = _face_generator(cfg.res).retone(face, target.melanin, target.haemoglobin)
            reference = ToneReference(albedo, raster.covered)
        match = match_skin_tone(subject.diffuse_albedo, raster.covered, reference, hair=hair)
        subject.diffuse_albedo = np.clip(match.albedo, 0.0, 1.0).astype(np.float32)
        ita_after = float(ita_degrees(subject.diffuse_albedo, face_mask))
    record.update(
        augmented=augment,
        target_tone=[float(target.melanin), float(target.haemoglobin)] if augment else None,
        ita_before=round(ita_before, 4),
        ita_after=round(ita_after, 4),
    )
    return subject, raster, record


def sample_dir(out: Path, sample_id: str) -> Path:
    return out / "samples" / sample_id


def is_done(out: Path, sample_id: str) -> bool:
    """Whether the sample's folder is complete (it holds record.json, written last)."""
    return (sample_dir(out, sample_id) / "record.json").is_file()


@contextlib.contextmanager
def _quiet_stderr():
    """Silence file descriptor 2 (C libraries' messages) for the duration of the block."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with open(os.devnull, "wb") as null:
            os.dup2(null.fileno(), 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def check_sample(out: Path, sample_id: str, res: int) -> str | None:
    """Why a finished sample cannot be used, or None when it is sound.

    Every map must be readable, finite, (res, res, C) with its channel count and in its range
    (texture >= 0, albedos in [0, 1], normals of unit length); the mask readable and (res,
    res); record.json and subject.json JSON objects.
    """
    folder = sample_dir(out, sample_id)
    for name in ("record.json", "subject.json"):
        try:
            data = json.loads((folder / name).read_text())
        except (OSError, UnicodeDecodeError, ValueError) as err:
            return f"{name} unreadable ({type(err).__name__})"
        if not isinstance(data, dict):
            return f"{name} is not a JSON object"
    for spec in MAPS.values():
        try:
            with _quiet_stderr():  # the EXR library prints its own line for a damaged file
                image = read_exr(folder / spec.file)
        except (ImageFileError, OSError) as err:
            return f"{spec.file} unreadable ({str(err).split(': ', 1)[-1]})"
        if image.shape != (res, res, spec.width):
            return f"{spec.file} is {image.shape}, expected {(res, res, spec.width)}"
        if not np.isfinite(image).all():
            return f"{spec.file} holds {int((~np.isfinite(image)).sum())} NaN or infinite values"
        if spec.name == "normals":
            length = np.linalg.norm(image.astype(np.float64), axis=-1)
            if np.abs(length - 1.0).max() > _NORMAL_TOL:
                return f"{spec.file} holds normals of length {length.min():.3g}..{length.max():.3g}"
            continue
        lo, hi = spec.value_range
        if image.min() < lo - _RANGE_TOL or (hi is not None and image.max() > hi + _RANGE_TOL):
            return (
                f"{spec.file} values [{image.min():.4g}, {image.max():.4g}] outside "
                f"[{lo}, {'inf' if hi is None else hi}]"
            )
    mask_file = FACE_MASK_CHANNEL["file"]
    try:
        mask = read_png(folder / mask_file)
    except (ImageFileError, OSError, ValueError) as err:
        return f"{mask_file} unreadable ({type(err).__name__})"
    if mask.shape[:2] != (res, res):
        return f"{mask_file} is {mask.shape[:2]}, expected {(res, res)}"
    return None


def remove_sample(out: Path, sample_id: str) -> None:
    """Delete a finished sample so that it is rendered again (record.json goes first, so a
    crash midway leaves an unfinished sample, never a finished one with missing files)."""
    folder = sample_dir(out, sample_id)
    (folder / "record.json").unlink(missing_ok=True)
    shutil.rmtree(folder, ignore_errors=True)


def render_subject(cfg: RenderUVConfig, index: int, name: str, folders: dict[str, Path],
                   samples: list[SamplePlan]) -> list[str]:  # fmt: skip
    """Render the subject's unfinished samples; returns the ids written."""
    from datagen.uv_bake import BakeSettings

    todo = [s for s in samples if not is_done(cfg.out, s.id)]
    if not todo:
        return []
    subject, raster, subject_record = make_subject(cfg, index, name, folders)
    camera = None
    if cfg.view == "camera":  # one check per subject: every sample shares its mesh
        camera = (0.0, 0.0, cfg.camera_distance)
        front = float(subject.mesh.vertices[:, 2].max())
        if not cfg.camera_distance > front:
            raise DatasetError(
                f"--camera-distance {cfg.camera_distance} puts the camera inside the head "
                f"of {name} (its front reaches z = {front:.3f} m)"
            )
    baker = None
    written = []
    env_cache: dict[str, tuple[np.ndarray, float]] = {}
    for s in todo:
        if s.envmap not in env_cache:
            env = read_envmap(envmap_file(cfg, s.envmap))
            scale = 1.0 / max(mean_radiance(env), 1e-12)
            env_cache[s.envmap] = (env * np.float32(scale), scale)
        env, scale = env_cache[s.envmap]
        settings = BakeSettings(
            spp=cfg.spp, max_depth=cfg.max_depth, view=cfg.view, camera_position=camera,
            seed=s.seed,
        )  # fmt: skip
        if baker is None:
            baker = _baker(subject, raster, env, cfg.max_depth)
        baker.set_lighting(env, s.rotation_deg, s.exposure)
        texture = baker.bake(settings)
        record = {
            **dataclasses.asdict(s),
            "envmap_normalisation": scale,
            "ita_before": subject_record["ita_before"],
            "ita_after": subject_record["ita_after"],
            "augmented": subject_record["augmented"],
            "face_texels": int(raster.face_mask.sum()),
        }
        _write_sample(cfg.out, s.id, texture, subject, raster.face_mask, record, subject_record)
        written.append(s.id)
    return written


def _write_sample(out: Path, sample_id: str, texture, subject: Subject, face_mask, record,
                  subject_record) -> None:  # fmt: skip
    final = sample_dir(out, sample_id)
    tmp = final.parent / f".tmp-{sample_id}-{socket.gethostname()}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    maps = {"texture": texture, "diffuse_albedo": subject.diffuse_albedo,
            "specular_albedo": subject.specular_albedo, "normals": subject.normals}  # fmt: skip
    for name, spec in MAPS.items():
        write_exr(tmp / spec.file, maps[name])
    write_png(tmp / FACE_MASK_CHANNEL["file"], face_mask.astype(np.float32))
    (tmp / "subject.json").write_text(json.dumps(subject_record, indent=1, sort_keys=True))
    (tmp / "record.json").write_text(json.dumps(record, indent=1, sort_keys=True))
    try:
        os.rename(tmp, final)  # atomic: the sample appears complete or not at all
    except OSError:
        if not is_done(out, sample_id):
            raise
        shutil.rmtree(tmp)  # another process finished it first


def clean_stale_tmp(out: Path) -> None:
    """Remove temporary sample folders of dead processes on this host."""
    host = socket.gethostname()
    for tmp in (out / "samples").glob(".tmp-*"):
        parts = tmp.name.rsplit("-", 2)
        if len(parts) == 3 and parts[1] == host and parts[2].isdigit():
            try:
                os.kill(int(parts[2]), 0)
            except ProcessLookupError:
                shutil.rmtree(tmp, ignore_errors=True)
            except PermissionError:
                pass
