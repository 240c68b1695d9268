"""The landmark fit of the morphable model (relightify.reconstruct.fit) against known faces.

Cameras are placed as evaluation/protocol.py places them (Camera.look_at from an orbit around
the face), so the expected yaw and pitch do not come from the fit's own angle convention."""

from __future__ import annotations

import json

import numpy as np
import pytest

from datagen.camera import Camera
from datagen.face_model import FaceModel, FaceParams
from relightify.reconstruct.fit import FitConfig, FitError, fit_landmarks, overlay_error
from tests.helpers import require_landmarks_and_renderer

SIZE = 256
EXACT = FitConfig(contour_follows_yaw=False, snap_landmarks_to_surface=False)
"""The model's own landmark vertices, as the synthetic landmarks below are made."""


@pytest.fixture(scope="module")
def model() -> FaceModel:
    return FaceModel.default()


def orbit_camera(target: np.ndarray, yaw: float, pitch: float, roll: float = 0.0) -> Camera:
    """A camera 0.6 m from ``target`` at azimuth ``yaw`` (towards +x) and elevation ``pitch``,
    turned by ``roll`` degrees about its optical axis."""
    a, b = np.radians(yaw), np.radians(pitch)
    eye = target + 0.6 * np.array([np.sin(a) * np.cos(b), np.sin(b), np.cos(a) * np.cos(b)])
    cam = Camera.look_at(tuple(eye), tuple(target), fov_x_deg=30, width=SIZE, height=SIZE)
    c, s = np.cos(np.radians(roll)), np.sin(np.radians(roll))
    cam.R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]) @ cam.R
    cam.t = -cam.R @ eye
    return cam


@pytest.mark.parametrize(("yaw", "pitch", "roll"), [(0, 0, 0), (30, 10, 0), (60, -10, 0),
                                                    (-30, 0, 15)])  # fmt: skip
def test_recovers_pose_of_projected_landmarks(model, yaw, pitch, roll) -> None:
    """Landmarks projected from a random face with 0.5 px noise: the pose comes back within
    4 degrees (the fit is not told the focal length: it takes 2.0 x 256 px, the truth is
    1.87 x), the landmarks within 1.5 px, and the fitted mesh overlays the true one."""
    rng = np.random.default_rng(yaw + 1000)
    face = FaceParams.sample(model, rng)
    v = model.vertices(face.identity, face.expression)
    camera = orbit_camera(v[model.landmark_vertices].mean(0), yaw, pitch, roll)
    landmarks = camera.project(v[model.landmark_vertices].astype(float))
    landmarks += rng.normal(0.0, 0.5, landmarks.shape)
    result = fit_landmarks(model, landmarks, SIZE, SIZE, EXACT)
    # Rolling the camera clockwise by `roll` turns the head counter-clockwise by -roll.
    np.testing.assert_allclose([result.yaw, result.pitch, result.roll], [yaw, pitch, -roll],
                               atol=4.0)  # fmt: skip
    assert result.landmark_error_px < 1.5
    assert result.landmark_error_iod < 0.03
    assert overlay_error(model, result, v, camera) < 3.0
    assert [s["stage"] for s in result.stages] == ["init", "rigid", "shape", "total"]
    assert result.stages[2]["landmark_error_px"] < result.stages[0]["landmark_error_px"]
    assert result.stages[-1]["seconds"] < 5.0
    assert np.all((result.expression >= 0) & (result.expression <= 1))
    json.dumps(result.to_json())  # plain types only


def test_contours_follow_the_yaw(model) -> None:
    """On a turned head the far jaw landmarks move to other vertices, the near ones stay."""
    v = model.vertices()
    camera = orbit_camera(v[model.landmark_vertices].mean(0), 45, 0)
    landmarks = camera.project(v[model.landmark_vertices].astype(float))
    rigid = FitConfig(fit_identity=False, fit_expression=False)
    result = fit_landmarks(model, landmarks, SIZE, SIZE, rigid)
    moved = result.landmark_vertices[:17] != model.landmark_vertices[:17]
    # yaw > 0 shows the face's +x side: landmarks 0-7 (x < 0) are on the far side.
    assert moved[:5].all() and not moved[9:].any()
    assert abs(result.yaw - 45) < 10


def test_bad_landmarks_are_refused(model) -> None:
    with pytest.raises(FitError, match=r"\(68, 2\)"):
        fit_landmarks(model, np.zeros((5, 2)), SIZE, SIZE)
    bad = np.full((68, 2), np.nan)
    with pytest.raises(FitError, match="NaN"):
        fit_landmarks(model, bad, SIZE, SIZE)


def test_small_face_warns(model) -> None:
    v = model.vertices()
    camera = orbit_camera(v[model.landmark_vertices].mean(0), 0, 0)
    camera.K[:2, :2] /= 5.0  # a face about 25 px across
    landmarks = camera.project(v[model.landmark_vertices].astype(float))
    result = fit_landmarks(model, landmarks, SIZE, SIZE)
    assert any("px across" in w for w in result.warnings)


@pytest.fixture(scope="module")
def rendered_face(model):
    require_landmarks_and_renderer()
    from datagen.default_faces import FaceGenerator, skin_maps
    from envmaps import DEFAULT_FOLDER, read_envmap

    face = FaceGenerator(64, model).generate(np.random.default_rng(3))
    env = read_envmap(DEFAULT_FOLDER / "overcast_01.exr")
    return face.subject.mesh, skin_maps(face.subject), env


@pytest.mark.parametrize(("yaw", "bound"), [(0, 6.0), (30, 8.0)])
def test_recovers_pose_of_a_rendered_photo(model, rendered_face, yaw, bound) -> None:
    """A path-traced 256 px photo of a known face, dlib's landmarks: yaw, pitch and roll within
    ``bound`` degrees (measured: yaw 0 -> errors about 4.5, 1.7, 0.2; yaw 30 -> 2.0, 0.2, 2.1)."""
    from datagen.camera import render_camera
    from datagen.face_detect import detect_landmarks
    from uvmaps.conventions import linear_to_srgb

    mesh, maps, env = rendered_face
    camera = orbit_camera(mesh.vertices[model.landmark_vertices].mean(0), yaw, 0)
    render = render_camera(mesh, maps, env, camera, spp=16, max_depth=2)
    photo = np.round(255 * np.clip(linear_to_srgb(np.clip(render.image, 0, None)), 0, 1))
    landmarks, _ = detect_landmarks(photo.astype(np.uint8))
    result = fit_landmarks(model, landmarks, SIZE, SIZE)
    errors = np.abs([result.yaw - yaw, result.pitch, result.roll])
    assert errors.max() < bound, errors
    assert result.landmark_error_iod < 0.06
