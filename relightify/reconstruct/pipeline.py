"""Photo -> relightable face: detect, fit, unwrap, complete, export (the paper's Fig. 2).

One face of one photo goes through :func:`reconstruct_face`; :func:`reconstruct` runs a list
of photos (each face into its own folder, written under a temporary name and renamed when
complete, so that a folder that exists is always whole). The steps and their modules:

1. detection and 68 landmarks (:mod:`datagen.face_detect`, dlib's HOG detector and the iBUG
   300-W predictor of ``face-recognition-models``, on a copy of the photo at most
   ``--max-fit-side`` pixels across);
2. the morphable-model fit (:mod:`relightify.reconstruct.fit`): pose, identity, expression and
   the pinhole camera, in the full photo's pixels; with ``--refine``, the photometric
   refinement of :mod:`relightify.reconstruct.refine` (kept only when the landmark error does
   not rise by more than ``--refine-tolerance-px``);
3. the unwrap (:mod:`relightify.reconstruct.unwrap`): every texel of the layout at
   ``--tex-res`` projected into the full-resolution photo through the fitted mesh (depth test,
   normal-to-view cosine at least ``--min-cos``); the model's partial texture is its box mean
   (a texel of the model's resolution is known when at least ``texels.KNOWN_FRACTION`` of
   its sub-texels are, and takes their mean);
4. completion (:mod:`relightify.reconstruct.maps`, :func:`relightify.complete.complete`,
   ``--algorithm``, ``--samples K`` draws in one batch): the per-texel mean of the K
   completions is the result, their standard deviation the uncertainty;
5. the maps at ``--tex-res`` (:mod:`relightify.reconstruct.maps`): the texture is the photo's
   texels where observed and the completion (bilinearly upsampled) where hidden, blended over
   a band of ``texels.BLEND_BAND`` model texels inside the mask edge; the reflectance maps are
   upsampled from the model's resolution (64 px for the compact model), the diffuse albedo
   with the photo's detail where observed (``albedo.albedo_detail``, after dividing out the
   SH shading of the fitted geometry, ``albedo.sh_shading``);
6. the files (:mod:`relightify.reconstruct.export`: maps, OBJ/MTL, glTF, Mitsuba scene) and
   the images (:mod:`relightify.reconstruct.renders`: renders, preview, turntable).

With ``--face-model bfm|flame|lsfm`` (:mod:`relightify.reconstruct.face_models`) the user's
model is fitted instead of the shipped one, the photo unwrapped in its UV layout and resampled
into the shipped layout for completion, and the maps resampled back for export on the user's
mesh (:mod:`relightify.reconstruct.layout_map`); the texture keeps the photo's texels as
unwrapped in the user's layout.

The photo is taken as the model's texture encoding T as it is (sRGB): a photo's exposure and
white balance are then the texture's, which is what a texture of that photo should show.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from relightify.reconstruct.albedo import DETAIL_CLIP, DETAIL_SIGMA
from relightify.reconstruct.texels import (
    BLEND_BAND,
    KNOWN_FRACTION,
    blend_texture,
    downsample_partial,
    extend_outside,
    face_submesh,
    upsample,
)
from uvmaps.conventions import MAP_CHANNELS

__all__ = [
    "FaceResult",
    "ReconstructConfig",
    "ReconstructError",
    "RunSummary",
    "check_config",
    "reconstruct",
    "reconstruct_face",
    "scaled_face",
    "select_faces",
]


class ReconstructError(RuntimeError):
    """A photo that cannot be reconstructed (no face, unreadable); the message names it."""


@dataclass
class ReconstructConfig:
    """Options of ``python -m relightify.reconstruct`` (each photo, each face)."""

    checkpoint: Path | None = None
    """Model checkpoint (default: ``relightify.model.DEFAULT_CHECKPOINT``, the shipped
    ``checkpoints/compact_long``)."""
    algorithm: str = "mcg_ddim"  # = relightify.complete.DEFAULT_ALGORITHM (a test checks)
    """Completion sampler (every one of ``relightify.inpaint``; ``repaint`` runs at 100 levels
    and ``mcg_ddim`` with reflectance_step 2, ``relightify.complete.RECOMMENDED``)."""
    samples: int = 1
    """Completions drawn from the posterior (one batch); K > 1 writes ``*_std`` maps."""
    seed: int = 0
    tex_res: int = 512
    """Square size of the exported texture and maps (a multiple of the model's)."""
    albedo_detail: bool = True
    """Multiply the exported diffuse albedo, where the photo sees it, by the photo's detail
    (``albedo.albedo_detail``: the texture over a smooth shading estimate); the 64 px maps
    alone lose brows, lips and pores."""
    albedo_detail_sigma: float = DETAIL_SIGMA
    """Scale, in model texels, of the Gaussian over which the shading is taken as smooth: the
    albedo's detail finer than it comes from the photo, the coarser level from the model."""
    albedo_detail_clip: float = DETAIL_CLIP
    """The photo's detail scales the albedo by at most this factor either way."""
    albedo_delight: bool = True
    """Before taking its detail, divide the photo by the shading that the fitted geometry and
    the completed normals explain under a fitted order-2 SH light (``albedo.sh_shading``), so
    that less of the photo's lighting goes into the albedo (the shipped face model only: a
    user's model keeps the local ratio alone)."""
    refine: bool = False
    """After the landmark fit, refine pose, shape, SH light and albedo photometrically
    (``relightify.reconstruct.refine``). Off by default: measured (README), it lowers the
    pose error on synthetic photos but raises the landmark error, so the rejection rule
    keeps the landmark fit on every measured photo; ``--refine --refine-tolerance-px inf``
    keeps the refinement."""
    refine_tolerance_px: float = 0.05
    """Keep the landmark fit when the refinement raises its landmark error by more than this
    many pixels (``inf``: always keep the refinement)."""
    min_cos: float = 0.4
    """Unwrap: a texel is observed when its normal faces the camera with at least this cosine."""
    max_fit_side: int = 1024
    """Detection and fitting see the photo downscaled to at most this many pixels across."""
    all_faces: bool = False
    """Reconstruct every face found (``<photo>_face<i>``), not only the largest."""
    overwrite: bool = False
    """Replace an output folder that exists (otherwise it is refused)."""
    relight_envmap: str = "studio_3point"
    """Shipped environment map of ``render_relit.png`` and ``scene.xml``."""
    preview_envmaps: tuple[str, ...] = ("overcast_01", "sunsky_elev30_az120_t3")
    """Shipped environment maps of the relit panels of ``preview.png``."""
    render_spp: int = 128
    """Samples per pixel of the relit renders (128 has half the Monte Carlo noise of 32;
    ``benchmarks/bench_relit_spp.py`` measures noise and cost)."""
    turntable_frames: int = 24
    """Frames of ``turntable.gif`` (0: none)."""
    threads: int | None = None
    """torch CPU threads (default: torch's)."""
    device: str = "auto"
    """torch device: auto, cpu, cuda, cuda:N, mps."""
    face_model: Literal["default", "bfm", "flame", "lsfm"] = "default"
    """Morphable model to fit: the shipped CC0 one, or the user's Basel Face Model 2017/2019
    (HDF5), FLAME (pickle) or LSFM (.mat) file of ``--face-model-file``. A user's model is
    unwrapped in its own UV layout, resampled into the shipped layout for completion and back
    for export on its own mesh (``relightify.reconstruct.layout_map``)."""
    face_model_file: Path | None = None
    """The user's model file (with ``--face-model bfm``, ``flame`` or ``lsfm``)."""
    face_model_uv_obj: Path | None = None
    """An OBJ of the user's model mesh (the same ``v`` lines in the same order) with ``vt``
    texture coordinates: its UV layout, which the unwrap needs (the model files have none)."""
    landmark_vertices: Path | None = None
    """The user's model's 68 iBUG landmark vertex indices (a .npy array or a text file of
    integers, indices into the model file's vertices); needed by a user's model."""


@dataclass
class FaceResult:
    """One written face: its folder, the fit's landmark error, the seconds of each stage."""

    folder: Path
    landmark_error_px: float
    stage_seconds: dict[str, float] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


# ---------------------------------------------------------------------------- one face


def _output_name(photo: Path, index: int | None) -> str:
    return photo.stem if index is None else f"{photo.stem}_face{index}"


def _finish_folder(tmp: Path, final: Path, overwrite: bool) -> None:
    if final.exists():
        if not overwrite:
            raise ReconstructError(f"{final} exists (pass --overwrite to replace it)")
        shutil.rmtree(final)
    tmp.rename(final)


class _StageClock:
    """The seconds of each stage of one face, each from the previous lap (for ``fit.json``)."""

    def __init__(self, detect_seconds: float) -> None:
        self.seconds: dict[str, float] = {"detect": round(detect_seconds, 3)}
        self._last = time.perf_counter()

    def lap(self, stage: str) -> None:
        now = time.perf_counter()
        self.seconds[stage] = round(now - self._last, 3)
        self._last = now


@dataclass
class _Texels:
    """The photo unwrapped at ``--tex-res`` through the fitted mesh: the partial texture, its
    known mask and the face region in the shipped layout (what completion and export take),
    and for a user's model the same three in its own layout as unwrapped (``user``)."""

    mesh: object
    raster: object
    partial_hi: np.ndarray
    known_hi: np.ndarray
    region_hi: np.ndarray
    user: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None


def _refine(face_model, fit, image: np.ndarray, landmarks, cfg: ReconstructConfig):
    """``--refine``: the photometric refinement of the landmark fit -> (the fit to use, the
    ``refine`` record of ``fit.json``, warnings); a refinement that cannot run is skipped."""
    from relightify.reconstruct.refine import RefineConfig, RefineError, refine_fit

    record: dict = {"enabled": True}
    try:
        refine_cfg = RefineConfig(reject_tolerance_px=cfg.refine_tolerance_px)
        refined = refine_fit(face_model, fit, image, landmarks, refine_cfg)
    except RefineError as err:
        record.update(kept=False, reason=str(err))
        return fit, record, [f"photometric refinement skipped: {err}"]
    record.update(refined.to_json())
    if not refined.kept:
        return refined.fit, record, [f"photometric refinement rejected: {refined.reason}"]
    return refined.fit, record, []


def _unwrap_face(face_model, fit, image: np.ndarray, cfg: ReconstructConfig, transfer) -> _Texels:
    """The fitted mesh's face region and the photo's texels through it (module notes, step 3);
    with a user's model (``transfer``) resampled into the shipped layout."""
    from datagen.uv_raster import rasterize_uv
    from relightify.reconstruct.unwrap import unwrap
    from relightify.reconstruct.views import geometry_buffers

    mesh = face_submesh(face_model.mesh(fit.identity, fit.expression, name="face"))
    buffers = geometry_buffers(mesh, fit.camera, image)
    raster = rasterize_uv(mesh, cfg.tex_res)
    partial_hi, known_hi = unwrap(buffers, fit.camera, raster, min_cos=cfg.min_cos)
    region_hi = raster.covered | known_hi
    if transfer is None:
        return _Texels(mesh, raster, partial_hi, known_hi, region_hi)
    # The photo in the user's layout (kept for export), then in the shipped layout.
    user = (partial_hi, known_hi, region_hi)
    partial_hi, known_hi = transfer.to_shipped.resample_known(partial_hi, known_hi)
    region_hi = transfer.to_shipped.valid | known_hi
    return _Texels(mesh, raster, partial_hi, known_hi, region_hi, user)


def _to_user_layout(final: dict, std_maps: dict | None, transfer, user, tex_res: int, res: int):
    """The exported maps (and standard deviations) resampled into the user's layout, the
    texture the photo's own texels where the user's layout saw them (not resampled twice)."""
    user_partial_hi, user_known_hi, user_region_hi = user
    final = transfer.maps_to_user(final)
    band = BLEND_BAND * tex_res / res
    final["texture"] = extend_outside(
        blend_texture(user_partial_hi, user_known_hi, final["texture"], band), user_region_hi
    )
    if std_maps is not None:
        std_maps = {n: transfer.to_user.resample(upsample(s, tex_res))
                    for n, s in std_maps.items()}  # fmt: skip
        std_maps = {n: extend_outside(np.maximum(s, 0.0), transfer.to_user.valid)
                    for n, s in std_maps.items()}  # fmt: skip
    return final, std_maps


def _fit_record(photo, face, fit, refinement: dict, face_setup, cfg: ReconstructConfig, res: int,
                observed_share: float, delight: bool, files: list[str], seconds: dict,
                warnings: list[str], fitting_scale: float) -> dict:  # fmt: skip
    """What ``fit.json`` holds of one face."""
    h, w = photo.image.shape[:2]
    return {
        "photo": str(photo.path),
        "photo_size": [w, h],
        "photo_notes": photo.notes,
        "detector_score": float(face.score),
        "face_box": [float(v) for v in np.asarray(face.box, float)],
        "fit": fit.to_json(),
        "refine": refinement,
        "model": {"checkpoint": str(cfg.checkpoint or "default"), "res": res},
        "face_model": face_setup.record,
        "unwrap": {
            "tex_res": cfg.tex_res,
            "min_cos": cfg.min_cos,
            "observed_share_of_face": observed_share,
            "known_fraction_rule": KNOWN_FRACTION,
        },
        "completion": {"algorithm": cfg.algorithm, "samples": cfg.samples, "seed": cfg.seed},
        "albedo_detail": {
            "enabled": cfg.albedo_detail,
            "sigma_model_texels": cfg.albedo_detail_sigma,
            "clip": cfg.albedo_detail_clip,
            "sh_delight": delight,
        },
        "files": sorted(files),
        "stage_seconds": seconds,
        "warnings": warnings,
        "fitting_scale": fitting_scale,
    }


def _write_face(out: Path, photo, fit, texels: _Texels, mean, std, transfer,
                cfg: ReconstructConfig, res: int, clock: _StageClock):  # fmt: skip
    """Steps 5 and 6 of the module notes: the maps at ``--tex-res`` from the completions'
    ``mean`` and ``std`` (for a user's model back in its layout), their files and the images
    -> (the files written, the observed share of the face region, whether the photo was
    divided by its SH shading)."""
    from envmaps import DEFAULT_FOLDER
    from relightify.reconstruct import export, maps, renders

    delight = cfg.albedo_detail and cfg.albedo_delight and transfer is None
    final = maps.export_maps(
        mean, texels.partial_hi, texels.known_hi, texels.region_hi, cfg.tex_res, res,
        cfg.albedo_detail_sigma if cfg.albedo_detail else None, cfg.albedo_detail_clip,
        texels.raster if delight else None,
    )  # fmt: skip
    observed_share = float(texels.known_hi[texels.region_hi].mean())
    std_maps = None
    if cfg.samples > 1:
        std_maps = {n: std[..., a:b] for n, (a, b) in MAP_CHANNELS.items()}
    shown = (texels.partial_hi, texels.known_hi, texels.region_hi)
    if transfer is not None:
        final, std_maps = _to_user_layout(final, std_maps, transfer, texels.user, cfg.tex_res,
                                          res)  # fmt: skip
        shown = texels.user
    files = export.write_all(out, texels.mesh, final, std_maps, known_mask=shown[1],
                             camera=fit.camera,
                             envmap_path=DEFAULT_FOLDER / f"{cfg.relight_envmap}.exr")  # fmt: skip
    clock.lap("export")
    files += renders.write_renders(out, photo, fit, texels.mesh, final, *shown,
                                   std if cfg.samples > 1 else None, cfg)  # fmt: skip
    clock.lap("render")
    return files, observed_share, delight


def reconstruct_face(
    photo, face, model, cfg: ReconstructConfig, out: Path, detect_seconds: float = 0.0,
    fitting_scale: float = 1.0, face_setup=None,
) -> FaceResult:  # fmt: skip
    """Reconstruct one detected face of a :class:`relightify.reconstruct.photo.Photo` into
    the folder ``out`` (created; it must not exist): every file of the module notes.
    ``detect_seconds`` and ``fitting_scale`` (of the detection, done per photo by the caller)
    go into ``fit.json``. ``face_setup``: the morphable model fitted
    (:func:`relightify.reconstruct.face_models.prepare_face_model` of ``cfg`` when None); a
    user's model is unwrapped in its own layout and its maps resampled through its
    :class:`~relightify.reconstruct.face_models.LayoutTransfer`."""
    from datagen.face_model import FaceModel
    from relightify.reconstruct import maps
    from relightify.reconstruct.face_models import prepare_face_model
    from relightify.reconstruct.fit import fit_landmarks

    clock = _StageClock(detect_seconds)
    if face_setup is None:
        face_setup = prepare_face_model(cfg)
    transfer = face_setup.transfer
    if transfer is not None and transfer.res != cfg.tex_res:
        raise ValueError(f"the face model's layout transfer is for --tex-res {transfer.res}, "
                         f"not {cfg.tex_res}")  # fmt: skip
    h, w = photo.image.shape[:2]
    fit = fit_landmarks(face_setup.model, face.landmarks, w, h)
    warnings = list(getattr(fit, "warnings", []))
    clock.lap("fit")
    image = photo.image.astype(np.float32) / 255.0
    refinement: dict = {"enabled": cfg.refine}
    if cfg.refine:
        fit, refinement, refine_warnings = _refine(face_setup.model, fit, image, face.landmarks,
                                                   cfg)  # fmt: skip
        warnings += refine_warnings
        clock.lap("refine")

    texels = _unwrap_face(face_setup.model, fit, image, cfg, transfer)
    res = model.res
    partial, known = downsample_partial(texels.partial_hi, texels.known_hi, res)
    layout = FaceModel.default().face_mask_texture(res)
    known &= layout
    clock.lap("unwrap")
    if not known.any():
        raise ReconstructError("no texel of the face is visible in the photo after the fit")
    mean, std = maps.posterior_stats(maps.complete_maps(model, partial, known, layout, cfg))
    clock.lap("complete")

    files, observed_share, delight = _write_face(out, photo, fit, texels, mean, std, transfer,
                                                 cfg, res, clock)  # fmt: skip
    record = _fit_record(photo, face, fit, refinement, face_setup, cfg, res, observed_share,
                         delight, files, clock.seconds, warnings, fitting_scale)  # fmt: skip
    (out / "fit.json").write_text(json.dumps(record, indent=1) + "\n")
    return FaceResult(out, float(fit.landmark_error_px), clock.seconds, warnings)


# ---------------------------------------------------------------------------- the run


@dataclass
class RunSummary:
    """What :func:`reconstruct` did: the faces written and the photos that failed (why)."""

    written: list[FaceResult] = field(default_factory=list)
    failed: dict[str, str] = field(default_factory=dict)


def select_faces(faces: list, all_faces: bool) -> list[tuple[int | None, object]]:
    """The largest face (by box area; index None), or every face largest first (0, 1, ...)."""

    def area(face) -> float:
        x0, y0, x1, y1 = np.asarray(face.box, float)
        return (x1 - x0) * (y1 - y0)

    order = sorted(faces, key=area, reverse=True)
    if not all_faces:
        return [(None, order[0])]
    return list(enumerate(order))


def scaled_face(face, scale: float):
    """A face detected on the fitting copy, in the full photo's pixels."""
    from datagen.face_detect import Face

    if scale == 1.0:
        return face
    return Face(np.asarray(face.box) / scale, face.score, np.asarray(face.landmarks) / scale)


def check_config(cfg: ReconstructConfig, out: Path) -> None:
    """Refuse bad options before any work (ValueError naming the option)."""
    from uvmaps.image_io import output_folder_problem

    if cfg.samples < 1:
        raise ValueError(f"--samples must be at least 1, got {cfg.samples}")
    if cfg.tex_res < 16 or cfg.tex_res > 8192:
        raise ValueError(f"--tex-res must lie in [16, 8192], got {cfg.tex_res}")
    if not 0.0 <= cfg.min_cos < 1.0:
        raise ValueError(f"--min-cos must lie in [0, 1), got {cfg.min_cos}")
    if not cfg.refine_tolerance_px >= 0.0:
        raise ValueError(f"--refine-tolerance-px must be at least 0, got {cfg.refine_tolerance_px}")
    if not cfg.albedo_detail_sigma > 0:
        raise ValueError(f"--albedo-detail-sigma must be above 0, got {cfg.albedo_detail_sigma}")
    if not cfg.albedo_detail_clip >= 1:
        raise ValueError(f"--albedo-detail-clip must be at least 1, got {cfg.albedo_detail_clip}")
    if cfg.max_fit_side < 64:
        raise ValueError(f"--max-fit-side must be at least 64, got {cfg.max_fit_side}")
    if cfg.threads is not None and cfg.threads < 1:
        raise ValueError(f"--threads must be at least 1, got {cfg.threads}")
    if cfg.render_spp < 1 or cfg.turntable_frames < 0:
        raise ValueError("--render-spp must be at least 1 and --turntable-frames at least 0")
    from envmaps import DEFAULT_FOLDER

    for name in (cfg.relight_envmap, *cfg.preview_envmaps):
        if not (DEFAULT_FOLDER / f"{name}.exr").is_file():
            raise ValueError(f"{name}: not a shipped environment map (see envmaps/README.md)")
    problem = output_folder_problem(out)
    if problem:
        raise ValueError(f"--out {out}: {problem}")
    from relightify.reconstruct.face_models import check_face_model_flags

    check_face_model_flags(cfg)
    from relightify.inpaint import algorithm as sampler_module

    try:
        sampler_module(cfg.algorithm)
    except (KeyError, ValueError) as err:
        raise ValueError(f"--algorithm {cfg.algorithm}: {err}") from None


def _load_model(cfg: ReconstructConfig, model, device):
    """``model``, or the checkpoint of ``cfg``, on ``device`` in evaluation mode."""
    if model is None:
        from relightify.model import DEFAULT_CHECKPOINT, LatentModel

        model = LatentModel.from_checkpoint(cfg.checkpoint or DEFAULT_CHECKPOINT)
    return model.to(device).eval()


def _face_folder(out: Path, name: str, cfg: ReconstructConfig, photo, face, model, scale: float,
                 detect_seconds: float, face_setup) -> FaceResult:  # fmt: skip
    """:func:`reconstruct_face` into ``out/name``, written as ``.<name>.partial`` and renamed
    when complete (removed if anything fails)."""
    final = out / name
    if final.exists() and not cfg.overwrite:
        raise ReconstructError(f"{final} exists (pass --overwrite to replace it)")
    tmp = out / f".{name}.partial"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    try:
        result = reconstruct_face(photo, scaled_face(face, scale), model, cfg, tmp,
                                  detect_seconds, scale, face_setup)  # fmt: skip
        _finish_folder(tmp, final, cfg.overwrite)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    result.folder = final
    return result


def _reconstruct_photo(path: Path, repeat: int, out: Path, cfg: ReconstructConfig, model,
                       detector, face_setup, summary: RunSummary) -> None:  # fmt: skip
    """Every face asked for in the photo at ``path`` (the ``repeat``-th photo of its stem,
    from 0) into ``summary.written``, one folder each."""
    from tqdm import tqdm

    from relightify.reconstruct.photo import fitting_image, read_photo

    photo = read_photo(path)
    small, scale = fitting_image(photo.image, cfg.max_fit_side)
    t0 = time.perf_counter()
    faces = detector.detect(small)
    detect_seconds = time.perf_counter() - t0
    if not faces:
        raise ReconstructError(f"{path}: no face found")
    for index, face in select_faces(faces, cfg.all_faces):
        name = _output_name(path, index)
        if repeat:
            name = f"{name}_{repeat}"
        result = _face_folder(out, name, cfg, photo, face, model, scale, detect_seconds,
                              face_setup)  # fmt: skip
        for warning in result.warnings:
            tqdm.write(f"relightify.reconstruct: warning: {name}: {warning}")
        summary.written.append(result)


def reconstruct(
    photos: list[Path], out: Path, cfg: ReconstructConfig, *, model=None, detector=None,
    progress: bool = True,
) -> RunSummary:  # fmt: skip
    """Reconstruct every face asked for in every photo into ``out/<photo stem>[_face<i>]``.

    A photo that fails (unreadable, no face, a fit that sees nothing) is named in the
    summary and the others go on; each folder is written as ``.<name>.partial`` and renamed
    when complete. ``model`` and ``detector`` override the checkpoint and dlib."""
    import torch
    from tqdm import tqdm

    from datagen.face_detect import DlibDetector, LandmarkError
    from relightify.devices import torch_device
    from relightify.reconstruct.face_models import prepare_face_model
    from relightify.reconstruct.photo import PhotoError, list_photos

    check_config(cfg, out)
    device = torch_device(cfg.device)
    paths = list_photos(photos)
    face_setup = prepare_face_model(cfg)
    if cfg.threads is not None:
        torch.set_num_threads(cfg.threads)
    model = _load_model(cfg, model, device)
    detector = detector if detector is not None else DlibDetector()
    out.mkdir(parents=True, exist_ok=True)
    summary = RunSummary()
    stems: dict[str, int] = {}
    for path in tqdm(paths, desc="reconstruct", unit="photo", disable=not progress):
        repeat = stems.get(path.stem, 0)
        stems[path.stem] = repeat + 1
        try:
            _reconstruct_photo(path, repeat, out, cfg, model, detector, face_setup, summary)
        except (PhotoError, LandmarkError, ReconstructError) as err:
            message = str(err) if str(path) in str(err) else f"{path}: {err}"
            summary.failed[str(path)] = message
            tqdm.write(f"relightify.reconstruct: error: {message}")
    return summary
