"""Load user-supplied morphable models (BFM 2017/2019, FLAME, LSFM) as a :class:`FaceModel`.

Every loader returns the same API as the shipped model: metres, +Y up, the face towards +Z
(the triangles are flipped if most of them face away from +Z), identity coefficients in
standard deviations. None of these files ships UVs in the same file, so texture coordinates
come from the user, either

* ``uv=``: an array (V, 2) with one OpenGL-style UV (v up) per model vertex, or
* ``uv_obj=``: a companion OBJ of the same mesh (the same ``v`` lines in the same order) with
  ``vt`` coordinates and ``f v/vt`` faces; its UV seams split the model's vertices, and its
  triangles replace the model's.

Without either, the model still gives vertices; :meth:`FaceModel.mesh` then raises.
``landmark_vertices=`` (68,) attaches an iBUG-68 vertex map if you have one.

File layouts (as documented by their authors):

* BFM 2017/2019 (statismo HDF5, millimetres): ``shape/model/mean`` (3N,) as x1 y1 z1 x2 ...,
  ``shape/model/pcaBasis`` (3N, K), ``shape/model/pcaVariance`` (K,),
  ``shape/representer/cells`` (3, F); optional ``expression/model/{mean,pcaBasis,
  pcaVariance}``, whose mean is a deformation added to the shape mean. Statismo 0.9+ stores
  an orthonormal basis and 0.8 one scaled by sqrt(variance); columns are normalised either way.
* FLAME (pickle, metres): ``v_template`` (V, 3), ``f`` (F, 3), ``shapedirs`` (V, 3, 300 + E)
  with the first 300 columns identity and the rest expression, already scaled so that
  coefficients are in standard deviations; ``posedirs``, ``J_regressor``, ``weights`` and
  ``kintree_table`` (pose) are not used: vertices are in the zero pose. The official file
  holds chumpy arrays; it is read by a restricted unpickler that turns them into numpy arrays
  and refuses every class other than numpy/scipy arrays (no arbitrary code runs).
* LSFM (MATLAB .mat, Booth et al. 2016/2017): ``mean`` (3N,), ``components`` (3N, K) unit
  eigenvectors, ``eigenvalues`` (K,) variances, ``trilist`` (F, 3) zero-based; assumed in
  millimetres (``unit_scale``).
"""

from __future__ import annotations

import copyreg
import pickle
from pathlib import Path

import numpy as np

from datagen.face_model import FaceModel, FaceModelError

__all__ = [
    "LandmarkMapError",
    "load_bfm",
    "load_face_model",
    "load_flame",
    "load_lsfm",
    "read_obj_uv",
]


# ----------------------------------------------------------------------------- shared parts


class LandmarkMapError(FaceModelError):
    """A ``landmark_vertices=`` map that does not fit the model: an index outside its
    vertices, or a vertex that no triangle of the UV OBJ uses."""


def load_face_model(path: str | Path, **kwargs) -> FaceModel:
    """Load by extension: .npz (this toolkit's format), .h5 (BFM), .pkl (FLAME), .mat (LSFM)."""
    path = Path(path)
    loaders = {".npz": None, ".h5": load_bfm, ".pkl": load_flame, ".mat": load_lsfm}
    suffix = path.suffix.lower()
    if suffix not in loaders:
        raise FaceModelError(f"{path}: unknown face-model format (expected {sorted(loaders)})")
    if suffix == ".npz":
        return FaceModel.load(path)
    return loaders[suffix](path, **kwargs)


def read_obj_uv(path: str | Path) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """Texture layout of an OBJ: (number of ``v`` lines, triangles (F, 3) into the split
    vertex list, uv (V', 2), source (V',) the ``v`` index each split vertex copies).

    Each distinct (v, vt) corner pair becomes one vertex; polygons are fanned into triangles.
    """
    path = Path(path)
    if not path.is_file():
        raise FaceModelError(f"{path}: no such OBJ file")
    n_v, vt, corners = 0, [], []
    with open(path, encoding="utf-8", errors="replace") as fh:
        for line in fh:
            if line.startswith("v "):
                n_v += 1
            elif line.startswith("vt "):
                vt.append([float(x) for x in line.split()[1:3]])
            elif line.startswith("f "):
                corners.append([_obj_corner(c, n_v, len(vt), path) for c in line.split()[1:]])
    if not vt or not corners:
        raise FaceModelError(f"{path}: an OBJ with 'vt' lines and 'f v/vt' faces is needed")
    triangles = [
        [poly[0], poly[k], poly[k + 1]] for poly in corners for k in range(1, len(poly) - 1)
    ]
    pairs = np.array(triangles, np.int64).reshape(-1, 2)
    unique, inverse = np.unique(pairs, axis=0, return_inverse=True)
    faces = inverse.reshape(-1, 3)
    return n_v, faces, np.asarray(vt, np.float64)[unique[:, 1]], unique[:, 0]


def _obj_corner(token: str, n_v: int, n_vt: int, path: Path) -> tuple[int, int]:
    parts = token.split("/")
    if len(parts) < 2 or not parts[1]:
        raise FaceModelError(f"{path}: face corner {token!r} has no texture index (need v/vt)")
    v, t = int(parts[0]), int(parts[1])
    # OBJ indices are 1-based; negative ones count back from the last line read so far.
    return (v - 1 if v > 0 else n_v + v), (t - 1 if t > 0 else n_vt + t)


def _orient_to_viewer(faces: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Flip all triangles if their area-weighted normals point away from +Z on the whole."""
    tri = vertices[faces]
    normal_z = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])[:, 2].sum()
    return faces if normal_z >= 0 else faces[:, ::-1].copy()


def _unit_columns(basis: np.ndarray, what: str, path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Split (K, V, 3) directions into unit directions and their norms (K,)."""
    norms = np.linalg.norm(basis.reshape(len(basis), -1), axis=1)
    if (norms <= 0).any() or not np.isfinite(norms).all():
        raise FaceModelError(f"{path}: {what} has a zero or non-finite component")
    return basis / norms[:, None, None], norms


def _assemble(
    path: Path,
    mean: np.ndarray,
    faces: np.ndarray,
    identity: np.ndarray,
    identity_std: np.ndarray,
    expression: np.ndarray | None,
    expression_kind: str,
    uv: np.ndarray | None,
    uv_obj: str | Path | None,
    landmark_vertices: np.ndarray | None,
) -> FaceModel:
    """A FaceModel from model-frame arrays: mean (V, 3) m, identity (K, V, 3) unit, ...,
    expression (E, V, 3) metres per unit coefficient; applies the user's UVs."""
    n = len(mean)
    if faces.min() < 0 or faces.max() >= n:
        raise FaceModelError(f"{path}: triangle indices outside [0, {n - 1}]")
    faces = _orient_to_viewer(faces, mean)
    if landmark_vertices is not None:
        landmark_vertices = np.asarray(landmark_vertices, np.int64).ravel()
        bad = np.flatnonzero((landmark_vertices < 0) | (landmark_vertices >= n))
        if bad.size:
            k = int(bad[0])
            raise LandmarkMapError(
                f"landmark {k} is vertex {landmark_vertices[k]}; a vertex index must lie in "
                f"[0, {n - 1}] (the model has {n} vertices)"
            )
    if uv is not None and uv_obj is not None:
        raise FaceModelError(f"{path}: give uv= or uv_obj=, not both")
    if uv is not None:
        uv = np.asarray(uv, np.float64)
        if uv.shape != (n, 2):
            raise FaceModelError(f"{path}: uv= must be ({n}, 2) for this model, got {uv.shape}")
    if uv_obj is not None:
        n_v, faces, uv, source = read_obj_uv(uv_obj)
        if n_v != n:
            raise FaceModelError(
                f"{uv_obj}: has {n_v} 'v' lines; the model {path} has {n} vertices"
            )
        faces = _orient_to_viewer(faces, mean[source])
        mean, identity = mean[source], identity[:, source]
        expression = None if expression is None else expression[:, source]
        if landmark_vertices is not None:
            # A landmark on a seam vertex takes the first split copy of it.
            first = np.full(n, -1)
            first[source[::-1]] = np.arange(len(source))[::-1]
            split = first[landmark_vertices]
            if (split < 0).any():
                k = int(np.flatnonzero(split < 0)[0])
                raise LandmarkMapError(
                    f"landmark {k} is vertex {landmark_vertices[k]}, which no triangle of "
                    f"{uv_obj} uses"
                )
            landmark_vertices = split
    return FaceModel(
        mean,
        faces,
        identity,
        identity_std,
        expression,
        uv=uv,
        landmark_vertices=landmark_vertices,
        expression_kind=expression_kind,
        name=str(path),
    )


def _points(flat: np.ndarray, n: int, key: str, path: Path) -> np.ndarray:
    """(3n,) or (3n, K) interleaved x y z rows -> (n, 3) or (K, n, 3)."""
    if flat.shape[0] != 3 * n:
        raise FaceModelError(f"{path}: {key!r} has {flat.shape[0]} rows; expected 3 x {n}")
    return flat.reshape(n, 3) if flat.ndim == 1 else flat.reshape(n, 3, -1).transpose(2, 0, 1)


def _limit(array: np.ndarray, count: int | None) -> np.ndarray:
    return array if count is None else array[:count]


# ----------------------------------------------------------------------------- BFM


def load_bfm(
    path: str | Path,
    *,
    uv: np.ndarray | None = None,
    uv_obj: str | Path | None = None,
    unit_scale: float = 1e-3,
    n_identity: int | None = None,
    n_expression: int | None = None,
    landmark_vertices: np.ndarray | None = None,
) -> FaceModel:
    """A Basel Face Model 2017/2019 HDF5 file (``unit_scale`` converts millimetres to metres).

    ``n_identity``/``n_expression`` keep only the leading components. The colour model is not
    read (this toolkit's albedo is procedural).
    """
    path = Path(path)
    try:
        import h5py
    except ImportError as err:
        raise FaceModelError(f"{path}: reading BFM files needs h5py (pip install h5py)") from err
    if not path.is_file():
        raise FaceModelError(f"{path}: no such BFM file")
    try:
        fh = h5py.File(path, "r")
    except OSError as err:
        raise FaceModelError(f"{path}: not a readable HDF5 file ({err})") from err
    with fh:

        def read(key: str, ndim: int) -> np.ndarray:
            if key not in fh:
                raise FaceModelError(f"{path}: missing key {key!r}")
            value = np.asarray(fh[key], np.float64)
            if value.ndim != ndim:
                raise FaceModelError(f"{path}: {key!r} has shape {value.shape}, expected {ndim}-D")
            return value

        cells = read("shape/representer/cells", 2)
        if cells.shape[0] != 3:
            raise FaceModelError(
                f"{path}: 'shape/representer/cells' must be (3, F), got {cells.shape}"
            )
        mean_flat = read("shape/model/mean", 1)
        n = len(mean_flat) // 3
        mean = _points(mean_flat, n, "shape/model/mean", path)
        basis = _points(read("shape/model/pcaBasis", 2), n, "shape/model/pcaBasis", path)
        variance = read("shape/model/pcaVariance", 1)
        if len(variance) != len(basis):
            raise FaceModelError(
                f"{path}: 'shape/model/pcaVariance' has {len(variance)} values for "
                f"{len(basis)} 'shape/model/pcaBasis' columns"
            )
        identity, _ = _unit_columns(basis, "'shape/model/pcaBasis'", path)
        identity_std = np.sqrt(np.maximum(variance, 0.0)) * unit_scale
        expression = None
        if "expression/model/pcaBasis" in fh:
            e_basis = _points(
                read("expression/model/pcaBasis", 2), n, "expression/model/pcaBasis", path
            )
            e_var = read("expression/model/pcaVariance", 1)
            if len(e_var) != len(e_basis):
                raise FaceModelError(
                    f"{path}: 'expression/model/pcaVariance' does not match its pcaBasis"
                )
            e_unit, _ = _unit_columns(e_basis, "'expression/model/pcaBasis'", path)
            expression = e_unit * (np.sqrt(np.maximum(e_var, 0.0)) * unit_scale)[:, None, None]
            if "expression/model/mean" in fh:
                e_mean = read("expression/model/mean", 1)
                mean = mean + _points(e_mean, n, "expression/model/mean", path)
    k = len(identity) if n_identity is None else n_identity
    return _assemble(
        path,
        mean * unit_scale,
        cells.T.astype(np.int64),
        identity[:k],
        identity_std[:k],
        None if expression is None else _limit(expression, n_expression),
        "pca",
        uv,
        uv_obj,
        landmark_vertices,
    )


# ----------------------------------------------------------------------------- FLAME


class _ChumpyStub:
    """Stands in for a chumpy object while unpickling; keeps its state dictionary."""

    def __setstate__(self, state: object) -> None:
        self.state = state


class _SparseStub(_ChumpyStub):
    """Stands in for a scipy sparse matrix (FLAME's ``J_regressor``)."""


_NUMPY_ALLOWED = {
    ("numpy", "ndarray"),
    ("numpy", "dtype"),
    ("numpy.core.multiarray", "_reconstruct"),
    ("numpy._core.multiarray", "_reconstruct"),
    ("numpy.core.multiarray", "scalar"),
    ("numpy._core.multiarray", "scalar"),
}


class RestrictedUnpickler(pickle.Unpickler):
    """Unpickle only numpy arrays and scalars, plus chumpy and scipy-sparse objects, which
    become inert stubs; any other class is refused, so a hostile file cannot run code."""

    def __init__(self, file, path: Path) -> None:
        super().__init__(file, encoding="latin1")
        self.path = path

    def find_class(self, module: str, name: str) -> object:
        if (module, name) in _NUMPY_ALLOWED:
            return _numpy_attribute(module, name)
        if module in ("copy_reg", "copyreg") and name == "_reconstructor":
            return copyreg._reconstructor
        if module == "chumpy" or module.startswith("chumpy."):
            return _ChumpyStub
        if module.startswith("scipy.sparse") and name in ("csc_matrix", "csr_matrix"):
            return _SparseStub
        if (module, name) == ("builtins", "object"):  # Python 2's __builtin__ is mapped here
            return object
        if (module, name) == ("_codecs", "encode"):  # how protocol 2 stores bytes; pure data
            import _codecs

            return _codecs.encode
        raise FaceModelError(
            f"{self.path}: refusing to unpickle {module}.{name}: a FLAME file may only hold "
            "numpy arrays (chumpy and scipy sparse arrays are converted)"
        )


def _numpy_attribute(module: str, name: str) -> object:
    """numpy 2 moved ``numpy.core`` to ``numpy._core``; old pickles name the former."""
    import importlib

    for candidate in (module.replace("numpy.core", "numpy._core"), module):
        try:
            return getattr(importlib.import_module(candidate), name)
        except (ImportError, AttributeError):
            continue
    raise pickle.UnpicklingError(f"numpy has no {module}.{name}")


def _plain(value: object, key: str, path: Path) -> object:
    """Turn unpickled stubs into numpy arrays."""
    if isinstance(value, _SparseStub):
        from scipy.sparse import csc_matrix

        s = value.state if isinstance(value.state, dict) else {}
        shape = s.get("_shape", s.get("shape"))
        try:
            return csc_matrix((s["data"], s["indices"], s["indptr"]), shape=shape).toarray()
        except (KeyError, TypeError, ValueError) as err:
            raise FaceModelError(f"{path}: cannot read the sparse array {key!r} ({err})") from err
    if isinstance(value, _ChumpyStub):
        s = value.state if isinstance(value.state, dict) else {}
        if "x" not in s:
            raise FaceModelError(f"{path}: {key!r} is a chumpy expression, not a plain array")
        return np.asarray(s["x"])
    return value


def read_flame_pickle(path: Path) -> dict:
    """The dictionary of a FLAME .pkl with chumpy/sparse arrays turned into numpy arrays."""
    if not path.is_file():
        raise FaceModelError(f"{path}: no such FLAME file")
    with open(path, "rb") as fh:
        try:
            data = RestrictedUnpickler(fh, path).load()
        except FaceModelError:
            raise
        except Exception as err:  # a corrupt pickle raises many types
            raise FaceModelError(f"{path}: not a readable FLAME pickle ({err})") from err
    if not isinstance(data, dict):
        raise FaceModelError(f"{path}: expected a dictionary, got {type(data).__name__}")
    return {k: _plain(v, k, path) for k, v in data.items()}


def load_flame(
    path: str | Path,
    *,
    uv: np.ndarray | None = None,
    uv_obj: str | Path | None = None,
    n_shape: int = 300,
    n_identity: int | None = None,
    n_expression: int | None = None,
    landmark_vertices: np.ndarray | None = None,
) -> FaceModel:
    """A FLAME model pickle (metres). ``n_shape`` is where ``shapedirs`` switches from
    identity to expression columns (300 in FLAME 2019/2020/2023)."""
    path = Path(path)
    data = read_flame_pickle(path)
    for key in ("v_template", "f", "shapedirs"):
        if key not in data:
            raise FaceModelError(f"{path}: missing key {key!r}")
    template = np.asarray(data["v_template"], np.float64)
    faces = np.asarray(data["f"], np.int64)
    dirs = np.asarray(data["shapedirs"], np.float64)
    n = len(template)
    if template.shape != (n, 3) or faces.ndim != 2 or faces.shape[1] != 3:
        raise FaceModelError(
            f"{path}: 'v_template' must be (V, 3) and 'f' (F, 3), got {template.shape}, "
            f"{faces.shape}"
        )
    if dirs.ndim != 3 or dirs.shape[:2] != (n, 3) or dirs.shape[2] < n_shape:
        raise FaceModelError(
            f"{path}: 'shapedirs' has shape {dirs.shape}; expected ({n}, 3, >= {n_shape})"
        )
    dirs = dirs.transpose(2, 0, 1)
    identity, identity_std = _unit_columns(dirs[:n_shape], "'shapedirs' (identity)", path)
    k = n_shape if n_identity is None else n_identity
    expression = _limit(dirs[n_shape:], n_expression)
    return _assemble(
        path,
        template,
        faces,
        identity[:k],
        identity_std[:k],
        expression if len(expression) else None,
        "pca",
        uv,
        uv_obj,
        landmark_vertices,
    )


# ----------------------------------------------------------------------------- LSFM


def load_lsfm(
    path: str | Path,
    *,
    uv: np.ndarray | None = None,
    uv_obj: str | Path | None = None,
    unit_scale: float = 1e-3,
    n_identity: int | None = None,
    landmark_vertices: np.ndarray | None = None,
) -> FaceModel:
    """An LSFM .mat model (identity only; ``unit_scale`` converts its units to metres)."""
    from scipy.io import loadmat

    path = Path(path)
    if not path.is_file():
        raise FaceModelError(f"{path}: no such LSFM file")
    try:
        data = loadmat(path)
    except Exception as err:  # scipy raises several types for non-MAT files
        raise FaceModelError(f"{path}: not a readable MATLAB file ({err})") from err
    for key in ("mean", "components", "eigenvalues", "trilist"):
        if key not in data:
            raise FaceModelError(f"{path}: missing key {key!r}")
    mean_flat = np.asarray(data["mean"], np.float64).ravel()
    n = len(mean_flat) // 3
    components = np.asarray(data["components"], np.float64)
    if components.ndim != 2:
        raise FaceModelError(f"{path}: 'components' must be (3N, K), got {components.shape}")
    basis = _points(components, n, "components", path)
    variance = np.asarray(data["eigenvalues"], np.float64).ravel()
    if len(variance) != len(basis):
        raise FaceModelError(
            f"{path}: 'eigenvalues' has {len(variance)} values for {len(basis)} components"
        )
    trilist = np.asarray(data["trilist"], np.int64)
    if trilist.ndim != 2 or trilist.shape[1] != 3:
        raise FaceModelError(f"{path}: 'trilist' must be (F, 3), got {trilist.shape}")
    identity, _ = _unit_columns(basis, "'components'", path)
    k = len(identity) if n_identity is None else n_identity
    return _assemble(
        path,
        _points(mean_flat, n, "mean", path) * unit_scale,
        trilist,
        identity[:k],
        (np.sqrt(np.maximum(variance, 0.0)) * unit_scale)[:k],
        None,
        "pca",
        uv,
        uv_obj,
        landmark_vertices,
    )
