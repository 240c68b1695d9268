"""Bring-your-own subjects: a face as a folder of a mesh and its three reflectance maps.

A subject folder holds::

    mesh.obj                       triangle mesh with UVs (read by datagen.mesh.load_mesh)
    diffuse_albedo.exr | .png      RGB; PNG is sRGB-encoded (8/16-bit), EXR is linear
    specular_albedo.exr | .png     one channel (an RGB file is averaged)
    normals.exr | .png             tangent space, OpenGL (+Y up the texture); PNG as (n + 1) / 2,
                                   EXR as unit vectors; renormalised on load
    face_mask.png                  optional, grey, > 0.5 on the face (default: None, meaning
                                   the UV coverage, which the renderer works out)

All maps are square, the same size, row 0 at the top of the texture. A folder of subject
folders is a subject set (:func:`list_subjects`). Every problem raises :class:`SubjectError`
naming the file and what is wrong with it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datagen.mesh import MeshData, MeshError, load_mesh
from uvmaps.conventions import linear_to_srgb, srgb_to_linear
from uvmaps.image_io import ImageFileError, atomic_path, read_exr, read_png, write_exr, write_png

__all__ = [
    "MAP_NAMES",
    "MESH_FILE",
    "Subject",
    "SubjectError",
    "list_subjects",
    "load_subject",
    "write_subject",
]

MESH_FILE = "mesh.obj"
MASK_FILE = "face_mask.png"
MAP_NAMES = ("diffuse_albedo", "specular_albedo", "normals")
_EXTENSIONS = (".exr", ".png")
_RANGE_TOL = 1e-3  # float maps a hair outside [0, 1] (rounding in other tools) are clipped
_MIN_NORMAL_LENGTH = 0.1  # a PNG's mid-grey "no normal" decodes to length ~0.007


class SubjectError(ValueError):
    """A subject folder or map that cannot be used; the message names the file."""


@dataclass(eq=False)
class Subject:
    """One face: its mesh and reflectance maps, all (H, W, C) float32 with row 0 at the top.

    diffuse_albedo: (H, W, 3) linear sRGB in [0, 1]. specular_albedo: (H, W, 1) in [0, 1].
    normals: (H, W, 3) unit tangent-space normals, OpenGL convention.
    face_mask: (H, W) bool or None (the renderer then uses the UV coverage).
    """

    name: str
    mesh: MeshData
    diffuse_albedo: np.ndarray
    specular_albedo: np.ndarray
    normals: np.ndarray
    face_mask: np.ndarray | None = None

    def validate(self) -> None:
        """Raise SubjectError naming the subject and the bad field."""
        if self.mesh.uv is None:
            raise SubjectError(f"{self.name}: the mesh has no UV coordinates")
        maps = {
            "diffuse_albedo": self.diffuse_albedo,
            "specular_albedo": self.specular_albedo,
            "normals": self.normals,
        }
        size = None
        for name, array in maps.items():
            where = f"{self.name}: {name}"
            _check_array(array, where, channels=(1,) if name == "specular_albedo" else (3,))
            size = _check_size(array, where, size)
            if name == "normals":
                _check_normals(np.asarray(array, np.float64), where)
            else:
                _check_range(np.asarray(array), where, 0.0, 1.0)
        if self.face_mask is not None and np.shape(self.face_mask) != (size, size):
            raise SubjectError(
                f"{self.name}: face_mask is {np.shape(self.face_mask)}, the maps {size}x{size}"
            )


# ---------------------------------------------------------------------------------------------
# Checks shared by loading and validation


def _check_array(array: np.ndarray, where: str, channels: tuple[int, ...]) -> None:
    shape = np.shape(array)
    if len(shape) != 3:
        raise SubjectError(f"{where}: expected an (H, W, C) image, got shape {shape}")
    if shape[0] != shape[1]:
        raise SubjectError(f"{where}: maps must be square, got {shape[0]}x{shape[1]} (HxW)")
    if shape[2] not in channels:
        expected = " or ".join(map(str, channels))
        raise SubjectError(f"{where}: expected {expected} channels, got {shape[2]}")
    if not np.isfinite(array).all():
        bad = int(np.size(array) - np.isfinite(array).sum())
        raise SubjectError(f"{where}: contains {bad} NaN or infinite values")


def _check_size(array: np.ndarray, where: str, size: int | None) -> int:
    if size is not None and np.shape(array)[0] != size:
        n = np.shape(array)[0]
        raise SubjectError(
            f"{where}: is {n}x{n}, but diffuse_albedo is {size}x{size}: all maps must match"
        )
    return np.shape(array)[0]


def _check_range(array: np.ndarray, where: str, lo: float, hi: float) -> None:
    if array.min() < lo - _RANGE_TOL or array.max() > hi + _RANGE_TOL:
        raise SubjectError(
            f"{where}: values must lie in [{lo}, {hi}], got [{array.min():.4g}, {array.max():.4g}]"
        )


def _check_normals(n: np.ndarray, where: str) -> np.ndarray:
    """Raise on out-of-range or zero-length vectors or a map that is not tangent space;
    return the renormalised (H, W, 3) float32 normals."""
    _check_range(n, where, -1.0, 1.0)
    length = np.linalg.norm(n, axis=-1)
    short = length < _MIN_NORMAL_LENGTH
    if short.any():
        r, c = np.argwhere(short)[0]
        raise SubjectError(
            f"{where}: {int(short.sum())} zero-length normals (first at row {r}, column {c}); "
            "every texel needs a direction (flat is (0, 0, 1), PNG (128, 128, 255))"
        )
    if n[..., 2].mean() <= 0.0:
        raise SubjectError(
            f"{where}: mean z is {n[..., 2].mean():.3f}; a tangent-space map points mostly "
            "along +z (is this an object-space map, or a PNG read as EXR?)"
        )
    return (n / length[..., None]).astype(np.float32)


# ---------------------------------------------------------------------------------------------
# Reading


def _find_map(folder: Path, name: str) -> Path:
    found = [folder / f"{name}{ext}" for ext in _EXTENSIONS if (folder / f"{name}{ext}").is_file()]
    if not found:
        raise SubjectError(f"{folder / name}.exr: missing map (expected {name}.exr or .png)")
    if len(found) > 1:
        raise SubjectError(f"{found[0]}: both {found[0].name} and {found[1].name} exist; keep one")
    return found[0]


def _read_image(path: Path) -> np.ndarray:
    try:
        return read_exr(path) if path.suffix == ".exr" else read_png(path)
    except ImageFileError as err:
        raise SubjectError(str(err)) from err


def _read_map(folder: Path, name: str) -> tuple[np.ndarray, Path]:
    """Read and decode one map: linear float32 (H, W, C) of the canonical channel count."""
    path = _find_map(folder, name)
    data = _read_image(path).astype(np.float64)
    where = str(path)
    if name == "diffuse_albedo":
        _check_array(data, where, channels=(3, 4))  # an alpha channel is ignored
        rgb = data[..., :3]
        if path.suffix == ".png":
            rgb = srgb_to_linear(rgb).astype(np.float64)
        _check_range(rgb, where, 0.0, 1.0)
        return np.clip(rgb, 0.0, 1.0).astype(np.float32), path
    if name == "specular_albedo":
        _check_array(data, where, channels=(1, 2, 3, 4))
        grey = data[..., :1] if data.shape[2] <= 2 else data[..., :3].mean(-1, keepdims=True)
        _check_range(grey, where, 0.0, 1.0)
        return np.clip(grey, 0.0, 1.0).astype(np.float32), path
    _check_array(data, where, channels=(3, 4))
    n = data[..., :3] * 2.0 - 1.0 if path.suffix == ".png" else data[..., :3]
    return _check_normals(n, where), path


def _read_mask(path: Path, size: int) -> np.ndarray:
    data = _read_image(path)
    if data.ndim != 3 or data.shape[:2] != (size, size):
        raise SubjectError(f"{path}: is {data.shape[:2]}, but the maps are {size}x{size}")
    grey = data[..., :1] if data.shape[2] <= 2 else data[..., :3].max(-1, keepdims=True)
    return grey[..., 0] > 0.5


def load_subject(folder: str | Path) -> Subject:
    """Read and validate one subject folder (see the module docstring for its files)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SubjectError(f"{folder}: no such subject folder")
    mesh_path = folder / MESH_FILE
    if not mesh_path.is_file():
        raise SubjectError(f"{mesh_path}: missing mesh (each subject needs {MESH_FILE})")
    try:
        mesh = load_mesh(mesh_path)
        mesh.validate(require_uv=True)  # loading alone accepts a mesh without UVs
    except MeshError as err:
        raise SubjectError(str(err)) from err
    maps: dict[str, np.ndarray] = {}
    size = None
    for name in MAP_NAMES:
        maps[name], path = _read_map(folder, name)
        size = _check_size(maps[name], str(path), size)
    mask_path = folder / MASK_FILE
    face_mask = _read_mask(mask_path, size) if mask_path.is_file() else None
    return Subject(folder.name, mesh, face_mask=face_mask, **maps)


def list_subjects(folder: str | Path) -> list[Path]:
    """Sorted subject folders (those holding mesh.obj) directly inside a subject set."""
    folder = Path(folder)
    if not folder.is_dir():
        raise SubjectError(f"{folder}: no such subject-set folder")
    return sorted(
        p
        for p in folder.iterdir()
        if p.is_dir() and not p.name.startswith(".") and (p / MESH_FILE).is_file()
    )


# ---------------------------------------------------------------------------------------------
# Writing


def _write_obj(path: Path, mesh: MeshData) -> None:
    """OBJ with v/vt/vn sharing one index per vertex; unreferenced vertices are dropped
    (trimesh loses the UVs of an OBJ that has any)."""
    used = np.unique(mesh.faces)
    remap = np.full(len(mesh.vertices), -1, np.int64)
    remap[used] = np.arange(len(used))
    faces = remap[mesh.faces] + 1
    lines = [f"# {mesh.name}"]
    lines += [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in mesh.vertices[used]]
    lines += [f"vt {u:.9g} {v:.9g}" for u, v in mesh.uv[used]]
    lines += [f"vn {x:.9g} {y:.9g} {z:.9g}" for x, y, z in mesh.normals[used]]
    lines += [f"f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}" for a, b, c in faces]
    with atomic_path(path) as tmp:
        tmp.write_text("\n".join(lines) + "\n")


def write_subject(
    folder: str | Path, subject: Subject, fmt: str = "exr", png_bits: int = 16
) -> Path:
    """Write a subject folder (atomic file writes); returns the folder.

    fmt: "exr" (linear float32, exact) or "png" (diffuse sRGB-encoded, normals as (n + 1) / 2,
    png_bits 8 or 16). A map of the other format left from an earlier write is removed, and so
    is a stale face_mask.png when subject.face_mask is None.
    """
    if fmt not in ("exr", "png"):
        raise ValueError(f"fmt must be 'exr' or 'png', got {fmt!r}")
    subject.validate()
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    _write_obj(folder / MESH_FILE, subject.mesh)
    normals = subject.normals / np.linalg.norm(subject.normals, axis=-1, keepdims=True)
    encoded = {
        "diffuse_albedo": (subject.diffuse_albedo, linear_to_srgb(subject.diffuse_albedo)),
        "specular_albedo": (subject.specular_albedo, subject.specular_albedo),
        "normals": (normals, (normals + 1.0) / 2.0),
    }
    for name, (linear, png_form) in encoded.items():
        path = folder / f"{name}.{fmt}"
        if fmt == "exr":
            write_exr(path, np.asarray(linear, np.float32))
        else:
            write_png(path, png_form, bits=png_bits)
        other = folder / f"{name}.{'png' if fmt == 'exr' else 'exr'}"
        other.unlink(missing_ok=True)
    mask_path = folder / MASK_FILE
    if subject.face_mask is not None:
        write_png(mask_path, np.asarray(subject.face_mask, np.float32))
    else:
        mask_path.unlink(missing_ok=True)
    return folder
