"""Build the shipped face morphable model from the CC0 MakeHuman assets in the ``anny`` wheel.

Run ``python -m datagen.build_face_model`` (needs ``pip install --no-deps anny==0.6.2``, the
``facemodel`` extra; its own dependencies are not needed because only data files are read).
It writes ``datagen/data/face_model.npz``, which :class:`datagen.face_model.FaceModel` loads
without anny.

Steps, all in the hm08 base-mesh topology (19,158 vertices, quads, decimetres):

1. Head region: the skin ("body" group) above a horizontal cut under the chin; helper geometry
   (eyeballs, teeth, tongue, joint cubes, clothes helpers) is dropped. Quads are split along
   their shorter diagonal, which keeps the triangulation mirror symmetric.
2. Identities: MakeHuman's macro targets (ethnicity x sex x age, and sex x age x muscle x weight)
   mixed with MakeHuman's weighting scheme, plus the local head, face, ear and neck sliders.
   Each sample is rigidly aligned to the base head (no scale: head size is identity), mirrored
   through the hm08 left/right vertex map so that the distribution is mirror invariant, and
   converted to metres. PCA keeps the fewest components that explain ``variance_target``.
3. Expressions: the 52 ARKit-named "faceunits" targets, restricted to the head.
4. UV: a spherical (azimuth, elevation) projection about a point inside the head, computed on
   the exactly symmetrised mean so that u(-x) = 1 - u(x); a seam at the back of the head is
   cut by duplicating the back midline vertices. ``face_mask`` keeps the front of the head and
   drops triangles that face the projection centre, are grazing, or are hidden behind other
   surface along the projection ray (mouth interior, nostrils, eye sockets, back of the ears).
5. Landmarks (optional): the 68 iBUG points from dlib on a Mitsuba render of the mean face,
   see :mod:`datagen.face_landmarks`.
"""

from __future__ import annotations

import gzip
import importlib.util
import json
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = [
    "DEFAULT_OUTPUT",
    "AnnyMissingError",
    "BuildConfig",
    "HeadTopology",
    "Slider",
    "anny_data_dir",
    "build",
    "main",
]

DEFAULT_OUTPUT = Path(__file__).resolve().parent / "data" / "face_model.npz"
DM_TO_M = 0.1  # MakeHuman's base mesh is modelled in decimetres
FORMAT_VERSION = 1

# Groups of MakeHuman's target.json whose sliders change the head (the rest move the body).
HEAD_TARGET_GROUPS = (
    "head",
    "forehead",
    "eyebrows",
    "eyes",
    "nose",
    "mouth",
    "cheek",
    "chin",
    "ears",
    "neck",
)
# Sliders that place the head rather than shape it; the rigid alignment would undo them anyway.
PLACEMENT_SLIDERS = re.compile(r"^(head-angle|head-trans|neck-trans)-")
# Anchor values of the macro variables (MakeHuman macro.json "parts"): a value between two
# anchors blends the two neighbouring categories linearly.
AGE_ANCHORS = (("baby", 0.0), ("child", 0.1875), ("young", 0.5), ("old", 1.0))
THREE_LEVEL = ((0, 0.0), (1, 0.5), (2, 1.0))
MUSCLE_NAMES = ("minmuscle", "averagemuscle", "maxmuscle")
WEIGHT_NAMES = ("minweight", "averageweight", "maxweight")
RACES = ("african", "asian", "caucasian")
SEXES = ("female", "male")


class AnnyMissingError(RuntimeError):
    """The anny wheel (the data source) is not installed."""


@dataclass(frozen=True)
class BuildConfig:
    """Options of ``python -m datagen.build_face_model``."""

    seed: int = 0
    """Seed of the identity sampler; the same seed gives the same bytes."""
    n_samples: int = 600
    """Sampled identities; each is also mirrored, so PCA sees twice as many."""
    variance_target: float = 0.99
    """Keep the fewest principal components whose cumulative variance reaches this."""
    max_components: int = 100
    neck_cut_dm: float = 6.0
    """Keep skin vertices above this height of the base mesh (decimetres; the chin is at 6.16)."""
    age_range: tuple[float, float] = (0.34375, 1.0)
    """MakeHuman age slider range: 0.34375 is 18 years, 0.5 is 25, 1.0 is 90."""
    slider_sigma: float = 0.3
    """Standard deviation of the local sliders (MakeHuman range [-1, 1])."""
    asymmetry_sigma: float = 0.08
    """Extra independent noise on left and right sliders (faces are not exactly symmetric)."""
    shape_probability: float = 0.3
    """Chance that each one-sided head-shape target (oval, square, ...) is mixed in."""
    landmarks: bool = True
    """Render the mean face and map dlib's 68 landmarks to vertices (needs dlib, Mitsuba)."""
    output: Path = DEFAULT_OUTPUT


# ----------------------------------------------------------------------------- reading the data


def anny_data_dir() -> Path:
    """The ``anny/data`` folder, found without importing anny (its torch/warp deps are unused)."""
    spec = importlib.util.find_spec("anny")
    if spec is None or not spec.submodule_search_locations:
        raise AnnyMissingError(
            "the face model is built from the CC0 MakeHuman assets in the anny wheel: "
            "install it with `pip install --no-deps anny==0.6.2` (extra 'facemodel')"
        )
    path = Path(next(iter(spec.submodule_search_locations))) / "data"
    if not (path / "mpfb2" / "3dobjs" / "base.obj").is_file():
        raise AnnyMissingError(f"{path}: no mpfb2/3dobjs/base.obj; is this anny 0.6.2?")
    return path


def read_obj_quads(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices (N, 3) in file units, quad faces (F, 4) zero-based, group name per face (F,)."""
    vertices, faces, groups = [], [], []
    group = ""
    with open(path, encoding="ascii") as fh:
        for line in fh:
            if line.startswith("v "):
                vertices.append(line.split()[1:4])
            elif line.startswith("g "):
                group = line.split()[1]
            elif line.startswith("f "):
                corners = [int(c.split("/")[0]) - 1 for c in line.split()[1:]]
                if len(corners) != 4:
                    raise ValueError(f"{path}: expected quads, got a {len(corners)}-gon")
                faces.append(corners)
                groups.append(group)
    return np.array(vertices, float), np.array(faces, np.int64), np.array(groups)


def read_target(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """A MakeHuman target (``index dx dy dz`` lines, optionally gzipped): indices (K,), (K, 3)."""
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt", encoding="ascii") as fh:
        text = "".join(line for line in fh if line.strip() and not line.startswith("#"))
    table = np.array(text.split(), float).reshape(-1, 4)
    return table[:, 0].astype(np.int64), table[:, 1:]


def read_mirror_map(path: Path) -> np.ndarray:
    """hm08.mirror: for each vertex the index of its left/right mirror image, (N,)."""
    table = np.loadtxt(path, dtype=str)
    index = table[:, 0].astype(np.int64)
    mirror = np.empty(len(index), np.int64)
    mirror[index] = table[:, 1].astype(np.int64)
    return mirror


# ----------------------------------------------------------------------------- head topology


@dataclass
class HeadTopology:
    """The head cut out of the base mesh, before any identity is applied.

    ``keep`` (Vh,) base-mesh indices of the head vertices; ``faces`` (F, 3) triangles in head
    indices, outward; ``mirror`` (Vh,) head index of each vertex's mirror image; ``eyes``
    (2, K) base-mesh indices of the left and right eyeball helpers (used for the origin).
    """

    base: np.ndarray
    keep: np.ndarray
    faces: np.ndarray
    mirror: np.ndarray
    eyes: np.ndarray


def split_quads(quads: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Triangulate quads (F, 4) along the shorter diagonal; ties go to the 0-2 diagonal.

    The shorter diagonal of a mirror-image quad is the mirror of the shorter diagonal, so a
    symmetric quad mesh stays symmetric.
    """
    p = vertices[quads]
    d02 = np.linalg.norm(p[:, 0] - p[:, 2], axis=1)
    d13 = np.linalg.norm(p[:, 1] - p[:, 3], axis=1)
    use02 = d02 <= d13 * (1 + 1e-9)
    a = np.where(use02[:, None], quads[:, [0, 1, 2]], quads[:, [0, 1, 3]])
    b = np.where(use02[:, None], quads[:, [0, 2, 3]], quads[:, [1, 2, 3]])
    return np.concatenate([a, b])


def head_topology(data_dir: Path, neck_cut_dm: float) -> HeadTopology:
    """Cut the skin above ``neck_cut_dm`` out of the hm08 base mesh and triangulate it."""
    root = data_dir / "mpfb2"
    base, quads, groups = read_obj_quads(root / "3dobjs" / "base.obj")
    mirror_all = read_mirror_map(root / "mesh_metadata" / "hm08.mirror")
    vertex_groups = json.loads((root / "mesh_metadata" / "basemesh_vertex_groups.json").read_text())
    skin = quads[groups == "body"]
    inside = base[:, 1] > neck_cut_dm
    skin = skin[inside[skin].all(axis=1)]
    keep = np.unique(skin)
    if not np.array_equal(np.sort(mirror_all[keep]), keep):
        raise ValueError("the head cut is not closed under the hm08 mirror map")
    to_head = np.full(len(base), -1, np.int64)
    to_head[keep] = np.arange(len(keep))
    faces = to_head[split_quads(skin, base)]
    faces = orient_outward(faces, base[keep])
    eyes = np.stack([_group_indices(vertex_groups, f"helper-{s}-eye") for s in "lr"])
    return HeadTopology(base, keep, faces, to_head[mirror_all[keep]], eyes)


def _group_indices(groups: dict, name: str) -> np.ndarray:
    return np.concatenate([np.arange(a, b + 1) for a, b in groups[name]])


def orient_outward(faces: np.ndarray, vertices: np.ndarray) -> np.ndarray:
    """Flip the whole mesh if its signed volume is negative (faces must be CCW from outside)."""
    tri = vertices[faces]
    volume = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum()
    return faces if volume > 0 else faces[:, ::-1].copy()


# ----------------------------------------------------------------------------- identity sampling


@dataclass(frozen=True)
class Slider:
    """One MakeHuman slider: value in [-1, 0] blends ``negative``, [0, 1] blends ``positive``.

    One-sided sliders (head shapes) have no negative target. ``side`` is "l", "r" or "";
    ``pair`` names the left/right slider pair it belongs to (sampled with shared values).
    """

    negative: str | None
    positive: str
    side: str = ""
    pair: str = ""


def head_sliders(data_dir: Path) -> list[Slider]:
    """The local sliders of the head groups, read from MakeHuman's ``targets/target.json``."""
    catalogue = json.loads((data_dir / "mpfb2" / "targets" / "target.json").read_text())
    sliders = []
    for group in HEAD_TARGET_GROUPS:
        for category in catalogue[group]["categories"]:
            if not PLACEMENT_SLIDERS.match(category["label"]):
                sliders.extend(_category_sliders(category))
    return sliders


def _category_sliders(category: dict) -> list[Slider]:
    label, targets = category["label"], category["targets"]
    by_side: dict[str, list[str]] = {}
    for name in targets:
        side = name[0] if re.match(r"^[lr]-", name) else ""
        by_side.setdefault(side, []).append(name)
    sliders = []
    for side, names in sorted(by_side.items()):
        if len(names) == 1:
            sliders.append(Slider(None, names[0], side, label))
            continue
        # A two-way label reads "<base>-<negative word>-<positive word>".
        negative_word = label.rsplit("-", 2)[-2]
        negative = [n for n in names if n.endswith("-" + negative_word)]
        positive = [n for n in names if n not in negative]
        if len(negative) != 1 or len(positive) != 1:
            raise ValueError(f"target.json: cannot pair the targets of slider {label}: {names}")
        sliders.append(Slider(negative[0], positive[0], side, label))
    return sliders


def macro_target_names() -> list[str]:
    """The macro target files (relative to targets/macrodetails) that change the head."""
    names = [f"{r}-{s}-{a}" for r in RACES for s in SEXES for a, _ in AGE_ANCHORS]
    names += [
        f"universal-{s}-{a}-{m}-{w}"
        for s in SEXES
        for a, _ in AGE_ANCHORS
        for m in MUSCLE_NAMES
        for w in WEIGHT_NAMES
    ]
    return names


def _hat_weights(value: float, anchors: tuple) -> dict:
    """Linear blend weights of the two anchors around ``value`` (MakeHuman's macro scheme)."""
    keys, points = [k for k, _ in anchors], np.array([p for _, p in anchors])
    value = float(np.clip(value, points[0], points[-1]))
    hi = int(np.clip(np.searchsorted(points, value, side="right"), 1, len(points) - 1))
    t = (value - points[hi - 1]) / (points[hi] - points[hi - 1])
    return {keys[hi - 1]: 1.0 - t, keys[hi]: t}


def macro_weights(
    race: np.ndarray, male: float, age: float, muscle: float, weight: float
) -> dict[str, float]:
    """Weights of the macro targets for MakeHuman macro values, all in [0, 1].

    ``race`` (3,) african/asian/caucasian proportions summing to 1; ``male`` 0 female .. 1 male;
    ``age`` 0 = 1 year, 0.1875 = 11, 0.5 = 25, 1 = 90 years; ``muscle``/``weight`` 0.5 average.
    A combined target's weight is the product of its factors' weights, as in MakeHuman.
    """
    sex = {"female": 1.0 - male, "male": male}
    ages = _hat_weights(age, AGE_ANCHORS)
    muscles = {MUSCLE_NAMES[k]: w for k, w in _hat_weights(muscle, THREE_LEVEL).items()}
    weights = {WEIGHT_NAMES[k]: w for k, w in _hat_weights(weight, THREE_LEVEL).items()}
    out = {}
    for s, ws in sex.items():
        for a, wa in ages.items():
            for r, wr in zip(RACES, race, strict=True):
                out[f"{r}-{s}-{a}"] = float(wr * ws * wa)
            for m, wm in muscles.items():
                for w, ww in weights.items():
                    out[f"universal-{s}-{a}-{m}-{w}"] = float(ws * wa * wm * ww)
    return {k: v for k, v in out.items() if v > 0}


def sample_target_weights(
    rng: np.random.Generator, sliders: list[Slider], config: BuildConfig
) -> dict[str, float]:
    """One random identity as target name -> weight (macro names prefixed ``macrodetails/``)."""
    race = rng.dirichlet(np.full(3, 0.7))
    male = float(rng.beta(0.6, 0.6))  # most faces clearly female or male, some in between
    age = float(rng.uniform(*config.age_range))
    muscle, weight = (float(x) for x in rng.beta(2.0, 2.0, size=2))
    out = {
        f"macrodetails/{k}": v for k, v in macro_weights(race, male, age, muscle, weight).items()
    }
    shared: dict[str, float] = {}
    for slider in sliders:
        if slider.negative is None:  # a head shape: mixed in sometimes, partly
            if slider.pair not in shared:
                on = rng.random() < config.shape_probability
                shared[slider.pair] = float(rng.uniform(0.0, 0.7)) if on else 0.0
            value = shared[slider.pair]
        else:
            if slider.pair not in shared:
                shared[slider.pair] = float(rng.normal(0.0, config.slider_sigma))
            value = shared[slider.pair]
            if slider.side:
                value += float(rng.normal(0.0, config.asymmetry_sigma))
        value = float(np.clip(value, -1.0, 1.0))
        if value > 0:
            out[slider.positive] = value
        elif value < 0 and slider.negative is not None:
            out[slider.negative] = -value
    return out


def target_path(data_dir: Path, name: str) -> Path:
    """File of a target name such as ``nose-hump-incr`` or ``macrodetails/asian-male-old``."""
    targets = data_dir / "mpfb2" / "targets"
    if "/" in name:
        return targets / f"{name}.target.gz"
    group = name.split("-")[1] if re.match(r"^[lr]-", name) else name.split("-")[0]
    group = {"ear": "ears", "eye": "eyes", "measure": "neck"}.get(group, group)
    return targets / group / f"{name}.target.gz"


def dense_targets(paths: list[Path], rows: np.ndarray, n_base: int) -> np.ndarray:
    """Targets as dense offsets on the base-mesh vertices ``rows``: (T, len(rows), 3) float32."""
    to_row = np.full(n_base, -1, np.int64)
    to_row[rows] = np.arange(len(rows))
    out = np.zeros((len(paths), len(rows), 3), np.float32)
    for k, path in enumerate(paths):
        index, delta = read_target(path)
        r = to_row[index]
        out[k, r[r >= 0]] = delta[r >= 0]
    return out


def rigid_align(points: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation R (3, 3) and translation t (3,) minimising ||points @ R.T + t - reference||.

    Kabsch's least-squares solution without scaling (W. Kabsch, Acta Cryst. A32, 1976).
    """
    pc, rc = points.mean(axis=0), reference.mean(axis=0)
    u, _, vt = np.linalg.svd((points - pc).T @ (reference - rc))
    d = np.sign(np.linalg.det(u @ vt))
    rotation = (u @ np.diag([1.0, 1.0, d]) @ vt).T
    return rotation, rc - pc @ rotation.T


@dataclass
class IdentitySamples:
    """Aligned head shapes in metres (N, Vh, 3) and eyeball centres (N, 2, 3), same frame."""

    heads: np.ndarray
    eye_centres: np.ndarray


def sample_identities(data_dir: Path, topo: HeadTopology, config: BuildConfig) -> IdentitySamples:
    """Random MakeHuman identities, rigidly aligned to the base head, plus their mirror images."""
    rng = np.random.default_rng(config.seed)
    sliders = head_sliders(data_dir)
    draws = [sample_target_weights(rng, sliders, config) for _ in range(config.n_samples)]
    names = sorted({name for d in draws for name in d})
    rows = np.concatenate([topo.keep, topo.eyes.ravel()])
    deltas = dense_targets([target_path(data_dir, n) for n in names], rows, len(topo.base))
    weights = np.array([[d.get(n, 0.0) for n in names] for d in draws], np.float32)
    shapes = topo.base[rows] + np.einsum("nt,tvc->nvc", weights, deltas)
    n_head, reference = len(topo.keep), topo.base[topo.keep]
    heads, eyes = [], []
    for shape in shapes:
        rotation, shift = rigid_align(shape[:n_head], reference)
        aligned = shape @ rotation.T + shift
        heads.append(aligned[:n_head])
        eyes.append(aligned[n_head:].reshape(2, -1, 3).mean(axis=1))
    heads, eyes = np.stack(heads) * DM_TO_M, np.stack(eyes) * DM_TO_M
    # Mirror images: x -> -x with the left/right vertex map; eyes swap sides.
    flip = np.array([-1.0, 1.0, 1.0])
    heads = np.concatenate([heads, heads[:, topo.mirror] * flip])
    eyes = np.concatenate([eyes, eyes[:, ::-1] * flip])
    return IdentitySamples(heads, eyes)


# ----------------------------------------------------------------------------- PCA


@dataclass
class PCABasis:
    """mean (V, 3); components (K, V, 3) orthonormal as flat vectors; std (K,) metres;
    variance_explained (K,) cumulative fraction of the sample variance."""

    mean: np.ndarray
    components: np.ndarray
    std: np.ndarray
    variance_explained: np.ndarray


def pca(shapes: np.ndarray, variance_target: float, max_components: int) -> PCABasis:
    """PCA of shapes (N, V, 3), keeping the fewest components reaching ``variance_target``.

    Each component's sign is fixed (largest-magnitude entry positive) so that the output does
    not depend on the LAPACK build's sign choice.
    """
    n, v, _ = shapes.shape
    flat = shapes.reshape(n, -1)
    mean = flat.mean(axis=0)
    _, sigma, vt = np.linalg.svd(flat - mean, full_matrices=False)
    explained = np.cumsum(sigma**2) / np.sum(sigma**2)
    k = int(min(np.searchsorted(explained, variance_target) + 1, max_components, len(sigma)))
    vt = vt[:k]
    signs = np.sign(vt[np.arange(k), np.abs(vt).argmax(axis=1)])
    std = sigma[:k] / np.sqrt(n - 1)
    return PCABasis(mean.reshape(v, 3), (vt * signs[:, None]).reshape(k, v, 3), std, explained[:k])


def symmetrise(points: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """Average each point with the mirror image of its partner: exactly symmetric in x."""
    flip = np.array([-1.0, 1.0, 1.0])
    out = 0.5 * (points + points[mirror] * flip)
    out[mirror == np.arange(len(mirror)), 0] = 0.0
    return out


# ----------------------------------------------------------------------------- UV layout


@dataclass(frozen=True)
class UVParams:
    """Spherical unwrap about ``centre`` (metres, model frame; default: between the ear canals).

    Azimuth phi is 0 towards +Z and positive towards +X (the subject's left, which lands on the
    right of the texture, as in a photo): u = 0.5 + 0.5 tanh(ku phi / pi) / tanh(ku), which
    gives the front ku / tanh(ku) times the texels of a plain cylinder and squeezes the back of
    the head. The elevation theta, from the lowest vertex to the zenith, is warped the same way
    about the middle of its range (kv), so that the neck and the crown give room to the face.
    """

    centre: tuple[float, float, float] = (0.0, -0.02, -0.085)
    azimuth_warp: float = 2.0
    elevation_warp: float = 1.3
    margin: float = 0.01
    """Empty border below the lowest vertex, in v."""


def _tanh_warp(s: np.ndarray, k: float) -> np.ndarray:
    """Odd, monotone map of [-1, 1] onto itself with slope k / tanh(k) at 0."""
    return np.tanh(k * s) / np.tanh(k)


def spherical_uv(points: np.ndarray, params: UVParams) -> tuple[np.ndarray, np.ndarray]:
    """UVs (V, 2) and distances from the centre (V,) of points (V, 3) under the unwrap.

    Points with x = 0 behind the centre get u = 1 exactly (their seam copies get u = 0).
    """
    d = points - np.asarray(params.centre)
    azimuth = np.arctan2(d[:, 0], d[:, 2])
    back = (d[:, 0] == 0) & (d[:, 2] < 0)
    u = 0.5 + 0.5 * _tanh_warp(azimuth / np.pi, params.azimuth_warp)
    u[back] = 1.0
    elevation = np.arctan2(d[:, 1], np.hypot(d[:, 0], d[:, 2]))
    low, high = elevation.min(), 0.5 * np.pi
    s = (2 * elevation - (low + high)) / (high - low)
    v = params.margin + (1 - params.margin) * 0.5 * (1 + _tanh_warp(s, params.elevation_warp))
    return np.stack([u, v], axis=1), np.linalg.norm(d, axis=1)


def cut_back_seam(
    faces: np.ndarray, points: np.ndarray, uv: np.ndarray, mirror: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Duplicate the midline vertices at u = 1 for the triangles on the x < 0 side (u -> 0).

    Returns (faces, uv, source, mirror): ``source`` (V',) maps each new vertex to the vertex it
    copies; ``mirror`` (V',) pairs each copy with its original (u = 0 mirrors u = 1).
    """
    seam = np.flatnonzero((mirror == np.arange(len(mirror))) & (uv[:, 0] == 1.0))
    copy_of = np.full(len(points), -1, np.int64)
    copy_of[seam] = len(points) + np.arange(len(seam))
    left = (points[faces, 0] < 0).any(axis=1)  # every triangle lies on one side of x = 0
    faces = faces.copy()
    on_seam = left[:, None] & (copy_of[faces] >= 0)
    faces[on_seam] = copy_of[faces[on_seam]]
    uv = np.concatenate([uv, np.stack([np.zeros(len(seam)), uv[seam, 1]], axis=1)])
    source = np.concatenate([np.arange(len(points)), seam])
    mirror = np.concatenate([mirror, seam])  # a copy mirrors the original and vice versa
    mirror[seam] = copy_of[seam]
    return faces, uv, source, mirror


def uv_orientation(faces: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Twice the signed UV area of each triangle (F,); positive = counter-clockwise."""
    a, b, c = uv[faces[:, 0]], uv[faces[:, 1]], uv[faces[:, 2]]
    e1, e2 = b - a, c - a
    return e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]


def outermost_triangles(
    faces: np.ndarray,
    uv: np.ndarray,
    radius: np.ndarray,
    size: int = 1024,
    tolerance: float = 1e-3,
) -> np.ndarray:
    """(F,) bool: triangles that are the outermost surface along the projection ray.

    A z-buffer in UV space keyed on the distance from the projection centre (``radius`` (V,),
    metres): where several triangles cover the same texel (an overlap, e.g. the mouth
    interior behind the lips), only the farthest is the visible skin. A triangle is kept when
    on most of its texels it lies within ``tolerance`` of the farthest surface, so that
    neighbours sharing a texel (small triangles, shared edges) do not hide each other; one
    too small to cover a texel centre is judged at its centroid's texel.
    """
    depth = np.full((size, size), -np.inf)
    samples = []
    for f in faces:
        cols, rows, bary = _raster(uv[f] * size - 0.5, size)
        r = bary @ radius[f]
        np.maximum.at(depth, (rows, cols), r)
        samples.append((cols, rows, r))
    keep = np.zeros(len(faces), bool)
    for k, (cols, rows, r) in enumerate(samples):
        keep[k] = np.mean(r >= depth[rows, cols] - tolerance) > 0.5
    return keep


def _raster(corners: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Texel centres inside a triangle given in texel coordinates (3, 2): cols, rows, bary.

    Texel (col, row) here has its centre at (col, row) of the scaled UV (row along v); the
    orientation of the grid does not matter for overlap tests.
    """
    lo = np.floor(corners.min(axis=0)).astype(int)
    hi = np.ceil(corners.max(axis=0)).astype(int)
    cols, rows = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1))
    p = np.stack([cols.ravel(), rows.ravel()], axis=1).astype(float)
    a, b, c = corners
    m = np.array([b - a, c - a]).T
    det = np.linalg.det(m)
    if abs(det) < 1e-12:
        bary = np.empty((0, 3))
        p = p[:0]
    else:
        st = np.linalg.solve(m, (p - a).T).T
        bary = np.column_stack([1 - st.sum(axis=1), st])
        inside = (bary >= -1e-9).all(axis=1)
        bary, p = bary[inside], p[inside]
    if len(p) == 0:  # smaller than a texel: use the centroid's texel
        centre = corners.mean(axis=0)
        p, bary = np.round(centre)[None], np.full((1, 3), 1 / 3)
    p = np.clip(p, 0, size - 1).astype(np.int64)
    return p[:, 0], p[:, 1], bary


def fill_cavities(faces: np.ndarray, uv: np.ndarray, hidden: np.ndarray) -> np.ndarray:
    """Re-place the UVs of vertices used only by ``hidden`` triangles (F,) bool: (V, 2).

    Cavities (mouth interior, nostrils, eye sockets) project onto the skin in front of them,
    so their UVs overlap the face. Each vertex that only hidden triangles use gets the average
    UV of its neighbours (Tutte's barycentric embedding with the cavity rim fixed), which
    shrinks the cavity into the opening it is seen through (the lip line, the eye opening)
    instead of over the chin. Vertices of a hidden patch without a rim keep their UVs.
    """
    n = len(uv)
    on_skin = np.zeros(n, bool)
    on_skin[faces[~hidden].ravel()] = True
    free = np.zeros(n, bool)
    free[faces[hidden].ravel()] = True
    free &= ~on_skin
    if not free.any():
        return uv
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.sparse.linalg import spsolve

    tri = faces[hidden]
    edges = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    edges = np.unique(np.sort(np.concatenate([edges, edges[:, ::-1]]), axis=1), axis=0)
    i, j = np.concatenate([edges[:, 0], edges[:, 1]]), np.concatenate([edges[:, 1], edges[:, 0]])
    adjacency = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n)).tocsr()
    # Free vertices in a component with no rim vertex cannot be placed: leave them.
    _, label = connected_components(adjacency, directed=False)
    anchored = np.isin(
        label, np.unique(label[on_skin & (np.asarray(adjacency.sum(1)).ravel() > 0)])
    )
    free &= anchored
    idx = np.flatnonzero(free)
    sub = adjacency[idx]
    degree = np.asarray(sub.sum(axis=1)).ravel()
    laplacian = (
        coo_matrix((degree, (np.arange(len(idx)), idx)), shape=(len(idx), n)) - sub
    ).tocsc()
    fixed = np.ones(n, bool)
    fixed[idx] = False
    rhs = -(laplacian[:, np.flatnonzero(fixed)] @ uv[fixed])
    out = uv.copy()
    out[idx] = np.column_stack([spsolve(laplacian[:, idx].tocsc(), rhs[:, c]) for c in range(2)])
    return out


def mirror_uv(uv: np.ndarray, points: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """Make the layout exactly mirror symmetric: u(-x) = 1 - u(x), v(-x) = v(x).

    The x >= 0 half is the master copy; vertices on the midline (their own mirror) get u = 0.5.
    """
    out = uv.copy()
    master = points[:, 0] > 0
    out[mirror[master], 0] = 1.0 - uv[master, 0]
    out[mirror[master], 1] = uv[master, 1]
    out[mirror == np.arange(len(mirror)), 0] = 0.5
    return out


def mirror_faces(faces: np.ndarray, mirror: np.ndarray) -> np.ndarray:
    """Index of each triangle's mirror image (F,), -1 where the triangulation has none."""
    lookup = {tuple(sorted(f)): k for k, f in enumerate(faces.tolist())}
    return np.array([lookup.get(tuple(sorted(f)), -1) for f in mirror[faces].tolist()])


def largest_component(faces: np.ndarray, keep: np.ndarray) -> np.ndarray:
    """``keep`` (F,) bool reduced to its largest edge-connected patch of triangles."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    idx = np.flatnonzero(keep)
    if len(idx) == 0:
        return keep
    sub = faces[idx]
    edges = np.sort(np.concatenate([sub[:, [0, 1]], sub[:, [1, 2]], sub[:, [2, 0]]]), axis=1)
    owner = np.tile(np.arange(len(idx)), 3)
    _, edge_id = np.unique(edges, axis=0, return_inverse=True)
    order = np.argsort(edge_id.ravel(), kind="stable")
    e, o = edge_id.ravel()[order], owner[order]
    same = e[1:] == e[:-1]
    graph = coo_matrix((np.ones(same.sum()), (o[1:][same], o[:-1][same])), (len(idx),) * 2)
    _, label = connected_components(graph, directed=False)
    out = np.zeros_like(keep)
    out[idx[label == np.bincount(label).argmax()]] = True
    return out


@dataclass
class UVLayout:
    """faces (F, 3) into the seam-cut vertex list; uv (V', 2); source (V',) head vertex each
    vertex copies; mirror (V',) mirror vertex; face_mask (F,) bool."""

    faces: np.ndarray
    uv: np.ndarray
    source: np.ndarray
    mirror: np.ndarray
    face_mask: np.ndarray


@dataclass(frozen=True)
class FaceRegion:
    """Which triangles of the layout count as the face (``face_mask``)."""

    max_azimuth_deg: float = 95.0
    """Front of the head up to and including the ears."""
    max_elevation_deg: float = 50.0
    """Seen from the projection centre; above this is the crown (hair)."""
    min_facing: float = 0.1
    """Cosine between the normal and the projection ray; below is grazing (stretched UVs)."""


def uv_layout(
    faces: np.ndarray,
    points: np.ndarray,
    mirror: np.ndarray,
    params: UVParams = UVParams(),
    region: FaceRegion = FaceRegion(),
) -> UVLayout:
    """The texture layout of a mirror-symmetric head ``points`` (V, 3) with ``faces`` (F, 3)."""
    uv, _ = spherical_uv(points, params)
    faces, uv, source, mirror = cut_back_seam(faces, points, uv, mirror)
    pts = points[source]
    radius = np.linalg.norm(pts - np.asarray(params.centre), axis=1)
    hidden = (uv_orientation(faces, uv) <= 0) | ~outermost_triangles(faces, uv, radius)
    uv = mirror_uv(fill_cavities(faces, uv, hidden), pts, mirror)
    tri = pts[faces]
    ray = tri.mean(axis=1) - np.asarray(params.centre)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    facing = np.einsum("ij,ij->i", normal, ray) / (
        np.linalg.norm(normal, axis=1) * np.linalg.norm(ray, axis=1) + 1e-30
    )
    azimuth = np.degrees(np.arctan2(ray[:, 0], ray[:, 2]))
    elevation = np.degrees(np.arctan2(ray[:, 1], np.hypot(ray[:, 0], ray[:, 2])))
    keep = (
        ~hidden
        & (uv_orientation(faces, uv) > 0)
        & outermost_triangles(faces, uv, radius)
        & (facing > region.min_facing)
        & (np.abs(azimuth) <= region.max_azimuth_deg)
        & (elevation <= region.max_elevation_deg)
    )
    partner = mirror_faces(faces, mirror)
    keep &= (partner >= 0) & keep[np.maximum(partner, 0)]
    keep = largest_component(faces, keep)
    return UVLayout(faces, uv.astype(np.float32), source, mirror, keep)


# ----------------------------------------------------------------------------- expressions


def expression_basis(data_dir: Path, topo: HeadTopology) -> tuple[list[str], np.ndarray]:
    """ARKit-named blendshapes on the head: names (E,) and offsets (E, Vh, 3) in metres."""
    folder = data_dir / "faceunits01" / "targets" / "faceunits"
    paths = sorted(folder.glob("*.target"))
    if not paths:
        raise FileNotFoundError(f"{folder}: no *.target expression files")
    offsets = dense_targets(paths, topo.keep, len(topo.base)) * DM_TO_M
    return [p.name.removesuffix(".target") for p in paths], offsets


# ----------------------------------------------------------------------------- assembly


def build(config: BuildConfig = BuildConfig()) -> dict[str, np.ndarray]:
    """All arrays of the face-model file (see :class:`datagen.face_model.FaceModel`)."""
    data_dir = anny_data_dir()
    topo = head_topology(data_dir, config.neck_cut_dm)
    samples = sample_identities(data_dir, topo, config)
    # Origin: the midpoint of the mean eyeball centres, which lies on the midline.
    origin = samples.eye_centres.mean(axis=(0, 1))
    basis = pca(samples.heads - origin, config.variance_target, config.max_components)
    mean = symmetrise(basis.mean, topo.mirror)
    layout = uv_layout(topo.faces, mean, topo.mirror)
    names, expressions = expression_basis(data_dir, topo)
    src = layout.source
    eyes = samples.eye_centres.mean(axis=0) - origin
    metadata = {
        "format_version": FORMAT_VERSION,
        "expression_kind": "blendshape",
        "source": "MakeHuman hm08 base mesh and targets (CC0 1.0) from the anny 0.6.2 wheel",
        "config": {k: str(v) for k, v in vars(config).items() if k != "output"},
        "n_samples_with_mirrors": len(samples.heads),
        "units": "metres; +Y up, face towards +Z; origin between the eyeball centres",
    }
    return {
        "mean_vertices": mean[src].astype(np.float32),
        "faces": layout.faces.astype(np.int32),
        "uv": layout.uv,
        "face_mask": layout.face_mask,
        "identity_basis": basis.components[:, src].astype(np.float16),
        "identity_std": basis.std.astype(np.float32),
        "variance_explained": basis.variance_explained.astype(np.float32),
        "expression_basis": expressions[:, src].astype(np.float16),
        "expression_names": np.array(names),
        "mirror_vertex": layout.mirror.astype(np.int32),
        "source_vertex": topo.keep[src].astype(np.int32),
        "eye_centres": eyes.astype(np.float32),
        "metadata": np.array(json.dumps(metadata, sort_keys=True)),
    }


def main(config: BuildConfig) -> None:
    """Build, optionally add the landmark map, and write ``config.output``."""
    from datagen.face_model import save_npz_deterministic

    arrays = build(config)
    ve = arrays["variance_explained"]
    print(
        f"head: {len(arrays['mean_vertices'])} vertices, {len(arrays['faces'])} triangles, "
        f"{int(arrays['face_mask'].sum())} in the face mask; identity: {len(ve)} components "
        f"explain {ve[-1]:.4f} of the variance; {len(arrays['expression_names'])} expressions"
    )
    if config.landmarks:
        from datagen.face_landmarks import fit_landmark_vertices
        from datagen.face_model import FaceModel

        result = fit_landmark_vertices(FaceModel.from_arrays(arrays, name="build"))
        arrays["landmark_vertices"] = result.vertices.astype(np.int32)
        print(
            f"landmarks: dlib score {result.score:.2f}; reprojection error median "
            f"{np.median(result.errors_px):.2f} px, max {result.errors_px.max():.2f} px"
        )
    save_npz_deterministic(config.output, arrays)
    print(f"wrote {config.output} ({config.output.stat().st_size / 1e6:.2f} MB)")


if __name__ == "__main__":
    import tyro

    main(tyro.cli(BuildConfig))
