"""The morphable model a reconstruction fits: the shipped CC0 one, or the user's by flag.

``--face-model {default,bfm,flame,lsfm}`` with ``--face-model-file`` loads a Basel Face Model
2017/2019 (HDF5), a FLAME pickle or an LSFM .mat through :mod:`datagen.face_model_io`;
``--face-model-uv-obj`` gives its UV layout (an OBJ of the same mesh with ``vt`` lines, the
loader's ``uv_obj=``) and ``--landmark-vertices`` its iBUG-68 vertex map (a ``.npy`` array or a
text file of 68 vertex indices of the model file, before any UV-seam split). The fit needs
only the landmarks; the unwrap needs the UV layout, so a model without one is refused before
any photo is read.

The diffusion prior knows only the shipped layout, so a user's model comes with a
:class:`LayoutTransfer` (:mod:`relightify.reconstruct.layout_map`): the photo is unwrapped in
the user's layout, resampled into the shipped one for completion, and the completed maps are
resampled back for export on the user's own mesh. Errors are :class:`ValueError` naming the
flag, so that ``python -m relightify.reconstruct`` reports them and exits with status 2.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from datagen.face_model import FaceModel, FaceModelError
from datagen.face_model_io import LandmarkMapError
from datagen.mesh import MeshData
from relightify.reconstruct.layout_map import LayoutMap, ModelAlignment, align_models, layout_map
from relightify.reconstruct.texels import extend_outside, face_submesh

__all__ = [
    "FACE_MODEL_KINDS",
    "FaceModelSetup",
    "LayoutTransfer",
    "build_layout_transfer",
    "check_face_model_flags",
    "load_user_model",
    "prepare_face_model",
    "read_landmark_vertices",
]

FACE_MODEL_KINDS = ("default", "bfm", "flame", "lsfm")
N_LANDMARKS = 68


# ----------------------------------------------------------------------------- flags


def read_landmark_vertices(path: str | Path, n_vertices: int | None = None) -> np.ndarray:
    """The 68 iBUG landmark vertex indices (68,) int64 of ``path``: a ``.npy`` array (no
    pickles) or a text file of integers (whitespace or comma separated, ``#`` comments).
    With ``n_vertices``, each index must lie in [0, n_vertices). Errors name the flag."""
    flag = "--landmark-vertices"
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{flag} {path}: no such file")
    try:
        if path.suffix.lower() == ".npy":
            values = np.load(path, allow_pickle=False)
        else:
            text = path.read_text(encoding="utf-8").replace(",", " ")
            lines = (line.split("#", 1)[0] for line in text.splitlines())
            values = np.array([float(x) for line in lines for x in line.split()])
    except (OSError, ValueError, UnicodeDecodeError) as err:
        raise ValueError(f"{flag} {path}: not a readable .npy or text file ({err})") from None
    values = np.asarray(values)
    if values.dtype.kind not in "iuf" or values.size != N_LANDMARKS:
        raise ValueError(
            f"{flag} {path}: needs {N_LANDMARKS} vertex indices (iBUG-68 order), got "
            f"{values.size} values of type {values.dtype}"
        )
    values = values.ravel()
    if not np.all(np.isfinite(values)) or not np.array_equal(values, np.round(values)):
        raise ValueError(f"{flag} {path}: vertex indices must be whole numbers")
    index = values.astype(np.int64)
    bad = index < 0
    if n_vertices is not None:
        bad |= index >= n_vertices
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        limit = "at least 0" if n_vertices is None else f"in [0, {n_vertices - 1}]"
        raise ValueError(
            f"{flag} {path}: landmark {k} is vertex {index[k]}; a vertex index must lie "
            f"{limit}" + ("" if n_vertices is None else f" (the model has {n_vertices} vertices)")
        )
    return index


def check_face_model_flags(cfg) -> None:
    """Refuse inconsistent face-model flags of a :class:`ReconstructConfig` before any work
    (the files' contents are checked when the model loads)."""
    kind = cfg.face_model
    if kind not in FACE_MODEL_KINDS:
        raise ValueError(f"--face-model must be one of {', '.join(FACE_MODEL_KINDS)}, got {kind}")
    given = {
        "--face-model-file": cfg.face_model_file,
        "--face-model-uv-obj": cfg.face_model_uv_obj,
        "--landmark-vertices": cfg.landmark_vertices,
    }
    if kind == "default":
        extra = [flag for flag, value in given.items() if value is not None]
        if extra:
            raise ValueError(
                f"{extra[0]} is for a user-supplied model: pass --face-model bfm, flame or lsfm "
                "(the default model ships with its own layout and landmarks)"
            )
        return
    for flag in ("--face-model-file", "--landmark-vertices"):
        if given[flag] is None:
            raise ValueError(
                f"--face-model {kind} needs {flag}"
                + (
                    " (a .npy or text file of the 68 iBUG landmark vertex indices)"
                    if flag == "--landmark-vertices"
                    else " (the model file)"
                )
            )
    for flag, value in given.items():
        if value is not None and not Path(value).is_file():
            raise ValueError(f"{flag} {value}: no such file")
    read_landmark_vertices(cfg.landmark_vertices)


def load_user_model(cfg) -> FaceModel:
    """The model of ``--face-model`` (not ``default``) with its UVs and landmark map; a
    ``ValueError`` naming the flag and file for anything unreadable or inconsistent."""
    from datagen import face_model_io

    check_face_model_flags(cfg)
    loader = {"bfm": face_model_io.load_bfm, "flame": face_model_io.load_flame,
              "lsfm": face_model_io.load_lsfm}[cfg.face_model]  # fmt: skip
    index = read_landmark_vertices(cfg.landmark_vertices)
    try:
        return loader(cfg.face_model_file, uv_obj=cfg.face_model_uv_obj, landmark_vertices=index)
    except LandmarkMapError as err:
        raise ValueError(f"--landmark-vertices {cfg.landmark_vertices}: {err}") from None
    except FaceModelError as err:
        raise ValueError(f"--face-model {cfg.face_model} --face-model-file: {err}") from None
    except (OSError, MemoryError) as err:
        raise ValueError(
            f"--face-model-file {cfg.face_model_file}: cannot be read ({err})"
        ) from None


# ----------------------------------------------------------------------------- layouts


@dataclass
class LayoutTransfer:
    """A user layout and the shipped one at one texture size (``res`` x ``res``):
    ``to_shipped`` maps the shipped face region's texels into the user layout (for the
    unwrapped photo), ``to_user`` the user layout's texels into the shipped one (for the
    completed maps); ``alignment`` the user mean mesh warped onto the shipped mean mesh."""

    res: int
    alignment: ModelAlignment
    to_shipped: LayoutMap
    to_user: LayoutMap
    seconds: float

    def maps_to_user(self, maps: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Shipped-layout maps {name: (res, res, C) model space [0, 1]} in the user layout;
        the normals turned into the user's tangent frames; a texel with no partner takes the
        nearest one that has (:func:`~relightify.reconstruct.texels.extend_outside`)."""
        out = {}
        for name, image in maps.items():
            if name == "normals":
                moved = self.to_user.resample_normals(image)
            else:
                moved = self.to_user.resample(image)
            out[name] = extend_outside(np.clip(moved, 0.0, 1.0), self.to_user.valid)
        return out

    def to_json(self) -> dict:
        """Sizes, coverage and the alignment, for ``fit.json``."""
        shipped = self.to_shipped
        distance = shipped.distance[shipped.valid]
        return {
            "res": self.res,
            "shipped_face_texels_with_partner": float(shipped.valid.mean()),
            "user_texels_with_partner": int(self.to_user.valid.sum()),
            "mean_partner_distance_mm": 1000.0 * float(distance.mean() if distance.size else 0),
            "seconds": round(self.seconds, 3),
            **self.alignment.to_json(),
        }


def _shipped_face_mesh(shipped: FaceModel) -> MeshData:
    return face_submesh(shipped.mesh(name=f"{shipped.name} (mean)"))


def build_layout_transfer(
    user: FaceModel, res: int, shipped: FaceModel | None = None, smoothing: float = 0.0
) -> LayoutTransfer:
    """Both texel maps between ``user``'s layout and the shipped model's face region at
    ``res`` (:mod:`relightify.reconstruct.layout_map`), on the mean meshes aligned by their
    landmark vertices (:func:`~relightify.reconstruct.layout_map.align_models`)."""
    t0 = time.perf_counter()
    shipped = shipped or FaceModel.default()
    if user.uv is None:
        raise ValueError(
            f"{user.name}: the model has no UV layout; the unwrap needs one: pass "
            "--face-model-uv-obj (an OBJ of the same mesh with vt coordinates)"
        )
    if user.landmark_vertices is None:
        raise ValueError(f"{user.name}: the model has no landmark vertices (--landmark-vertices)")
    alignment = align_models(user.mean_vertices, user.landmark_vertices, shipped.mean_vertices,
                             shipped.landmark_vertices, smoothing)  # fmt: skip
    warped = MeshData(alignment.vertices, user.faces, user.uv, name=f"{user.name} (warped)")
    target = _shipped_face_mesh(shipped)
    to_shipped = layout_map(target, warped, res)
    to_user = layout_map(warped, target, res)
    return LayoutTransfer(res, alignment, to_shipped, to_user, time.perf_counter() - t0)


@dataclass
class FaceModelSetup:
    """The model a run fits, its :class:`LayoutTransfer` (None for the shipped model) and
    what ``fit.json`` records of it."""

    model: FaceModel
    kind: str = "default"
    transfer: LayoutTransfer | None = None
    record: dict = field(default_factory=dict)


def prepare_face_model(cfg) -> FaceModelSetup:
    """Load the model of ``cfg`` (a :class:`ReconstructConfig`) and, for a user's model,
    build its layout transfer at ``--tex-res`` (once per run, shared by every photo)."""
    check_face_model_flags(cfg)
    if cfg.face_model == "default":
        model = FaceModel.default()
        record = {"kind": "default", "name": Path(model.name).name}
        return FaceModelSetup(model, "default", None, record)
    model = load_user_model(cfg)
    transfer = build_layout_transfer(model, cfg.tex_res)
    if not transfer.to_shipped.valid.any():
        raise ValueError(
            f"--face-model-file {cfg.face_model_file}: no texel of the shipped face layout finds "
            "a partner on the model's surface; check --landmark-vertices (iBUG-68 order)"
        )
    record = {
        "kind": cfg.face_model,
        "name": Path(cfg.face_model_file).name,
        "file": str(cfg.face_model_file),
        "uv_obj": None if cfg.face_model_uv_obj is None else str(cfg.face_model_uv_obj),
        "landmark_vertices_file": str(cfg.landmark_vertices),
        "n_vertices": model.n_vertices,
        "n_identity": model.n_identity,
        "n_expression": model.n_expression,
        "expression_kind": model.expression_kind,
        "layout_transfer": transfer.to_json(),
    }
    return FaceModelSetup(model, cfg.face_model, transfer, record)
