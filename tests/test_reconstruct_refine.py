"""relightify.reconstruct.refine: the SH shading against closed forms, the refinement on a
synthetic photo of a known face and pose (tests/test_reconstruct.py's scene: the true landmark
vertices projected, so no dlib) and the rejection rule. fit.json's record of the stage is
checked by tests/test_reconstruct.py's run of the pipeline."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from datagen.face_model import FaceModel
from relightify.reconstruct.fit import FitConfig, _rodrigues, fit_landmarks
from relightify.reconstruct.photo import read_photo
from relightify.reconstruct.refine import (
    RefineConfig,
    RefineError,
    refine_fit,
    sh_basis,
    sh_radiance,
)
from tests import test_reconstruct
from tests.test_reconstruct import SIZE, TrueLandmarks

scene = test_reconstruct.scene  # the fixture: a known face photographed at 20 degrees of yaw
QUICK = RefineConfig(iterations=30, visibility_every=15, light_rounds=2, work_px=128)
EXACT = FitConfig(contour_follows_yaw=False, snap_landmarks_to_surface=False)


def _sphere(n_theta: int = 400, n_phi: int = 800):
    """Directions (N, 3) and solid angles (N,) of a midpoint lat-long grid of the sphere."""
    theta = (np.arange(n_theta) + 0.5) * np.pi / n_theta
    phi = (np.arange(n_phi) + 0.5) * 2 * np.pi / n_phi
    t, p = np.meshgrid(theta, phi, indexing="ij")
    dirs = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    area = (np.sin(t) * (np.pi / n_theta) * (2 * np.pi / n_phi)).reshape(-1)
    return torch.from_numpy(dirs), torch.from_numpy(area)


def test_sh_basis_is_orthonormal_and_irradiance_has_its_closed_form() -> None:
    """The 9 real SH are orthonormal on the sphere; under a constant environment of radiance
    L a white Lambertian surface reflects L whatever its normal (the furnace); and for a random
    light of bands 0-2, rho E(n) / pi equals rho / pi times the cosine-weighted integral of the
    light, integrated numerically (Ramamoorthi and Hanrahan's formula is exact there)."""
    dirs, area = _sphere()
    Y = sh_basis(dirs)
    gram = (Y * area[:, None]).T @ Y
    np.testing.assert_allclose(gram.numpy(), np.eye(9), atol=2e-4)

    normals = torch.nn.functional.normalize(torch.randn(20, 3, dtype=torch.float64), dim=1)
    constant = torch.zeros(9, 3, dtype=torch.float64)
    constant[0] = 2.0 * math.sqrt(math.pi) * torch.tensor([0.5, 1.0, 2.0])  # L_00 of L
    np.testing.assert_allclose(sh_radiance(normals, constant).numpy(),
                               np.tile([0.5, 1.0, 2.0], (20, 1)), rtol=1e-5)  # fmt: skip

    light = torch.from_numpy(np.random.default_rng(0).normal(0.0, 1.0, (9, 3)))
    radiance = Y @ light  # (N, 3) the light in each direction
    cosine = (normals @ dirs.T).clamp_min(0.0)  # (20, N)
    irradiance = cosine @ (radiance * area[:, None])
    np.testing.assert_allclose(sh_radiance(normals, light).numpy(),
                               (irradiance / math.pi).numpy(), atol=2e-3)  # fmt: skip


@pytest.fixture(scope="module")
def photo_fit(scene):
    """The scene's photo (sRGB in [0, 1]), the true landmarks and the landmark fit."""
    model = FaceModel.default()
    photo = read_photo(scene["folder"] / "face.png")
    landmarks = TrueLandmarks([(scene["vertices"], scene["camera"])]).detect(photo.image)[0]
    fit = fit_landmarks(model, landmarks.landmarks, SIZE, SIZE, EXACT)
    return model, photo.image / 255.0, landmarks.landmarks, fit


def _rotation_error(R, truth) -> float:
    c = (np.trace(np.asarray(R) @ np.asarray(truth).T) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def test_refinement_of_a_turned_fit_lowers_the_photometric_error(scene, photo_fit) -> None:
    """A landmark fit whose head is turned 3 degrees off: the refinement does not turn it
    farther from the truth, and lowers the photometric error; kept (no tolerance), its fit and
    record are plain, bounded and JSON-able. (The scene's albedo is a ramp across the face, so
    no symmetry prior.)"""
    model, image, landmarks, fit = photo_fit
    cfg = replace(QUICK, albedo_symmetry=0.0, reject_tolerance_px=np.inf)
    turn = _rodrigues(np.radians([0.0, 3.0, 0.0]))
    off = replace(fit, camera=replace(fit.camera, R=np.asarray(fit.camera.R) @ turn))
    off = replace(
        off,
        fitted_landmarks=off.camera.project(
            model.vertices(fit.identity, fit.expression)[fit.landmark_vertices].astype(float)
        ),
    )
    start = _rotation_error(off.camera.R, scene["camera"].R)
    out = refine_fit(model, off, image, landmarks, cfg)
    end = _rotation_error(out.fit.camera.R, scene["camera"].R)
    assert out.kept and end < start + 0.25, (start, end)
    assert out.photometric_rms_after < out.photometric_rms_before
    assert out.fit.stages[-1]["stage"] == "refine"
    assert np.all((out.fit.expression >= 0) & (out.fit.expression <= 1))
    assert out.sh.shape == (9, 3) and out.seconds > 0
    record = json.loads(json.dumps(out.to_json()))
    need = {"kept", "landmark_error_px_before", "landmark_error_px_after", "seconds", "sh",
            "photometric_rms_before", "photometric_rms_after"}  # fmt: skip
    assert need <= set(record)


def test_a_refinement_that_raises_the_landmark_error_is_rejected(photo_fit) -> None:
    """The photo shifted by 12 px under landmarks that stay, and no landmark term: the
    photometric term drags the face off its landmarks, so the landmark fit is kept."""
    model, image, landmarks, fit = photo_fit
    shifted = np.roll(image, 12, axis=1)
    cfg = replace(QUICK, landmark_weight=0.0)
    out = refine_fit(model, fit, shifted, landmarks, cfg)
    assert not out.kept and "landmark error rose" in out.reason
    assert out.landmark_error_px_after > out.landmark_error_px_before + cfg.reject_tolerance_px
    np.testing.assert_array_equal(out.fit.camera.R, fit.camera.R)
    np.testing.assert_array_equal(out.fit.identity, fit.identity)
    assert out.refined.landmark_error_px == out.landmark_error_px_after
    assert out.fit.stages[-1] == {**out.refined.stages[-1], "kept": False}


def test_bad_inputs_are_refused(photo_fit) -> None:
    model, image, landmarks, fit = photo_fit
    with pytest.raises(RefineError, match="sh_order"):
        refine_fit(model, fit, image, landmarks, RefineConfig(sh_order=3))
    with pytest.raises(RefineError, match=r"\(160, 160, 3\)"):
        refine_fit(model, fit, image[:100], landmarks, QUICK)
