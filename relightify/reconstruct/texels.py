"""Texel helpers shared by the reconstruction's stages: the face submesh of a model mesh, the
partial texture at the model's resolution, bilinear upsampling, the blend of the photo's
texels into a completion and the extension of a map past its region."""

from __future__ import annotations

import numpy as np

__all__ = [
    "BLEND_BAND",
    "KNOWN_FRACTION",
    "blend_texture",
    "downsample_partial",
    "extend_outside",
    "face_submesh",
    "upsample",
]

KNOWN_FRACTION = 0.75
"""A texel of the model's resolution is observed when this share of its sub-texels is."""
BLEND_BAND = 1.5
"""Width, in model texels, of the blend from the completion to the photo inside the mask."""


def face_submesh(mesh):
    """The face-region triangles of a model mesh (its ``face_mask``) with only the vertices
    they use: the part of the head the UV maps describe."""
    from datagen.mesh import MeshData

    faces = mesh.faces if mesh.face_mask is None else mesh.faces[mesh.face_mask]
    used = np.unique(faces)
    remap = np.full(len(mesh.vertices), -1, np.int64)
    remap[used] = np.arange(len(used))
    return MeshData(mesh.vertices[used], remap[faces], mesh.uv[used], mesh.normals[used],
                    name=mesh.name)  # fmt: skip


def downsample_partial(
    partial: np.ndarray, known: np.ndarray, res: int, fraction: float = KNOWN_FRACTION
) -> tuple[np.ndarray, np.ndarray]:
    """(R, R, C) partial texture and (R, R) mask -> the model's (res, res, C) and (res, res):
    each texel the mean of its known sub-texels, known when ``fraction`` of them are."""
    size = partial.shape[0]
    if size % res:
        raise ValueError(f"--tex-res {size} must be a multiple of the model's {res} px")
    f = size // res
    k = known.astype(np.float64).reshape(res, f, res, f)
    share = k.mean((1, 3))
    total = (partial * known[..., None]).reshape(res, f, res, f, -1).sum((1, 3))
    mean = total / np.maximum(k.sum((1, 3)), 1.0)[..., None]
    lo_known = share >= fraction
    return np.where(lo_known[..., None], mean, 0.0).astype(np.float32), lo_known


def upsample(image: np.ndarray, size: int) -> np.ndarray:
    """(r, r, C) -> (size, size, C) bilinear, texel centres aligned (edges clamped)."""
    from skimage.transform import resize

    return resize(image, (size, size, image.shape[2]), order=1, mode="edge",
                  anti_aliasing=False).astype(np.float32)  # fmt: skip


def blend_texture(
    photo_texels: np.ndarray, known: np.ndarray, completion: np.ndarray, band_px: float
) -> np.ndarray:
    """The exported texture: ``photo_texels`` where observed, ``completion`` (same size)
    where hidden, the weight of the photo rising linearly from 0 at the mask edge to 1 at
    ``band_px`` texels inside it (so no step runs along the edge)."""
    from scipy.ndimage import distance_transform_edt

    inside = distance_transform_edt(known)  # distance to the nearest hidden texel
    w = np.clip((inside - 0.5) / max(band_px, 1e-6), 0.0, 1.0)[..., None]
    return (w * photo_texels + (1.0 - w) * completion).astype(np.float32)


def extend_outside(image: np.ndarray, region: np.ndarray) -> np.ndarray:
    """Texels outside ``region`` take their nearest texel inside it (no dark border bleeds
    into bilinear lookups or mipmaps at the layout's edge)."""
    from scipy.ndimage import distance_transform_edt

    if region.all() or not region.any():
        return image
    _, (rows, cols) = distance_transform_edt(~region, return_indices=True)
    return image[rows, cols]
