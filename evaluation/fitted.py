"""A photo unwrapped through the geometry ``relightify.reconstruct`` fits to it, not the truth.

The chain of ``relightify.reconstruct.pipeline.reconstruct_face`` up to the partial texture,
each step that module's own public function: dlib's 68 landmarks on the photo
(``datagen.face_detect``, on a copy at most ``max_fit_side`` pixels across,
``relightify.reconstruct.photo.fitting_image``; the largest face), the morphable-model fit
(``relightify.reconstruct.fit.fit_landmarks``: pose, identity, expression, pinhole camera), the
fitted face mesh (``texels.face_submesh``) and its buffers in the photo
(``views.geometry_buffers``), and the unwrap (``unwrap.unwrap``, same ``min_cos`` and depth
tolerance as the protocol). The texels are then brought to the model's resolution as the
protocol does (``evaluation.protocol.model_resolution``: a texel known when all of its
sub-texels are), so that a fitted and a true-geometry input differ by the geometry alone.

:func:`fitted_view` does one photo; :func:`fitted_inputs` replaces every view of a sample's
true-geometry :class:`~evaluation.protocol.ProtocolInputs` by its fitted unwrap (a yaw whose
photo has no detected face, or whose fit sees no texel, is left out and recorded as such).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from evaluation.metrics import psnr_region
from evaluation.protocol import ProtocolConfig, ProtocolInputs, model_resolution, unit_normals

__all__ = ["FittedView", "fitted_inputs", "fitted_view"]

MAX_FIT_SIDE = 1024
"""Detection and fitting see the photo downscaled to at most this many pixels across (the
default of ``relightify.reconstruct``)."""


@dataclass
class FittedView:
    """One photo's fitted unwrap at the model's resolution.

    partial: (res, res, 3) the photo's texels in its own encoding (sRGB [0, 1]), 0 where
    unobserved; known: (res, res) bool (all False when nothing was fitted); normals: (res,
    res, 3) unit normals of the fitted mesh in the model frame (zeros when nothing was fitted);
    info: JSON-ready record: ``fitted`` (bool), ``reason`` (why not), ``faces`` (detected),
    ``detector_score``, ``landmark_error_px`` and ``landmark_error_iod`` (fitted against
    detected landmarks), ``yaw_deg``, ``pitch_deg``, ``roll_deg`` (the fitted pose),
    ``fitting_scale``, ``warnings`` (the fit's)."""

    partial: np.ndarray
    known: np.ndarray
    normals: np.ndarray
    info: dict

    @property
    def fitted(self) -> bool:
        return bool(self.info["fitted"])


def fitted_view(
    photo: np.ndarray, res: int, unwrap_res: int, min_cos: float = 0.4,
    depth_tolerance: float = 0.004, detector=None, max_fit_side: int = MAX_FIT_SIDE,
) -> FittedView:  # fmt: skip
    """Unwrap ``photo`` (H, W, 3) sRGB, uint8 or float in [0, 1], through the geometry fitted
    to it, at ``unwrap_res`` texels then ``res`` (module notes). ``detector``: a
    ``datagen.face_detect.LandmarkDetector`` (default dlib's). A photo without a detected face,
    or whose fit observes no texel, gives an empty view whose ``info`` says why."""
    from datagen.face_detect import DlibDetector
    from datagen.face_model import FaceModel
    from datagen.uv_raster import rasterize_uv
    from relightify.reconstruct.fit import FitError, fit_landmarks
    from relightify.reconstruct.photo import fitting_image
    from relightify.reconstruct.pipeline import scaled_face, select_faces
    from relightify.reconstruct.texels import face_submesh
    from relightify.reconstruct.unwrap import unwrap
    from relightify.reconstruct.views import geometry_buffers

    photo = np.asarray(photo)
    if photo.ndim != 3 or photo.shape[2] != 3:
        raise ValueError(f"photo: expected an (H, W, 3) image, got shape {photo.shape}")
    if photo.dtype == np.uint8:
        image_u8, image = photo, photo.astype(np.float32) / 255.0
    else:
        image = np.clip(photo.astype(np.float32), 0.0, 1.0)
        image_u8 = np.round(image * 255.0).astype(np.uint8)
    empty = FittedView(np.zeros((res, res, 3), np.float32), np.zeros((res, res), bool),
                       np.zeros((res, res, 3), np.float32), {"fitted": False})  # fmt: skip
    small, scale = fitting_image(image_u8, max_fit_side)
    faces = (detector if detector is not None else DlibDetector()).detect(small)
    empty.info.update(faces=len(faces), fitting_scale=float(scale))
    if not faces:
        empty.info["reason"] = "no face found"
        return empty
    face = scaled_face(select_faces(faces, False)[0][1], scale)
    model = FaceModel.default()
    h, w = image.shape[:2]
    try:
        fit = fit_landmarks(model, face.landmarks, w, h)
    except FitError as err:
        empty.info["reason"] = f"fit failed: {err}"
        return empty
    info = {
        "fitted": True,
        "faces": len(faces),
        "fitting_scale": float(scale),
        "detector_score": float(face.score),
        "landmark_error_px": float(fit.landmark_error_px),
        "landmark_error_iod": float(fit.landmark_error_iod),
        "yaw_deg": float(fit.yaw),
        "pitch_deg": float(fit.pitch),
        "roll_deg": float(fit.roll),
        "warnings": list(fit.warnings),
    }
    mesh = face_submesh(model.mesh(fit.identity, fit.expression, name="face"))
    buffers = geometry_buffers(mesh, fit.camera, image)
    raster = rasterize_uv(mesh, unwrap_res)
    texels, observed = unwrap(buffers, fit.camera, raster, min_cos, depth_tolerance)
    partial, known = model_resolution(texels, observed, res)
    normals = unit_normals(raster.normal, res)
    if not known.any():
        empty.info.update(info, fitted=False, reason="the fit observes no texel of the face")
        return empty
    return FittedView(partial, known, normals, info)


def _agreement(fitted: FittedView, partial: np.ndarray, known: np.ndarray) -> dict:
    """The fitted view against the true-geometry view of the same photo: IoU of the known
    masks, and the PSNR (data range 1) of the fitted texels on the texels both observe."""
    both = fitted.known & known
    union = fitted.known | known
    return {
        "known_iou_vs_true": float(both.sum() / max(union.sum(), 1)),
        "psnr_shared_vs_true": psnr_region(fitted.partial, partial, both),
        "known_texels_true": int(known.sum()),
    }


def fitted_inputs(true: ProtocolInputs, cfg: ProtocolConfig, detector=None) -> ProtocolInputs:
    """``true`` (a sample's true-geometry inputs, with its photos) with every view unwrapped
    through the fitted geometry instead: the truths and photos are kept; ``fits`` holds each
    photographed yaw's record (``FittedView.info`` and its agreement with the true view);
    yaws without a fitted view have no partial texture. The photos are the protocol's
    camera-encoded renders, taken as a photo (sRGB) as ``relightify.reconstruct`` takes one."""
    if detector is None:
        from datagen.face_detect import DlibDetector

        detector = DlibDetector()
    partial, known, normals, fits = {}, {}, {}, {}
    for yaw, photo in true.photos.items():
        view = fitted_view(photo, cfg.res, cfg.unwrap_res, cfg.min_cos, cfg.depth_tolerance,
                           detector)  # fmt: skip
        fits[yaw] = dict(view.info)
        if view.fitted:
            fits[yaw].update(_agreement(view, true.partial[yaw], true.known[yaw]))
            partial[yaw], known[yaw], normals[yaw] = view.partial, view.known, view.normals
    return replace(true, partial=partial, known=known, fits=fits, view_normals=normals)
