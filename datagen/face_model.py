"""A linear face morphable model: identity PCA plus expression blendshapes, with a UV layout.

``FaceModel.default()`` loads the shipped model (``datagen/data/face_model.npz``, CC0, derived
from MakeHuman; see ``datagen/data/FACE_MODEL_LICENSE.md`` and :mod:`datagen.build_face_model`).
Models of other origins (BFM, FLAME, LSFM) load into the same class through
:mod:`datagen.face_model_io`.

Shape of a face, metres, in the model frame (+Y up, the face looks towards +Z):

    vertices = mean + sum_k identity[k] * identity_std[k] * identity_basis[k]
                    + sum_j expression[j] * expression_basis[j]

``identity`` is in units of standard deviations, so ``identity ~ N(0, I)`` samples the model's
population. For the shipped model ``expression`` holds ARKit-named blendshape weights in [0, 1];
for PCA expression models (BFM, FLAME) it is in standard deviations like ``identity``
(``expression_kind`` says which).

Vertex lists follow :class:`datagen.mesh.MeshData`: a UV seam is a pair of vertices with the
same position, so the model's arrays are already split along its seams.
"""

from __future__ import annotations

import functools
import json
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datagen.mesh import MeshData

__all__ = [
    "DEFAULT_MODEL_PATH",
    "FaceModel",
    "FaceModelError",
    "FaceParams",
    "save_npz_deterministic",
]

DEFAULT_MODEL_PATH = Path(__file__).resolve().parent / "data" / "face_model.npz"
N_LANDMARKS = 68
REQUIRED_KEYS = ("mean_vertices", "faces", "identity_basis", "identity_std")
KNOWN_KEYS = (
    *REQUIRED_KEYS,
    "expression_basis",
    "expression_names",
    "uv",
    "face_mask",
    "landmark_vertices",
    "mirror_vertex",
    "variance_explained",
    "metadata",
)


class FaceModelError(ValueError):
    """A face-model file or argument that cannot be used; the message names the file and key."""


@dataclass
class FaceParams:
    """Coefficients of one face: ``identity`` (n_identity,) in standard deviations and
    ``expression`` (n_expression,). Sizes come from the model (:meth:`zeros`, :meth:`sample`)."""

    identity: np.ndarray
    expression: np.ndarray

    @classmethod
    def zeros(cls, model: FaceModel) -> FaceParams:
        """The mean face with a neutral expression."""
        return cls(np.zeros(model.n_identity), np.zeros(model.n_expression))

    @classmethod
    def sample(
        cls, model: FaceModel, rng: np.random.Generator, expression_sparsity: float = 0.8
    ) -> FaceParams:
        """A random identity and expression (see :meth:`FaceModel.sample_expression`)."""
        return cls(
            model.sample_identity(rng),
            model.sample_expression(rng, sparsity=expression_sparsity),
        )


class FaceModel:
    """A linear 3D morphable model of the head.

    Arrays (V vertices, F triangles, K identity and E expression components):
    ``mean_vertices`` (V, 3) metres; ``faces`` (F, 3) counter-clockwise from outside;
    ``uv`` (V, 2) or None; ``face_mask`` (F,) bool, the triangles of the face region with a
    fold-free UV layout; ``identity_basis`` (K, V, 3) unit-norm directions with
    ``identity_std`` (K,) metres; ``expression_basis`` (E, V, 3) metres per unit coefficient;
    ``landmark_vertices`` (68,) iBUG-68 vertex indices or None; ``mirror_vertex`` (V,) the
    left/right mirror vertex of each vertex or None; ``variance_explained`` (K,) cumulative.
    """

    def __init__(
        self,
        mean_vertices: np.ndarray,
        faces: np.ndarray,
        identity_basis: np.ndarray,
        identity_std: np.ndarray,
        expression_basis: np.ndarray | None = None,
        expression_names: list[str] | None = None,
        *,
        uv: np.ndarray | None = None,
        face_mask: np.ndarray | None = None,
        landmark_vertices: np.ndarray | None = None,
        mirror_vertex: np.ndarray | None = None,
        variance_explained: np.ndarray | None = None,
        expression_kind: str = "blendshape",
        name: str = "face model",
        extras: dict[str, np.ndarray] | None = None,
        metadata: dict | None = None,
    ) -> None:
        self.name = name
        self.extras = dict(extras or {})
        """Other arrays of the model file (e.g. ``source_vertex``, ``eye_centres``), kept as is."""
        self.metadata = dict(metadata or {})
        self.mean_vertices = _readonly(np.asarray(mean_vertices, np.float32))
        n = len(self.mean_vertices)
        self.faces = _readonly(np.asarray(faces, np.int64))
        self.identity_basis = _readonly(np.asarray(identity_basis, np.float32))
        self.identity_std = _readonly(np.asarray(identity_std, np.float32).ravel())
        if expression_basis is None:
            expression_basis = np.zeros((0, n, 3), np.float32)
        self.expression_basis = _readonly(np.asarray(expression_basis, np.float32))
        e = len(self.expression_basis)
        self.expression_names = list(expression_names or [f"expression_{j:03d}" for j in range(e)])
        if expression_kind not in ("blendshape", "pca"):
            raise FaceModelError(f"{name}: expression_kind must be 'blendshape' or 'pca'")
        self.expression_kind = expression_kind
        self.uv = None if uv is None else _readonly(np.asarray(uv, np.float32))
        if face_mask is None:
            face_mask = np.ones(len(self.faces), bool)
        self.face_mask = _readonly(np.asarray(face_mask, bool))
        self.landmark_vertices = _optional_index(landmark_vertices)
        self.mirror_vertex = _optional_index(mirror_vertex)
        if variance_explained is not None:
            variance_explained = _readonly(np.asarray(variance_explained, np.float64))
        self.variance_explained = variance_explained
        self._check()
        # Flat, std-scaled copies for the matrix products (metres per unit coefficient).
        self._identity = (
            self.identity_basis.reshape(self.n_identity, -1) * self.identity_std[:, None]
        )
        self._expression = self.expression_basis.reshape(e, 3 * n)

    # ------------------------------------------------------------------ construction

    @classmethod
    @functools.cache
    def default(cls) -> FaceModel:
        """The shipped CC0 model (loaded once and shared; its arrays are read-only)."""
        return cls.load(DEFAULT_MODEL_PATH)

    @classmethod
    def load(cls, path: str | Path) -> FaceModel:
        """Read a model written by :meth:`save` or by ``python -m datagen.build_face_model``."""
        path = Path(path)
        if not path.is_file():
            raise FaceModelError(f"{path}: no such face-model file")
        try:
            with np.load(path, allow_pickle=False) as data:
                arrays = {k: data[k] for k in data.files}
        except (OSError, ValueError, zipfile.BadZipFile) as err:
            raise FaceModelError(f"{path}: not a readable .npz face model ({err})") from err
        return cls.from_arrays(arrays, name=str(path))

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], name: str = "face model") -> FaceModel:
        """Build from the arrays of a model file (keys as written by :meth:`to_arrays`)."""
        missing = [k for k in REQUIRED_KEYS if k not in arrays]
        if missing:
            raise FaceModelError(f"{name}: missing key {missing[0]!r} (needs {REQUIRED_KEYS})")
        metadata = json.loads(str(arrays["metadata"])) if "metadata" in arrays else {}
        landmarks = arrays.get("landmark_vertices")
        if landmarks is not None and (np.asarray(landmarks) < 0).any():
            landmarks = None  # written as -1 when not computed
        names = arrays.get("expression_names")
        return cls(
            arrays["mean_vertices"],
            arrays["faces"],
            arrays["identity_basis"],
            arrays["identity_std"],
            arrays.get("expression_basis"),
            None if names is None else [str(s) for s in names],
            uv=arrays.get("uv"),
            face_mask=arrays.get("face_mask"),
            landmark_vertices=landmarks,
            mirror_vertex=arrays.get("mirror_vertex"),
            variance_explained=arrays.get("variance_explained"),
            expression_kind=metadata.get("expression_kind", "blendshape"),
            name=name,
            extras={k: v for k, v in arrays.items() if k not in KNOWN_KEYS},
            metadata=metadata,
        )

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The arrays of this model's file form (float16 bases to keep files small)."""
        out = {
            "mean_vertices": self.mean_vertices,
            "faces": self.faces.astype(np.int32),
            "identity_basis": self.identity_basis.astype(np.float16),
            "identity_std": self.identity_std,
            "expression_basis": self.expression_basis.astype(np.float16),
            "expression_names": np.array(self.expression_names, dtype=str),
            "face_mask": self.face_mask,
            "metadata": np.array(
                json.dumps(
                    {**self.metadata, "expression_kind": self.expression_kind}, sort_keys=True
                )
            ),
            **self.extras,
        }
        optional = {
            "uv": self.uv,
            "landmark_vertices": self.landmark_vertices,
            "mirror_vertex": self.mirror_vertex,
            "variance_explained": self.variance_explained,
        }
        out.update({k: v for k, v in optional.items() if v is not None})
        return out

    def save(self, path: str | Path) -> None:
        """Write the model as a compressed .npz that :meth:`load` reads (no pickles)."""
        save_npz_deterministic(Path(path), self.to_arrays())

    # ------------------------------------------------------------------ sizes

    @property
    def n_vertices(self) -> int:
        return len(self.mean_vertices)

    @property
    def n_identity(self) -> int:
        return len(self.identity_std)

    @property
    def n_expression(self) -> int:
        return len(self.expression_basis)

    # ------------------------------------------------------------------ the maths

    def vertices(
        self, identity: np.ndarray | None = None, expression: np.ndarray | None = None
    ) -> np.ndarray:
        """Vertex positions (..., V, 3) metres for coefficients (..., n_identity) and
        (..., n_expression); None means zeros (the mean identity, a neutral face)."""
        flat = self.mean_vertices.reshape(-1).astype(np.float64)
        shape: tuple[int, ...] = ()
        if identity is not None:
            identity = self._coefficients(identity, self.n_identity, "identity")
            flat = flat + identity @ self._identity
            shape = identity.shape[:-1]
        if expression is not None:
            expression = self._coefficients(expression, self.n_expression, "expression")
            flat = flat + expression @ self._expression
            shape = np.broadcast_shapes(shape, expression.shape[:-1])
        return (
            np.broadcast_to(flat, (*shape, flat.shape[-1]))
            .reshape(*shape, -1, 3)
            .astype(np.float32)
        )

    def project_identity(
        self, vertices: np.ndarray, expression: np.ndarray | None = None
    ) -> np.ndarray:
        """Least-squares identity coefficients (n_identity,) of vertices (V, 3) in the model
        frame (no pose), given the expression coefficients (zeros if None)."""
        target = np.asarray(vertices, np.float64).reshape(-1) - self.vertices(
            None, expression
        ).reshape(-1)
        coefficients, *_ = np.linalg.lstsq(self._identity.T.astype(np.float64), target, rcond=None)
        return coefficients

    def sample_identity(self, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
        """Identity coefficients (n_identity,) drawn from N(0, scale^2 I)."""
        return scale * rng.standard_normal(self.n_identity)

    def sample_expression(
        self, rng: np.random.Generator, sparsity: float = 0.8, max_weight: float = 1.0
    ) -> np.ndarray:
        """Expression coefficients (n_expression,): each is zero with probability ``sparsity``.

        Blendshape models draw the others uniformly in [0, max_weight]; PCA expression models
        draw them from N(0, max_weight^2).
        """
        active = rng.random(self.n_expression) >= sparsity
        if self.expression_kind == "blendshape":
            values = rng.uniform(0.0, max_weight, self.n_expression)
        else:
            values = max_weight * rng.standard_normal(self.n_expression)
        return np.where(active, values, 0.0)

    def mesh(
        self,
        identity: np.ndarray | None = None,
        expression: np.ndarray | None = None,
        name: str | None = None,
    ) -> MeshData:
        """One face as a :class:`MeshData` with the model's UVs and ``face_mask``."""
        if self.uv is None:
            raise FaceModelError(
                f"{self.name}: the model has no UV layout; pass uv=... or uv_obj=... when "
                "loading it (see datagen.face_model_io)"
            )
        return MeshData(
            self.vertices(identity, expression),
            self.faces,
            self.uv,
            name=name or self.name,
            face_mask=self.face_mask,
        )

    def params_mesh(self, params: FaceParams, name: str | None = None) -> MeshData:
        """:meth:`mesh` for a :class:`FaceParams`."""
        return self.mesh(params.identity, params.expression, name=name)

    @property
    def landmarks_uv(self) -> np.ndarray | None:
        """UVs (68, 2) of the landmark vertices (v up), or None without landmarks or UVs."""
        if self.landmark_vertices is None or self.uv is None:
            return None
        return self.uv[self.landmark_vertices].astype(np.float64)

    def face_mask_texture(self, size: int) -> np.ndarray:
        """The face region as a (size, size) bool texture, row 0 at the top (v = 1).

        The ``face_mask`` triangles, rasterised at 4x size (at least 256) and smoothed
        (:func:`datagen.face_layout.smooth_mask`: the triangles' boundary zigzags, a jagged
        staircase at 64 texels), on the texels whose centre a triangle covers (has geometry).
        """
        if self.uv is None:
            raise FaceModelError(f"{self.name}: the model has no UV layout")
        from datagen.face_layout import smooth_mask
        from datagen.uv_raster import rasterize_uv

        mesh = self.mesh(name=f"{self.name} (mean)")
        fine = rasterize_uv(mesh, size * max(4, -(-256 // size))).face_mask
        return smooth_mask(fine, size) & rasterize_uv(mesh, size).covered

    def expression_index(self, name: str) -> int:
        """Position of a named expression (e.g. ``"jawOpen"``) in the coefficient vector."""
        try:
            return self.expression_names.index(name)
        except ValueError:
            raise FaceModelError(f"{self.name}: no expression named {name!r}") from None

    # ------------------------------------------------------------------ checks

    def _coefficients(self, values: np.ndarray, size: int, what: str) -> np.ndarray:
        values = np.asarray(values, np.float64)
        if values.ndim == 0 or values.shape[-1] != size:
            raise FaceModelError(
                f"{self.name}: {what} coefficients must have length {size}, got {values.shape}"
            )
        return values

    def _check(self) -> None:
        n, f = self.n_vertices, len(self.faces)
        expect = {
            "mean_vertices": (self.mean_vertices.shape, (n, 3)),
            "faces": (self.faces.shape, (f, 3)),
            "identity_basis": (self.identity_basis.shape, (self.n_identity, n, 3)),
            "expression_basis": (self.expression_basis.shape, (self.n_expression, n, 3)),
            "face_mask": (self.face_mask.shape, (f,)),
        }
        if self.uv is not None:
            expect["uv"] = (self.uv.shape, (n, 2))
        if self.mirror_vertex is not None:
            expect["mirror_vertex"] = (self.mirror_vertex.shape, (n,))
        if self.landmark_vertices is not None:
            expect["landmark_vertices"] = (self.landmark_vertices.shape, (N_LANDMARKS,))
        for key, (got, want) in expect.items():
            if got != want:
                raise FaceModelError(f"{self.name}: {key!r} has shape {got}, expected {want}")
        if len(self.expression_names) != self.n_expression:
            raise FaceModelError(
                f"{self.name}: 'expression_names' has {len(self.expression_names)} names for "
                f"{self.n_expression} expressions"
            )
        if f and (self.faces.min() < 0 or self.faces.max() >= n):
            raise FaceModelError(f"{self.name}: 'faces' index outside [0, {n - 1}]")
        for key in ("landmark_vertices", "mirror_vertex"):
            index = getattr(self, key)
            if index is not None and (index.min() < 0 or index.max() >= n):
                raise FaceModelError(f"{self.name}: {key!r} index outside [0, {n - 1}]")
        if not np.isfinite(self.mean_vertices).all():
            raise FaceModelError(f"{self.name}: 'mean_vertices' contains NaN or infinity")


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, order="C", copy=True)  # a private copy: never freeze the caller's array
    a.flags.writeable = False
    return a


def _optional_index(a: np.ndarray | None) -> np.ndarray | None:
    return None if a is None else _readonly(np.asarray(a, np.int64).ravel())


def save_npz_deterministic(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """Like ``np.savez_compressed``, with fixed zip timestamps: equal arrays give equal bytes."""
    from uvmaps.image_io import atomic_path

    with atomic_path(path) as tmp, zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zf:
        for name in sorted(arrays):
            info = zipfile.ZipInfo(f"{name}.npy", date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.asarray(arrays[name]), allow_pickle=False)
