"""Faces and their 68 iBUG landmarks in an image: a small detector interface and dlib's.

A :class:`LandmarkDetector` takes an sRGB uint8 image (H, W, 3) and returns every face it
finds as a :class:`Face`: its box, its detector score and 68 landmarks in the iBUG 300-W
order (jaw 0-16, brows 17-26, nose 27-35, eyes 36-47, mouth 48-67). Pixel coordinates are
continuous: x to the right, y down, pixel (i, j) covers [i, i + 1] x [j, j + 1], so its centre
is (i + 0.5, j + 0.5). :func:`best_face` picks the face of the highest score and
:func:`detect_landmarks` returns its landmarks and score. :class:`DlibDetector` is dlib's HOG
face detector with its 68-point shape predictor; another detector only has to provide
``detect``.

Used at build time on a render of the face model (:mod:`datagen.face_landmarks`) and, later,
on photos. :class:`FaceEmbedder` maps the best face of an image to dlib's 128-d
face-recognition descriptor (L2 distance under :data:`SAME_PERSON_DISTANCE` = 0.6: the same
person, by dlib's threshold). Needs the ``faces`` extra (``dlib-bin``, ``face-recognition-models``).

Licence: dlib's 68-point model (``shape_predictor_68_face_landmarks.dat``, shipped by
``face-recognition-models``) is trained on the iBUG 300-W data set (Sagonas et al., 2013), whose
images are licensed for non-commercial research only, so treat the model as non-commercial too
and check before any commercial use. This project does not redistribute the model file.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from types import ModuleType
from typing import Protocol, runtime_checkable

import numpy as np

__all__ = [
    "SAME_PERSON_DISTANCE",
    "DlibDetector",
    "Face",
    "FaceEmbedder",
    "LandmarkDetector",
    "LandmarkError",
    "best_face",
    "detect_landmarks",
    "embedding_distance",
    "model_path",
    "recognition_model_path",
    "shape_predictor_path",
]

SAME_PERSON_DISTANCE = 0.6
"""dlib's threshold: two face descriptors closer than this (L2) are taken as one person."""

_FACES_EXTRA = "install the 'faces' extra: pip install dlib-bin face-recognition-models"


class LandmarkError(RuntimeError):
    """No face was found, or a tool the detector needs is missing."""


@dataclass(frozen=True)
class Face:
    """box (4,) (x0, y0, x1, y1), landmarks (68, 2): continuous pixel coordinates (see the
    module); score: the detector's confidence (higher is surer; dlib's HOG score is a margin,
    about 0 at its threshold)."""

    box: np.ndarray
    score: float
    landmarks: np.ndarray = field(repr=False)


@runtime_checkable
class LandmarkDetector(Protocol):
    """Anything that finds faces and their 68 landmarks in an image."""

    def detect(self, image: np.ndarray) -> list[Face]:
        """Every face in an sRGB uint8 image (H, W, 3), in any order; [] when there is none."""
        ...


def model_path(name: str) -> Path:
    """A model file (``name``) inside the ``face_recognition_models`` package, located from
    its import spec (importing the package itself needs ``pkg_resources``)."""
    spec = importlib.util.find_spec("face_recognition_models")
    if spec is None or not spec.submodule_search_locations:
        raise LandmarkError(_FACES_EXTRA)
    path = Path(next(iter(spec.submodule_search_locations))) / "models" / name
    if not path.is_file():
        raise LandmarkError(f"{path}: dlib's model file is missing")
    return path


def shape_predictor_path() -> Path:
    """dlib's 68-point model file inside the ``face_recognition_models`` package."""
    return model_path("shape_predictor_68_face_landmarks.dat")


def recognition_model_path() -> Path:
    """dlib's face-recognition ResNet (128-d descriptors) inside ``face_recognition_models``."""
    return model_path("dlib_face_recognition_resnet_model_v1.dat")


def _import_dlib() -> ModuleType:
    """The dlib module, or a ``LandmarkError`` saying how to install it."""
    try:
        import dlib
    except ImportError as err:
        raise LandmarkError("install the 'faces' extra: pip install dlib-bin") from err
    return dlib


def _check_image(image: np.ndarray) -> np.ndarray:
    image = np.asarray(image)
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3:
        raise ValueError(f"expected an sRGB uint8 image (H, W, 3), got {image.dtype} {image.shape}")
    return np.ascontiguousarray(image)


class DlibDetector:
    """dlib's HOG frontal-face detector and 68-point shape predictor.

    ``upsample``: how many times the detector doubles the image first (finds smaller faces);
    ``threshold``: the lowest detector score kept. The models load on first use.
    """

    name = "dlib's HOG detector"

    def __init__(
        self, upsample: int = 1, threshold: float = -0.5, predictor_path: Path | None = None
    ) -> None:
        self.upsample = int(upsample)
        self.threshold = float(threshold)
        self.predictor_path = predictor_path
        self._models = None

    def _load(self):
        if self._models is None:
            dlib = _import_dlib()
            path = self.predictor_path or shape_predictor_path()
            self._models = (dlib.get_frontal_face_detector(), dlib.shape_predictor(str(path)))
        return self._models

    def detect(self, image: np.ndarray) -> list[Face]:
        image = _check_image(image)
        detector, predictor = self._load()
        boxes, scores, _ = detector.run(image, self.upsample, self.threshold)
        faces = []
        for box, score in zip(boxes, scores, strict=True):
            shape = predictor(image, box)
            points = np.array([[p.x, p.y] for p in shape.parts()], float)
            # dlib indexes pixels by their centres; a box spans its first to its last pixel.
            corners = [box.left(), box.top(), box.right() + 1, box.bottom() + 1]
            faces.append(Face(np.array(corners, float), float(score), points + 0.5))
        return faces


@lru_cache(maxsize=1)
def _default_detector() -> DlibDetector:
    return DlibDetector()


def best_face(image: np.ndarray, detector: LandmarkDetector | None = None) -> Face:
    """The face of the highest score (the first on a tie) that ``detector`` (by default
    :class:`DlibDetector`) finds in an sRGB uint8 image (H, W, 3).

    Raises :class:`LandmarkError` when there is none."""
    detector = _default_detector() if detector is None else detector
    faces = detector.detect(image)
    if not faces:
        h, w = np.shape(image)[:2]
        name = getattr(detector, "name", type(detector).__name__)
        raise LandmarkError(f"{name} found no face in the {w}x{h} image")
    return faces[int(np.argmax([f.score for f in faces]))]


def detect_landmarks(
    image: np.ndarray, detector: LandmarkDetector | None = None
) -> tuple[np.ndarray, float]:
    """The 68 landmarks (68, 2) (continuous pixel coordinates, centres at +0.5) of the
    best-scoring face in an sRGB uint8 image (H, W, 3), and that face's detector score."""
    face = best_face(image, detector)
    return face.landmarks, face.score


class FaceEmbedder:
    """dlib's face-recognition ResNet on the 68-point shape of the best face of an image.

    ``embed(image)``: the (128,) float64 descriptor of the best-scoring face (dlib's
    :func:`best_face` rule) of an sRGB uint8 image (H, W, 3), or None when no face is found.
    Two descriptors of one person lie under :data:`SAME_PERSON_DISTANCE` apart (L2).
    ``jitter``: dlib's ``num_jitters`` (random crops averaged; 0 is the plain descriptor).
    The landmarks come from ``detector`` (:class:`DlibDetector` unless given); the models
    load on first use."""

    def __init__(self, detector: LandmarkDetector | None = None, jitter: int = 0,
                 model_path: Path | None = None) -> None:  # fmt: skip
        self.detector = detector if detector is not None else DlibDetector()
        self.jitter = int(jitter)
        self.model_path = model_path
        self._net = None

    def _load(self):
        if self._net is None:
            dlib = _import_dlib()
            path = self.model_path or recognition_model_path()
            self._net = dlib.face_recognition_model_v1(str(path))
        return self._net

    def embed(self, image: np.ndarray) -> np.ndarray | None:
        import dlib

        image = _check_image(image)
        net = self._load()
        faces = self.detector.detect(image)
        if not faces:
            return None
        face = faces[int(np.argmax([f.score for f in faces]))]
        # Back to dlib's pixel indexing (centres at integers, boxes of inclusive pixels).
        x0, y0, x1, y1 = (round(float(v)) for v in face.box)
        points = [
            dlib.point(round(float(x) - 0.5), round(float(y) - 0.5)) for x, y in face.landmarks
        ]
        shape = dlib.full_object_detection(dlib.rectangle(x0, y0, x1 - 1, y1 - 1), points)
        return np.asarray(net.compute_face_descriptor(image, shape, self.jitter), np.float64)


def embedding_distance(a: np.ndarray, b: np.ndarray) -> float:
    """L2 distance of two (128,) face descriptors (same person under 0.6, dlib's rule)."""
    return float(np.linalg.norm(np.asarray(a, np.float64) - np.asarray(b, np.float64)))
