"""relightify.reconstruct.refine: the refinement on a synthetic photo of a known face and pose
(tests/test_reconstruct.py's scene: the true landmark vertices projected, so no dlib) and the
rejection rule (its SH shading: tests/test_spherical_harmonics.py). fit.json's record of the
stage is checked by tests/test_reconstruct.py's run of the pipeline."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from datagen.face_model import FaceModel
from relightify.reconstruct.fit import FitConfig, _rodrigues, fit_landmarks
from relightify.reconstruct.photo import read_photo
from relightify.reconstruct.refine import RefineConfig, RefineError, refine_fit
from tests import test_reconstruct
from tests.test_reconstruct import SIZE, TrueLandmarks

scene = test_reconstruct.scene  # the fixture: a known face photographed at 20 degrees of yaw
QUICK = RefineConfig(iterations=30, visibility_every=15, light_rounds=2, work_px=128)
EXACT = FitConfig(contour_follows_yaw=False, snap_landmarks_to_surface=False)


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
