"""Photo face detection: dlib's HOG detector and 68-point predictor behind a small interface."""

from __future__ import annotations

import importlib.util

import numpy as np
import pytest

from datagen.face_detect import (
    DlibDetector,
    LandmarkDetector,
    LandmarkError,
    best_face,
    detect_landmarks,
)

pytest.importorskip("dlib")
if importlib.util.find_spec("face_recognition_models") is None:
    pytest.skip("face-recognition-models is not installed", allow_module_level=True)


@pytest.fixture(scope="module")
def detector() -> DlibDetector:
    return DlibDetector()


def test_one_face_with_68_points_in_its_box(detector: DlibDetector) -> None:
    skimage_data = pytest.importorskip("skimage.data")
    image = skimage_data.astronaut()  # (512, 512, 3) uint8, one face
    assert isinstance(detector, LandmarkDetector)
    # The default threshold (-0.5) also keeps weak false detections (scores near 0) on the
    # suit; at 0.5 only the face is left.
    faces = DlibDetector(threshold=0.5).detect(image)
    assert len(faces) == 1
    face = faces[0]
    scores = sorted((f.score for f in detector.detect(image)), reverse=True)
    assert scores[0] == pytest.approx(face.score) and scores[1] < 0.5 * scores[0]
    assert face.landmarks.shape == (68, 2) and face.score > 0.5
    x0, y0, x1, y1 = face.box
    assert 0 <= x0 < x1 <= image.shape[1] and 0 <= y0 < y1 <= image.shape[0]
    # Brows, eyes, nose and mouth (points 17-67) lie inside the detector's box; the jaw line
    # (0-16) runs a little past its sides and bottom (dlib's HOG box is a tight one).
    inner = face.landmarks[17:]
    assert ((inner >= [x0, y0]) & (inner <= [x1, y1])).all(), inner
    margin = 0.2 * np.array([x1 - x0, y1 - y0])
    low, high = np.array([x0, y0]) - margin, np.array([x1, y1]) + margin
    assert ((face.landmarks >= low) & (face.landmarks <= high)).all()
    landmarks, score = detect_landmarks(image, detector)
    assert np.array_equal(landmarks, face.landmarks) and score == pytest.approx(face.score)
    best = best_face(image, detector)
    assert np.array_equal(best.box, face.box) and np.array_equal(best.landmarks, face.landmarks)


def test_no_face_raises_a_clear_error(detector: DlibDetector) -> None:
    grey = np.full((200, 240, 3), 128, np.uint8)
    assert detector.detect(grey) == []
    with pytest.raises(LandmarkError, match="found no face in the 240x200 image"):
        detect_landmarks(grey, detector)


def test_rejects_images_that_are_not_srgb_uint8(detector: DlibDetector) -> None:
    with pytest.raises(ValueError, match="uint8"):
        detector.detect(np.zeros((32, 32, 3), np.float32))
