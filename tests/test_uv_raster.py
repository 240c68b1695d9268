"""UV rasterisation against closed forms, against Mitsuba's own UV lookup, and on seams."""

from __future__ import annotations

import numpy as np
import pytest

from datagen.mesh import MeshData, MeshError, uv_sphere
from datagen.uv_raster import rasterize_uv, texel_uv
from tests.helpers import mirrored_planes


def test_texel_uv_convention() -> None:
    uv = texel_uv((2, 4))
    assert np.allclose(uv[0, 0], [0.125, 0.75])  # row 0 is the top: v = 1 - 0.5 / H
    assert np.allclose(uv[1, 3], [0.875, 0.25])


def test_sphere_positions_match_the_parameterisation() -> None:
    r = 0.1
    mesh = uv_sphere(r, rows=48, cols=96)
    ras = rasterize_uv(mesh, 64)
    cov = ras.covered
    uv = texel_uv(64)[cov]
    theta, phi = (1.0 - uv[:, 1]) * np.pi, uv[:, 0] * 2 * np.pi
    expected = r * np.stack(
        [-np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)], -1
    )
    # Chord error of a 96-segment tessellation: r (1 - cos(pi / 96)) ~ 5e-5 m.
    assert np.abs(ras.position[cov] - expected).max() < 1e-4
    # Only the degenerate pole triangles are missing: the first and last texel rows.
    assert cov[1:-1].all()
    assert np.allclose(np.linalg.norm(ras.normal[cov], axis=1), 1.0, atol=1e-5)


def test_seam_columns_are_covered() -> None:
    ras = rasterize_uv(uv_sphere(rows=16, cols=32), 128)
    band = slice(128 // 16, -128 // 16)  # away from the pole rows, where half the quads are gone
    assert ras.covered[band, 0].all() and ras.covered[band, -1].all()


def test_barycentrics_reproduce_texel_uv() -> None:
    mesh = uv_sphere(rows=12, cols=24)
    ras = rasterize_uv(mesh, 40)
    cov = ras.covered
    corners = mesh.faces[ras.triangle[cov]]
    uv = np.einsum("nk,nkc->nc", ras.barycentric[cov], mesh.uv[corners])
    assert np.abs(uv - texel_uv(40)[cov]).max() < 1e-5


def test_mirrored_island_has_negative_handedness() -> None:
    mesh = mirrored_planes()
    ras = rasterize_uv(mesh, 64)
    cov = ras.covered
    left = cov & (texel_uv(64)[..., 0] < 0.5)
    right = cov & (texel_uv(64)[..., 0] > 0.5)
    assert (ras.handedness[left] == 1).all() and (ras.handedness[right] == -1).all()
    assert np.allclose(ras.tangent[left], [1, 0, 0], atol=1e-6)
    assert np.allclose(ras.tangent[right], [-1, 0, 0], atol=1e-6)
    # OpenGL tangent space: the bitangent points towards increasing v, which is +Y here.
    assert np.allclose(ras.bitangent[cov], [0, 1, 0], atol=1e-6)
    # And texel rows go down the texture: the row above is higher up in 3D.
    rows, cols = np.nonzero(cov[1:] & cov[:-1])
    assert (ras.position[rows, cols, 1] > ras.position[rows + 1, cols, 1]).all()


def test_face_mask_follows_the_mesh_face_mask() -> None:
    mesh = mirrored_planes()
    keep = mesh.vertices[mesh.faces].mean(1)[:, 0] < 0  # the left square only
    mesh.face_mask = keep
    ras = rasterize_uv(mesh, 32)
    assert ras.face_mask.sum() > 0
    assert (ras.face_mask == (ras.covered & (texel_uv(32)[..., 0] < 0.5))).all()


def test_agrees_with_mitsuba_eval_parameterization() -> None:
    """An independent implementation: Mitsuba's ray-traced UV lookup and its shading frame."""
    from datagen.scene import mitsuba_mesh
    from mitsuba_backend import load_mitsuba

    mi = load_mitsuba()
    mesh = uv_sphere(rows=10, cols=20)
    res = 48
    ras = rasterize_uv(mesh, res)
    m = mitsuba_mesh(mi, mesh)
    uv = texel_uv(res).reshape(-1, 2)
    si = m.eval_parameterization(mi.Point2f(uv[:, 0], 1.0 - uv[:, 1]))
    valid = np.asarray(si.is_valid())
    assert (valid == ras.covered.ravel()).mean() > 0.995  # texel centres on edges may differ
    both = valid & ras.covered.ravel()
    same = np.asarray(si.prim_index)[both] == ras.triangle.ravel()[both]
    assert same.mean() > 0.995
    assert np.abs(np.asarray(si.p).T[both] - ras.position.reshape(-1, 3)[both]).max() < 1e-5
    # Mitsuba's shading frame s axis is our tangent: the normal-map conversion relies on it.
    s = np.asarray(si.sh_frame.s).T[both]
    assert np.abs(np.sum(s * ras.tangent.reshape(-1, 3)[both], 1) - 1).max() < 1e-4


def test_bad_inputs() -> None:
    mesh = uv_sphere(rows=4, cols=8)
    with pytest.raises(MeshError, match="no UV"):
        rasterize_uv(MeshData(mesh.vertices, mesh.faces, None), 8)
    with pytest.raises(ValueError, match="positive"):
        rasterize_uv(mesh, 0)
