"""Fit of the morphable model to 68 iBUG landmarks: head pose, then identity and expression.

:func:`fit_landmarks` takes the 68 landmarks (68, 2) of one face (continuous pixel coordinates,
x right, y down, pixel centres at +0.5, as :mod:`datagen.face_detect` returns them) and the
image size, and returns a :class:`FitResult`: coefficients of the :class:`FaceModel` and a
:class:`datagen.camera.Camera` with the head pose folded into its ``R, t``, so that
``model.mesh(result.identity, result.expression)`` seen through ``result.camera`` overlays the
photo.

Camera: a pinhole with ``fx = fy = focal_factor * max(W, H)`` and the principal point at the
image centre (see :class:`FitConfig`). Pixel of a model point X (metres, model frame):

    x_cam = R X + t,    u = fx x_cam[0] / x_cam[2] + cx,    v = fy x_cam[1] / x_cam[2] + cy

Energy minimised (code name -> symbol): ``identity`` -> alpha (standard deviations, so its
Gaussian prior is ||alpha||^2), ``expression`` -> beta (blendshape weights, bounded to [0, 1];
PCA expression models are treated like alpha), ``w_k`` the landmark weights, ``s`` the landmark
noise ``landmark_sigma`` times the detected outer-eye-corner distance ``d_io`` (pixels):

    E = sum_k w_k ||u_k(R, t, alpha, beta) - l_k||^2 / s^2
        + identity_prior ||alpha||^2 + expression_prior ||beta||^2

the maximum a posteriori estimate of Blanz and Vetter (1999, Sec. 4) with landmarks in place of
pixels. Stages: (1) ``init``: an affine camera fitted to the mean face's inner landmarks (17-67)
and projected onto the nearest scaled rotation (the scaled orthographic camera of
Tomasi-Kanade); (2) ``rigid``: R, t on the pinhole reprojection; (3) ``shape``: R, t, alpha and
beta together. Both solves are a projected Levenberg-Marquardt (which keeps beta in its
bounds) with an analytic Jacobian; the rotation is a rotation vector whose
derivative is Gallego and Yezzi's formula (J. Math. Imaging Vis. 2015, eq. 9).

Contour landmarks (jaw, 0-16) follow the yaw ("landmark marching", Zhu et al., CVPR 2015,
Sec. 3.2): dlib places them on the visible outline of the face, which on a turned head is the
silhouette of the far cheek, not the fixed jaw vertex. For each jaw landmark a set of candidate
vertices is precomputed on the mean face: a horizontal band at the landmark vertex's height, on
its side of the face, from the landmark vertex inwards to the front (only the front-most vertex
per 3 mm column, so the line lies on the skin). Before each solve every jaw landmark (but the
chin, 8) is matched to the candidate that lies farthest outwards in the current view, and the
solve and the matching alternate ``contour_rounds`` times. On the near side of a turned head the
original jaw vertex stays the most outward one, so only the far side moves.

Angles: ``yaw`` and ``pitch`` are the camera's azimuth and elevation around the head in degrees,
as :mod:`evaluation.protocol` places its cameras (yaw > 0: the camera sees the face's +x side,
the subject's left cheek; pitch > 0: it looks from above), ``roll`` the head's rotation in the
image, counter-clockwise positive. With ``F = diag(1, -1, -1)`` (the model frame, +Y up and
facing +Z, seen by a frontal OpenCV camera):

    R = F Rz(roll) Rx(pitch) Ry(-yaw)
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass, field

import numpy as np

from datagen.camera import Camera
from datagen.face_model import FaceModel

__all__ = ["FitConfig", "FitError", "FitResult", "fit_landmarks", "head_angles", "overlay_error"]

N_LANDMARKS = 68
JAW = np.arange(17)
CHIN = 8
INNER = np.arange(17, 68)
EYE_CORNERS = (36, 45)  # outer eye corners: the 300-W normalisation (Sagonas et al., 2016)
FRONTAL = np.diag([1.0, -1.0, -1.0])
"""Model frame (+Y up, face towards +Z) -> camera frame of a camera that faces the face."""


class FitError(ValueError):
    """Landmarks or an image size the fit cannot use; the message names the value."""


@dataclass(frozen=True)
class FitConfig:
    """Settings of :func:`fit_landmarks`."""

    focal_factor: float = 2.0
    """fx = fy = focal_factor * max(W, H) pixels, principal point at the image centre. 2.0 is
    a horizontal field of view of about 28 degrees on a landscape image, a 70 mm lens on a full
    frame: portraits are taken at 50-135 mm, and crops of them only narrow the view. Landmarks
    hardly tell focal length from distance (a wrong focal is absorbed by the distance), so the
    pose and shape barely depend on it."""
    focal_px: float | None = None
    """A known focal length in pixels; overrides ``focal_factor``."""
    landmark_sigma: float = 0.03
    """Expected landmark noise as a fraction of the outer-eye-corner distance (the unit of the
    landmark term; dlib's error on 300-W is a few per cent)."""
    identity_prior: float = 1.0
    """Weight of ||identity||^2 (identity in standard deviations: 1 is the model's own
    Gaussian prior)."""
    expression_prior: float = 2.0
    """Weight of ||expression||^2 (blendshape weights in [0, 1])."""
    contour_weight: float = 0.5
    """Weight of the jaw contour landmarks (0-16), which dlib places least reliably; the
    others have weight 1."""
    contour_follows_yaw: bool = True
    """Match each jaw landmark to the silhouette vertex along its contour line (module notes);
    False keeps the model's fixed landmark vertices."""
    snap_landmarks_to_surface: bool = True
    """Replace a landmark vertex lying more than 5 mm behind the front-most vertex within 3 mm
    of it (in x, y of the mean face) by that front-most vertex. The shipped model's eye
    landmarks (36-38, 40, 41 and mirrors) sit at the back of the eye socket, about 30 mm behind
    the eyelids that dlib sees, which biases the yaw of a turned head by half."""
    contour_rounds: int = 3
    """Alternations of contour matching and solving, in each of the rigid and shape stages."""
    contour_band: float = 0.006
    """Half-height in metres of the horizontal band of a jaw landmark's candidate vertices."""
    rigid_iterations: int = 30
    """Most residual evaluations of each rigid solve."""
    shape_iterations: int = 60
    """Most residual evaluations of each shape solve."""
    fit_identity: bool = True
    fit_expression: bool = True
    small_face_px: float = 64.0
    """A face narrower than this (landmark box, pixels) gets a warning."""

    def focal(self, width: int, height: int) -> float:
        """The focal length in pixels for an image of ``width`` x ``height``."""
        return float(self.focal_px) if self.focal_px else self.focal_factor * max(width, height)


@dataclass
class FitResult:
    """A fitted face. identity (n_identity,) standard deviations; expression (n_expression,);
    camera: model frame -> camera (the head pose folded into R, t); yaw, pitch, roll: degrees
    (module notes); detected and fitted landmarks (68, 2) pixels; landmark_error_px: mean
    distance between them; landmark_error_iod: the same over the detected outer-eye-corner
    distance; landmark_vertices (68,): the model vertex each landmark was matched to last;
    stages: [{stage, landmark_error_px, seconds}]; warnings: things a user should know."""

    identity: np.ndarray
    expression: np.ndarray
    camera: Camera
    yaw: float
    pitch: float
    roll: float
    detected_landmarks: np.ndarray
    fitted_landmarks: np.ndarray
    landmark_error_px: float
    landmark_error_iod: float
    landmark_vertices: np.ndarray
    stages: list[dict] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    config: FitConfig = field(default_factory=FitConfig)

    def to_json(self) -> dict:
        """Every field as plain JSON types (lists, floats, ints, strings)."""
        cam = self.camera
        return {
            "identity": _floats(self.identity),
            "expression": _floats(self.expression),
            "camera": {
                "K": _floats(cam.K),
                "R": _floats(cam.R),
                "t": _floats(cam.t),
                "width": int(cam.width),
                "height": int(cam.height),
            },
            "yaw_deg": float(self.yaw),
            "pitch_deg": float(self.pitch),
            "roll_deg": float(self.roll),
            "detected_landmarks": _floats(self.detected_landmarks),
            "fitted_landmarks": _floats(self.fitted_landmarks),
            "landmark_error_px": float(self.landmark_error_px),
            "landmark_error_iod": float(self.landmark_error_iod),
            "landmark_vertices": [int(i) for i in self.landmark_vertices],
            "stages": [dict(s) for s in self.stages],
            "warnings": list(self.warnings),
            "config": asdict(self.config),
        }


def _floats(a: np.ndarray) -> list:
    return np.asarray(a, np.float64).tolist()


# ----------------------------------------------------------------------------- rotations


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _rodrigues(w: np.ndarray) -> np.ndarray:
    theta = np.linalg.norm(w)
    if theta < 1e-12:
        return np.eye(3) + _skew(w)
    k = _skew(w / theta)
    return np.eye(3) + np.sin(theta) * k + (1 - np.cos(theta)) * (k @ k)


def _rotation_vector(R: np.ndarray) -> np.ndarray:
    """Inverse of :func:`_rodrigues` (angles below pi)."""
    cos = np.clip(0.5 * (np.trace(R) - 1.0), -1.0, 1.0)
    theta = np.arccos(cos)
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])
    if theta < 1e-9:
        return 0.5 * axis
    return theta * axis / (2.0 * np.sin(theta))


def _rodrigues_derivatives(w: np.ndarray, R: np.ndarray) -> np.ndarray:
    """dR/dw_i (3, 3, 3), Gallego and Yezzi (2015), eq. 9:
    dR/dw_i = (w_i [w]x + [w x (I - R) e_i]x) R / ||w||^2."""
    n2 = float(w @ w)
    if n2 < 1e-16:
        return np.stack([_skew(e) for e in np.eye(3)])
    eye = np.eye(3)
    return np.stack(
        [(w[i] * _skew(w) + _skew(np.cross(w, (eye - R)[:, i]))) @ R / n2 for i in range(3)]
    )


def head_angles(R: np.ndarray) -> tuple[float, float, float]:
    """(yaw, pitch, roll) degrees of a model -> camera rotation, R = F Rz(roll) Rx(pitch)
    Ry(-yaw) (module notes)."""
    M = FRONTAL @ np.asarray(R, np.float64)
    pitch = np.arcsin(np.clip(M[2, 1], -1.0, 1.0))
    yaw = np.arctan2(M[2, 0], M[2, 2])
    roll = np.arctan2(-M[0, 1], M[1, 1])
    return float(np.degrees(yaw)), float(np.degrees(pitch)), float(np.degrees(roll))


def overlay_error(model: FaceModel, fit: FitResult, vertices: np.ndarray, camera: Camera) -> float:
    """Mean pixel distance over the face region between the fitted mesh through the fitted
    camera and a known face's ``vertices`` (the model's full vertex set) through its true
    ``camera``: how far a fit of a synthetic photo lies from the truth in the image."""
    region = np.unique(model.faces[model.face_mask])
    fitted = model.vertices(fit.identity, fit.expression)[region].astype(float)
    return float(
        np.linalg.norm(
            fit.camera.project(fitted) - camera.project(vertices[region].astype(float)), axis=1
        ).mean()
    )


# ----------------------------------------------------------------------------- contours


def _surface_landmarks(model: FaceModel, radius: float = 0.003, depth: float = 0.005):
    """Landmark vertices (68,) with those deep behind the face's front replaced (FitConfig)."""
    return surface_landmark_vertices(model.mean_vertices, model.landmark_vertices, radius, depth)


def surface_landmark_vertices(
    vertices: np.ndarray, landmarks: np.ndarray, radius: float = 0.003, depth: float = 0.005
) -> np.ndarray:
    """Landmark vertex indices (68,) of a face (V, 3) facing +Z, with each one lying more than
    ``depth`` metres behind the front-most vertex within ``radius`` of it (in x, y) replaced
    by that vertex (``FitConfig.snap_landmarks_to_surface``)."""
    v = np.asarray(vertices, np.float64)
    out = np.asarray(landmarks, np.int64).copy()
    for k, j in enumerate(out):
        near = np.flatnonzero(np.linalg.norm(v[:, :2] - v[j, :2], axis=1) < radius)
        front = near[np.argmax(v[near, 2])]
        if v[front, 2] - v[j, 2] > depth:
            out[k] = front
    return out


def _contour_candidates(model: FaceModel, band: float) -> list[np.ndarray]:
    """Per jaw landmark, the vertex indices of its contour line on the mean face (module)."""
    v = np.asarray(model.mean_vertices, np.float64)
    out = []
    for k in JAW:
        j = int(model.landmark_vertices[k])
        x, y, z = v[j]
        if k == CHIN or abs(x) < 1e-6:
            out.append(np.array([j]))
            continue
        side = np.sign(x)
        sel = (
            (np.abs(v[:, 1] - y) < band)
            & (v[:, 0] * side > 0.3 * abs(x))
            & (v[:, 0] * side <= abs(x) + 1e-4)
            & (v[:, 2] >= z - 1e-4)
        )
        idx = np.flatnonzero(sel)
        column = np.floor(v[idx, 0] * side / 0.003).astype(int)
        front = [idx[column == c][np.argmax(v[idx[column == c], 2])] for c in np.unique(column)]
        out.append(np.unique(np.array([j, *front])))
    return out


def _match_contour(
    lines: list[np.ndarray], vertices: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray
) -> np.ndarray:
    """Per jaw landmark, the candidate farthest outwards (its side's image direction of the
    model's +x axis) in the current view; vertices (V, 3) of the current face."""
    out = np.empty(len(lines), np.int64)
    x_axis = (K @ R[:, 0])[:2]
    for k, cand in enumerate(lines):
        if len(cand) == 1:
            out[k] = cand[0]
            continue
        side = np.sign(vertices[cand[0], 0]) or 1.0
        pix = _project(vertices[cand], R, t, K)
        out[k] = cand[np.argmax(side * pix @ x_axis)]
    return out


# ----------------------------------------------------------------------------- the solver


def _project(X: np.ndarray, R: np.ndarray, t: np.ndarray, K: np.ndarray) -> np.ndarray:
    c = X @ R.T + t
    return c[:, :2] / c[:, 2:3] * np.diag(K)[:2] + K[:2, 2]


class _Problem:
    """Residuals and Jacobian of E (module notes) over x = [w (3), t (3), alpha, beta], for a
    fixed set of landmark vertices; ``free`` selects the entries being solved."""

    def __init__(self, model, idx, targets, weights, scale, K, cfg, free):
        n_id, n_ex = model.n_identity, model.n_expression
        self.mean = np.asarray(model.mean_vertices, np.float64)[idx]
        std = np.asarray(model.identity_std, np.float64)
        identity = np.asarray(model.identity_basis, np.float64)[:, idx] * std[:, None, None]
        self.A = np.moveaxis(identity, 0, -1)  # (L, 3, n_identity), metres per std
        self.B = np.moveaxis(np.asarray(model.expression_basis, np.float64)[:, idx], 0, -1)
        self.targets, self.K, self.free = targets, K, free
        self.sqw = np.sqrt(weights)[:, None] / scale
        self.n_id, self.n_ex = n_id, n_ex
        self.prior = np.concatenate(
            [
                np.full(n_id, np.sqrt(cfg.identity_prior)),
                np.full(n_ex, np.sqrt(cfg.expression_prior)),
            ]
        )
        self.full = None

    def _split(self, x):
        full = self.full.copy()
        full[self.free] = x
        return full, full[:3], full[3:6], full[6 : 6 + self.n_id], full[6 + self.n_id :]

    def shape(self, a, b):
        return self.mean + self.A @ a + self.B @ b

    def residuals(self, x):
        _, w, t, a, b = self._split(x)
        pix = _project(self.shape(a, b), _rodrigues(w), t, self.K)
        r = ((pix - self.targets) * self.sqw).ravel()
        return np.concatenate([r, self.prior * np.concatenate([a, b])])

    def jacobian(self, x):
        _, w, t, a, b = self._split(x)
        R = _rodrigues(w)
        X = self.shape(a, b)
        c = X @ R.T + t
        f = np.diag(self.K)[:2]
        inv_z = 1.0 / c[:, 2]
        # d(u, v)/d x_cam: (L, 2, 3)
        dp = np.zeros((len(X), 2, 3))
        dp[:, 0, 0] = f[0] * inv_z
        dp[:, 1, 1] = f[1] * inv_z
        dp[:, :, 2] = -f * c[:, :2] * inv_z[:, None] ** 2
        dp *= self.sqw[:, :, None]
        dR = _rodrigues_derivatives(w, R)  # (3, 3, 3)
        dc_dw = np.einsum("iab,lb->lai", dR, X)  # (L, 3, 3)
        dc_da = np.einsum("ab,lbk->lak", R, self.A)
        dc_db = np.einsum("ab,lbk->lak", R, self.B)
        dc = np.concatenate([dc_dw, np.broadcast_to(np.eye(3), (len(X), 3, 3)), dc_da, dc_db], 2)
        J_lm = np.einsum("lpa,lan->lpn", dp, dc).reshape(-1, dc.shape[2])
        J_prior = np.zeros((self.n_id + self.n_ex, dc.shape[2]))
        J_prior[:, 6:] = np.diag(self.prior)
        return np.concatenate([J_lm, J_prior])[:, self.free]


def _solve(problem: _Problem, full: np.ndarray, lower, upper, iterations: int) -> np.ndarray:
    """Projected Levenberg-Marquardt (Kanzow, Yamashita and Fukushima, J. Comput. Appl. Math.
    2004): a damped Gauss-Newton step on the normal equations, clipped to the bounds; entries
    held at a bound by the gradient are frozen for that step. 123 unknowns at most, so the
    normal equations are solved directly (no SVD, which is slow on a busy CPU)."""
    problem.full = full
    lo, hi = lower[problem.free], upper[problem.free]
    x = np.clip(full[problem.free], lo, hi)
    r = problem.residuals(x)
    cost = float(r @ r)
    damping = 1e-3
    for _ in range(iterations):
        J = problem.jacobian(x)
        g = J.T @ r
        H = J.T @ J
        active = ((x <= lo) & (g > 0)) | ((x >= hi) & (g < 0))
        keep = ~active
        Hk = H[np.ix_(keep, keep)]
        diag = np.diag(Hk).copy()
        improved = False
        while damping < 1e10:
            step = np.zeros_like(x)
            try:
                step[keep] = -np.linalg.solve(Hk + damping * np.diag(diag + 1e-12), g[keep])
            except np.linalg.LinAlgError:
                damping *= 10.0
                continue
            x_new = np.clip(x + step, lo, hi)
            r_new = problem.residuals(x_new)
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                improved = True
                break
            damping *= 10.0
        if not improved:
            break
        decrease = (cost - cost_new) / max(cost, 1e-300)
        x, r, cost = x_new, r_new, cost_new
        damping = max(damping / 10.0, 1e-9)
        if decrease < 1e-7:
            break
    out = full.copy()
    out[problem.free] = x
    return out


def _initial_pose(model: FaceModel, landmarks: np.ndarray, K: np.ndarray):
    """Scaled orthographic camera from the inner landmarks of the mean face: (w, t)."""
    X = np.asarray(model.mean_vertices, np.float64)[model.landmark_vertices[INNER]]
    x = landmarks[INNER]
    Xc, xc = X - X.mean(0), x - x.mean(0)
    A = np.linalg.lstsq(Xc, xc, rcond=None)[0].T  # (2, 3): xc ~ A Xc
    U, S, Vt = np.linalg.svd(A, full_matrices=False)
    rows = U @ Vt  # nearest pair of orthonormal rows
    s = float(S.mean())
    R = np.vstack([rows, np.cross(rows[0], rows[1])])
    f = float(K[0, 0])
    z0 = f / s
    t = np.empty(3)
    t[:2] = (x.mean(0) - K[:2, 2]) / s - R[:2] @ X.mean(0)
    t[2] = z0 - R[2] @ X.mean(0)
    return _rotation_vector(R), t


# ----------------------------------------------------------------------------- public


def fit_landmarks(
    model: FaceModel,
    landmarks: np.ndarray,
    width: int,
    height: int,
    cfg: FitConfig = FitConfig(),
) -> FitResult:
    """Fit ``model`` to 68 iBUG landmarks (68, 2) (pixels, x right, y down, centres at +0.5)
    of a ``width`` x ``height`` image: see the module notes for the camera, energy and stages.

    Raises :class:`FitError` for landmarks that are not (68, 2) finite numbers, an image size
    that is not positive, or a model without landmark vertices.
    """
    landmarks = _check(model, landmarks, width, height)
    t_start = time.perf_counter()
    f = cfg.focal(width, height)
    K = np.array([[f, 0.0, width / 2.0], [0.0, f, height / 2.0], [0.0, 0.0, 1.0]])
    iod = float(np.linalg.norm(landmarks[EYE_CORNERS[0]] - landmarks[EYE_CORNERS[1]]))
    if cfg.snap_landmarks_to_surface:
        idx = _surface_landmarks(model)
    else:
        idx = np.asarray(model.landmark_vertices, np.int64).copy()
    stages: list[dict] = []
    full = _fit_stages(model, landmarks, K, cfg.landmark_sigma * max(iod, 1.0), idx, cfg, stages)

    n_id = model.n_identity
    R, t = _rodrigues(full[:3]), full[3:6].copy()
    fitted = _landmarks_of(model, full, idx, K)
    errors = np.linalg.norm(fitted - landmarks, axis=1)
    warnings = _fit_warnings(R, t, landmarks, errors, iod, cfg)
    yaw, pitch, roll = head_angles(R)
    stages.append(
        {
            "stage": "total",
            "landmark_error_px": float(errors.mean()),
            "seconds": time.perf_counter() - t_start,
        }
    )
    return FitResult(
        identity=full[6 : 6 + n_id].copy(),
        expression=full[6 + n_id :].copy(),
        camera=Camera(K, R, t, int(width), int(height)),
        yaw=yaw,
        pitch=pitch,
        roll=roll,
        detected_landmarks=landmarks.copy(),
        fitted_landmarks=fitted,
        landmark_error_px=float(errors.mean()),
        landmark_error_iod=float(errors.mean() / max(iod, 1e-9)),
        landmark_vertices=idx.copy(),
        stages=stages,
        warnings=warnings,
        config=cfg,
    )


def _fit_stages(model: FaceModel, landmarks: np.ndarray, K: np.ndarray, scale: float,
                idx: np.ndarray, cfg: FitConfig, stages: list[dict]) -> np.ndarray:  # fmt: skip
    """The stages of the module notes: the initial pose, then the rigid and the shape solves
    (the contour's landmark vertices ``idx`` re-matched in place each round), each appended to
    ``stages`` -> the parameters (rotation vector, translation, identity, expression)."""
    weights = np.ones(N_LANDMARKS)
    weights[JAW] = cfg.contour_weight
    n_id, n_ex = model.n_identity, model.n_expression
    n = 6 + n_id + n_ex
    lower, upper = np.full(n, -np.inf), np.full(n, np.inf)
    if model.expression_kind == "blendshape":
        lower[6 + n_id :], upper[6 + n_id :] = 0.0, 1.0
    lines = _contour_candidates(model, cfg.contour_band) if cfg.contour_follows_yaw else None
    full = np.zeros(n)

    def record(name: str, t0: float) -> None:
        err = np.linalg.norm(_landmarks_of(model, full, idx, K) - landmarks, axis=1).mean()
        stages.append(
            {"stage": name, "landmark_error_px": float(err), "seconds": time.perf_counter() - t0}
        )

    t0 = time.perf_counter()
    full[:3], full[3:6] = _initial_pose(model, landmarks, K)
    record("init", t0)
    free_rigid = np.zeros(n, bool)
    free_rigid[:6] = True
    free_shape = free_rigid.copy()
    free_shape[6 : 6 + n_id] = cfg.fit_identity
    free_shape[6 + n_id :] = cfg.fit_expression
    plan = [("rigid", free_rigid, cfg.rigid_iterations)]
    if free_shape[6:].any():
        plan.append(("shape", free_shape, cfg.shape_iterations))
    for name, free, iterations in plan:
        t0 = time.perf_counter()
        for _ in range(max(1, cfg.contour_rounds) if lines else 1):
            if lines is not None:
                vertices = model.vertices(full[6 : 6 + n_id], full[6 + n_id :]).astype(np.float64)
                R = _rodrigues(full[:3])
                idx[JAW] = _match_contour(lines, vertices, R, full[3:6], K)
            problem = _Problem(model, idx, landmarks, weights, scale, K, cfg, free)
            full = _solve(problem, full, lower, upper, iterations)
        record(name, t0)
    return full


def _fit_warnings(R, t, landmarks, errors, iod: float, cfg: FitConfig) -> list[str]:
    """What a user should know of a fit: a head turned away, a small face, a large error."""
    warnings = []
    if t[2] <= 0 or (R @ np.array([0.0, 0.0, 1.0]))[2] > 0:
        warnings.append("the fitted head faces away from the camera or lies behind it")
    width_px = float(np.ptp(landmarks[:, 0]))
    if width_px < cfg.small_face_px:
        warnings.append(
            f"the face is {width_px:.0f} px across (under {cfg.small_face_px:.0f}): its fit "
            "and texture are coarse"
        )
    if errors.mean() > 0.1 * iod:
        warnings.append(
            f"landmark error {errors.mean():.1f} px is over 10% of the eye-corner distance "
            f"({iod:.1f} px): the fit may be poor"
        )
    return warnings


def _landmarks_of(model: FaceModel, full: np.ndarray, idx: np.ndarray, K: np.ndarray):
    n_id = model.n_identity
    X = model.vertices(full[6 : 6 + n_id], full[6 + n_id :])[idx].astype(np.float64)
    return _project(X, _rodrigues(full[:3]), full[3:6], K)


def _check(model: FaceModel, landmarks: np.ndarray, width: int, height: int) -> np.ndarray:
    if model.landmark_vertices is None:
        raise FitError(f"{model.name}: the model has no landmark_vertices to fit landmarks to")
    points = np.asarray(landmarks, np.float64)
    if points.shape != (N_LANDMARKS, 2):
        raise FitError(f"landmarks must be (68, 2) pixel coordinates, got shape {points.shape}")
    if not np.isfinite(points).all():
        raise FitError("landmarks contain NaN or infinity")
    if int(width) <= 0 or int(height) <= 0:
        raise FitError(f"image size must be positive, got {width}x{height}")
    return points
