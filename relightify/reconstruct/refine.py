"""Photometric refinement of a landmark fit: pose, shape, spherical-harmonics light and albedo.

:func:`refine_fit` starts from a :class:`relightify.reconstruct.fit.FitResult` and minimises
the difference between the photo and a Lambertian model of it (pose, shape: torch's autograd
on the CPU and Adam, Kingma and Ba, ICLR 2015; light and albedo: in closed form), while the
landmark term and the Gaussian priors of :mod:`relightify.reconstruct.fit` keep the fit
anchored. It returns a :class:`Refinement`: the
refined fit, or the landmark fit unchanged when the refinement made the landmark error worse
(:attr:`RefineConfig.reject_tolerance_px`), and what the stage measured.

The renderer "renders by sampling": the face region's vertices of the current mesh are
projected through the pinhole camera of fit.py (``x_cam = R X + t``, ``u = fx x/z + cx``,
``v = fy y/z + cy``) and the photo is sampled bilinearly there (``grid_sample``), so the
gradient reaches pose and shape through the photo's image gradient. Only the vertices that
the photo observes count: facing the camera (normal-to-view cosine at least ``min_cos``) and
passing the depth test of :func:`relightify.reconstruct.unwrap.visible_points` against a ray-cast
depth buffer of the current mesh, recomputed without gradient every ``visibility_every``
iterations.

Symbols (code name -> symbol): ``a`` per-vertex albedo rho_i (linear RGB, its mean over the
face held at 1 per channel: albedo and light are known only up to a scale per channel, which
the light takes), ``light`` L_lm (9 x 3 radiance SH coefficients of the distant light, in the
camera frame: x right, y down, z forward), ``n_i`` the vertex normal in the camera frame,
``I`` the photo in linear RGB (sRGB decoded), ``u_i`` the pixel of vertex i. The model colour
is the Lambertian radiance under an environment expanded to order 2 (Ramamoorthi and
Hanrahan 2001; the harmonics Y_lm and band weights A_l of :mod:`relightify.spherical_harmonics`):

    E(n) = sum_{l<=2, m} A_l L_lm Y_lm(n)                  (irradiance)
    c_i = rho_i E(n_i) / pi                                 (outgoing radiance)

Energy (``s`` and ``w_k`` as in fit.py; ``h_d`` the Huber function of width ``d`` =
``huber_delta``; V the visible vertices; edges of the face triangles; ``m(i)`` the mirror
vertex):

    E = photometric_weight mean_{i in V, channel} h_d(I(u_i) - c_i) / d^2
        + landmark_weight sum_k w_k ||u_k - l_k||^2 / s^2
        + identity_prior ||alpha||^2 + expression_prior ||beta||^2
        + albedo_smoothness mean_edges ||rho_i - rho_j||^2
        + albedo_symmetry mean_i ||rho_i - rho_m(i)||^2

For a fixed geometry, E is quadratic in L given rho and in rho given L once the Huber
function is replaced by its iteratively reweighted square (weights min(1, d / |r|)): the light
is a 9 x 9 least-squares solve per channel, the albedo a sparse solve with its two priors
(conjugate gradients); ``light_rounds`` alternations make "the light and albedo" of a
geometry. Steps: (1) the light and albedo of the landmark fit's geometry: the photometric
error "before"; (2) ``iterations`` Adam steps on the rotation vector (a left increment of the
fit's R), the translation, identity and expression (projected onto [0, 1] after each step for
a blendshape model, as fit.py bounds it), the light and albedo re-solved every
``appearance_every`` steps; (3) the light and albedo of the final geometry (the error
"after"), and its landmark error computed as fit.py reports it, against the landmark fit's:
the refinement is kept only when it is not worse by more than ``reject_tolerance_px``.

The optimisation runs on a crop of the photo around the landmarks, resampled so that the
crop's longer side is at most ``work_px`` pixels (the camera's K scaled and shifted to it);
the landmark term stays in the photo's own pixels. No I/O here; torch's thread count is the
caller's.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from datagen.camera import Camera
from datagen.face_model import FaceModel
from relightify.reconstruct.fit import EYE_CORNERS, JAW, FitResult, head_angles
from relightify.spherical_harmonics import (
    fit_sh_ridge,
    lambertian_weights,
    sh_basis_torch,
    sh_radiance_torch,
)

__all__ = ["RefineConfig", "RefineError", "Refinement", "refine_fit"]


class RefineError(ValueError):
    """A configuration, photo or fit the refinement cannot use; the message names the value."""


@dataclass(frozen=True)
class RefineConfig:
    """Settings of :func:`refine_fit` (module notes for the energy)."""

    iterations: int = 100
    """Adam steps on pose, shape, light and albedo together."""
    light_rounds: int = 3
    """Alternations of the closed-form light and albedo solves (each time visibility is
    recomputed; the first on the landmark fit's geometry gives the error "before")."""
    pose_lr: float = 1e-3
    """Adam step of the rotation vector (radians) and of the translation (metres)."""
    shape_lr: float = 0.02
    """Adam step of the identity (standard deviations) and expression coefficients."""
    appearance_every: int = 10
    """Iterations between the closed-form solves of light and albedo (for the geometry then
    current); between them the geometry moves under a fixed light and albedo."""
    photometric_weight: float = 1000.0
    """Weight of the photometric term (a mean over the visible vertices, in units of
    ``huber_delta``^2: a residual of ``huber_delta`` costs half of it)."""
    huber_delta: float = 0.03
    """Width of the Huber loss on the linear-RGB residual: beyond it the loss grows linearly,
    so hair, glasses and highlights that the model cannot explain pull less."""
    landmark_weight: float = 0.1
    """Weight of fit.py's landmark term (1: as the landmark fit weighs it)."""
    identity_prior: float | None = None
    """Weight of ||identity||^2; None: the landmark fit's (``FitConfig.identity_prior``)."""
    expression_prior: float | None = None
    """Weight of ||expression||^2; None: the landmark fit's."""
    albedo_smoothness: float = 3000.0
    """Weight of the mean squared albedo difference across the face triangles' edges: without
    it the per-vertex albedo explains every pixel and the geometry learns nothing."""
    albedo_symmetry: float = 3000.0
    """Weight of the mean squared difference between each vertex's albedo and its mirror
    vertex's (skin is nearly symmetric; the shading of a side light is not)."""
    sh_order: int = 2
    """Highest SH band: 0 (ambient, 1 coefficient per channel), 1 (4) or 2 (9)."""
    visibility_every: int = 30
    """Iterations between recomputations of the visible vertices (no gradient)."""
    min_cos: float = 0.3
    """A vertex is visible when its normal faces the camera with at least this cosine."""
    depth_tolerance: float = 0.004
    """Metres a vertex may lie behind the depth buffer and still count as visible."""
    work_px: int = 256
    """Longer side, pixels, of the crop around the landmarks that the refinement samples."""
    crop_margin: float = 0.35
    """The crop is the landmarks' box grown by this share of its size on every side."""
    blur_px: float = 1.0
    """Gaussian blur (sigma, crop pixels) of the photo before sampling: a wider basin for the
    image gradient."""
    reject_tolerance_px: float = 0.05
    """Keep the landmark fit when the refinement raises the landmark error by more than this."""

    def check(self) -> None:
        """Raise :class:`RefineError` naming a field with a value outside its range."""
        if self.sh_order not in (0, 1, 2):
            raise RefineError(f"RefineConfig.sh_order must be 0, 1 or 2, got {self.sh_order}")
        if self.iterations < 0 or self.light_rounds < 1:
            raise RefineError("RefineConfig.iterations >= 0 and light_rounds >= 1 expected, got "
                              f"{self.iterations} and {self.light_rounds}")  # fmt: skip
        if min(self.visibility_every, self.appearance_every) < 1 or self.work_px < 32:
            raise RefineError("RefineConfig.visibility_every, appearance_every >= 1 and "
                              f"work_px >= 32 expected, got {self.visibility_every}, "
                              f"{self.appearance_every} and {self.work_px}")  # fmt: skip
        if self.huber_delta <= 0:
            raise RefineError(f"RefineConfig.huber_delta must be positive, got {self.huber_delta}")


@dataclass
class Refinement:
    """What :func:`refine_fit` did. fit: the refined fit if kept, else the landmark fit (both
    with a ``refine`` stage); refined: the refinement's own fit, kept or not; kept: whether
    the refinement was kept (reason: why not); landmark_error_px_before/after:
    mean pixel distance to the detected landmarks (fit.py's measure) of the landmark fit and
    of the refinement; photometric_rms_before/after: RMS linear-RGB residual over the visible
    vertices, after light and albedo alone on the landmark fit / after the full refinement;
    visible_vertices_before/after; sh: (9, 3) radiance SH coefficients L_lm (camera frame,
    module notes; unused bands 0); pose_change_deg: rotation between the two fits; seconds;
    loss: the energy every 10 iterations of the joint stage."""

    fit: FitResult
    refined: FitResult
    kept: bool
    reason: str
    landmark_error_px_before: float
    landmark_error_px_after: float
    photometric_rms_before: float
    photometric_rms_after: float
    visible_vertices_before: int
    visible_vertices_after: int
    sh: np.ndarray
    pose_change_deg: float
    seconds: float
    loss: list[float] = field(default_factory=list)
    config: RefineConfig = field(default_factory=RefineConfig)

    def to_json(self) -> dict:
        """Every field but the two fits as plain JSON types."""
        skip = ("fit", "refined", "sh", "config")
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name not in skip}
        out["loss"] = [float(v) for v in self.loss]
        out["sh"] = np.asarray(self.sh, np.float64).tolist()
        out["config"] = {k: v if not isinstance(v, float) or math.isfinite(v) else str(v)
                         for k, v in asdict(self.config).items()}  # fmt: skip
        return out


# ----------------------------------------------------------------------------- geometry


@dataclass
class _Surface:
    """The face region's vertices and the arrays the energy needs, as torch tensors."""

    used: np.ndarray  # (N,) model vertex indices (the order of texels.face_submesh)
    uv: np.ndarray  # (N, 2), for the ray-cast mesh
    triangles: object  # (F, 3) into used
    mean: object  # (N, 3)
    basis: object  # (3 N, K + E): metres per identity standard deviation, per expression unit
    lm_mean: object  # (68, 3)
    lm_basis: object
    edges: object  # (M, 2) into used
    mirror: object  # (P, 2) pairs into used


def _surface(model: FaceModel, landmark_vertices: np.ndarray) -> _Surface:
    import torch

    used = np.unique(model.faces[model.face_mask])
    remap = np.full(model.n_vertices, -1, np.int64)
    remap[used] = np.arange(len(used))
    tri = remap[model.faces[model.face_mask]]
    std = np.asarray(model.identity_std, np.float64)
    basis = np.asarray(model.identity_basis, np.float64) * std[:, None, None]  # (K, V, 3)
    expr = np.asarray(model.expression_basis, np.float64)
    mean = np.asarray(model.mean_vertices, np.float64)

    def part(idx):
        both = np.concatenate([basis[:, idx], expr[:, idx]]).reshape(len(basis) + len(expr), -1)
        return torch.from_numpy(mean[idx]), torch.from_numpy(np.ascontiguousarray(both.T))

    edges = np.unique(np.sort(np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]]),
                              axis=1), axis=0)  # fmt: skip
    if model.mirror_vertex is not None:
        m = remap[np.asarray(model.mirror_vertex)[used]]
        pairs = np.stack([np.arange(len(used)), m], 1)[m >= 0]
    else:
        pairs = np.zeros((0, 2), np.int64)
    return _Surface(used, np.asarray(model.uv)[used], torch.from_numpy(tri), *part(used),
                    *part(np.asarray(landmark_vertices, np.int64)), torch.from_numpy(edges),
                    torch.from_numpy(pairs))  # fmt: skip


def _rotation(w):
    """Rodrigues' formula, R = I + sin(t)/t [w]x + (1 - cos(t))/t^2 [w]x^2, t = ||w||."""
    import torch

    theta2 = (w * w).sum() + 1e-24
    theta = torch.sqrt(theta2)
    zero = torch.zeros((), dtype=w.dtype)
    k = torch.stack([torch.stack([zero, -w[2], w[1]]), torch.stack([w[2], zero, -w[0]]),
                     torch.stack([-w[1], w[0], zero])])  # fmt: skip
    eye = torch.eye(3, dtype=w.dtype)
    return eye + torch.sin(theta) / theta * k + (1.0 - torch.cos(theta)) / theta2 * (k @ k)


def _vertex_normals(x, triangles):
    """Area-weighted unit vertex normals (N, 3) of positions x (N, 3) (counter-clockwise
    triangles seen from outside)."""
    import torch

    a, b, c = x[triangles[:, 0]], x[triangles[:, 1]], x[triangles[:, 2]]
    face = torch.linalg.cross(b - a, c - a)
    n = torch.zeros_like(x)
    for k in range(3):
        n = n.index_add(0, triangles[:, k], face)
    return n / torch.linalg.norm(n, dim=1, keepdim=True).clamp_min(1e-12)


class _Adam:
    """Adam (Kingma and Ba, ICLR 2015, Algorithm 1) over groups of (tensors, step size); torch's
    optimiser would import torch's compiler on first use (seconds)."""

    def __init__(self, groups, betas=(0.9, 0.999), eps=1e-8) -> None:
        import torch

        self.groups = [(list(params), lr) for params, lr in groups]
        self.b1, self.b2, self.eps, self.step_count = betas[0], betas[1], eps, 0
        self.m = {id(p): torch.zeros_like(p) for params, _ in self.groups for p in params}
        self.v = {id(p): torch.zeros_like(p) for params, _ in self.groups for p in params}

    def zero_grad(self) -> None:
        for params, _ in self.groups:
            for p in params:
                p.grad = None

    def step(self) -> None:
        import torch

        self.step_count += 1
        c1, c2 = 1.0 - self.b1**self.step_count, 1.0 - self.b2**self.step_count
        with torch.no_grad():
            for params, lr in self.groups:
                for p in params:
                    if p.grad is None:
                        continue
                    m, v = self.m[id(p)], self.v[id(p)]
                    m.mul_(self.b1).add_(p.grad, alpha=1.0 - self.b1)
                    v.mul_(self.b2).addcmul_(p.grad, p.grad, value=1.0 - self.b2)
                    p.sub_(lr * (m / c1) / (torch.sqrt(v / c2) + self.eps))


def _project(x_cam, K):
    return x_cam[:, :2] / x_cam[:, 2:3] * K.diagonal()[:2] + K[:2, 2]


class _AlbedoPriors:
    """The albedo's quadratic priors as sparse matrices, and the albedo that minimises the
    photometric term's quadratic (reweighted) form with them for a fixed light."""

    def __init__(self, surf: _Surface, cfg: RefineConfig) -> None:
        import scipy.sparse as sp

        n = len(surf.used)

        def laplacian(pairs: np.ndarray, weight: float):
            if not len(pairs):
                return sp.csr_matrix((n, n))
            i, j = pairs[:, 0], pairs[:, 1]
            d = sp.csr_matrix((np.ones(len(i)), (np.arange(len(i)), i)), shape=(len(i), n))
            d -= sp.csr_matrix((np.ones(len(j)), (np.arange(len(j)), j)), shape=(len(j), n))
            return weight / len(pairs) * (d.T @ d)

        self.prior = (laplacian(surf.edges.numpy(), cfg.albedo_smoothness)
                      + laplacian(surf.mirror.numpy(), cfg.albedo_symmetry)
                      + 1e-6 * sp.identity(n))  # fmt: skip
        self.n = n
        self.data_weight = cfg.photometric_weight / (2.0 * cfg.huber_delta**2)

    def solve(self, visible, shading, photo, weight, start: np.ndarray) -> np.ndarray:
        """(N, 3) albedo: visible (V,) indices, shading (V, 3) = E / pi, photo (V, 3), the
        reweighting (V, 3); conjugate gradients (Jacobi preconditioned) from ``start``."""
        import scipy.sparse as sp
        from scipy.sparse.linalg import cg

        k = self.data_weight / (3 * len(visible))
        out = np.empty((self.n, 3))
        for c in range(3):
            diag = np.zeros(self.n)
            diag[visible] = k * weight[:, c] * shading[:, c] ** 2
            rhs = np.full(self.n, 1e-6)
            rhs[visible] += k * weight[:, c] * shading[:, c] * photo[:, c]
            A = (self.prior + sp.diags(diag)).tocsr()
            jacobi = sp.diags(1.0 / A.diagonal())
            out[:, c], _ = cg(A, rhs, x0=start[:, c], rtol=1e-6, maxiter=500, M=jacobi)
        return np.maximum(out, 1e-3)


# ----------------------------------------------------------------------------- the photo


@dataclass
class _Crop:
    """The photo's crop the refinement samples: image (1, 3, h, w) linear RGB tensor, and the
    fitted camera's K moved to it (crop pixel = scale * (photo pixel - offset))."""

    image: object
    K: np.ndarray
    width: int
    height: int


def _crop(image: np.ndarray, landmarks: np.ndarray, K: np.ndarray, cfg: RefineConfig) -> _Crop:
    import torch
    from scipy.ndimage import gaussian_filter
    from skimage.transform import resize

    from uvmaps.conventions import srgb_to_linear

    h, w = image.shape[:2]
    lo, hi = landmarks.min(0), landmarks.max(0)
    grow = cfg.crop_margin * (hi - lo).max()
    x0, y0 = (max(0, int(np.floor(v - grow))) for v in lo)
    x1, y1 = min(w, int(np.ceil(hi[0] + grow))), min(h, int(np.ceil(hi[1] + grow)))
    patch = srgb_to_linear(np.clip(image[y0:y1, x0:x1], 0.0, 1.0))
    s = min(1.0, cfg.work_px / max(x1 - x0, y1 - y0))
    ow, oh = max(8, round((x1 - x0) * s)), max(8, round((y1 - y0) * s))
    patch = resize(patch, (oh, ow, 3), order=1, anti_aliasing=s < 1.0)
    if cfg.blur_px > 0:
        patch = gaussian_filter(patch, (cfg.blur_px, cfg.blur_px, 0))
    sx, sy = ow / (x1 - x0), oh / (y1 - y0)
    Kc = np.array([[K[0, 0] * sx, 0, (K[0, 2] - x0) * sx], [0, K[1, 1] * sy, (K[1, 2] - y0) * sy],
                   [0, 0, 1.0]])  # fmt: skip
    tensor = torch.from_numpy(np.ascontiguousarray(patch.transpose(2, 0, 1)[None]))
    return _Crop(tensor.to(torch.float64), Kc, ow, oh)


def _sample(crop: _Crop, pix):
    """The crop's colour (N, 3) at crop pixels (N, 2) (centres at +0.5), bilinear."""
    import torch

    grid = torch.stack([pix[:, 0] / crop.width * 2.0 - 1.0, pix[:, 1] / crop.height * 2.0 - 1.0],
                       -1)  # fmt: skip
    out = torch.nn.functional.grid_sample(crop.image, grid[None, None], mode="bilinear",
                                          padding_mode="border", align_corners=False)  # fmt: skip
    return out[0, :, 0].T


# ----------------------------------------------------------------------------- the energy


def _fit_light(basis, photo, albedo, weight, light, penalty, later_round: bool) -> None:
    """The light (K, 3), in place, by the reweighted least squares of each channel for the
    visible vertices' albedo (V, 3); in the first round, while no light is known, albedo 1
    (the weights are all 1 then)."""
    for c in range(3):
        scale = albedo[:, c] if later_round or light.any() else None
        light[:, c] = fit_sh_ridge(basis, photo[:, c], penalty, weight[:, c], scale)


class _Photometric:
    """The refinement's unknowns and energy on one photo (module notes): the rotation vector
    ``w`` (a left increment of the fit's R), the translation increment ``dt``, the identity
    ``alpha`` and expression ``beta`` (autograd), and the light and albedo (closed form)."""

    def __init__(self, model: FaceModel, fit: FitResult, image, lm_target, cfg: RefineConfig):
        import torch

        cam = fit.camera
        self.cfg = cfg
        self.crop = _crop(image, lm_target, np.asarray(cam.K, np.float64), cfg)
        self.surf = surf = _surface(model, fit.landmark_vertices)
        self.dtype = dtype = torch.float64
        self.K_photo = torch.from_numpy(np.asarray(cam.K, np.float64))
        self.K_crop = torch.from_numpy(self.crop.K)
        self.R0 = torch.from_numpy(np.asarray(cam.R, np.float64))
        self.t0 = torch.from_numpy(np.asarray(cam.t, np.float64))
        self.iod = float(np.linalg.norm(lm_target[EYE_CORNERS[0]] - lm_target[EYE_CORNERS[1]]))
        self.sigma = fit.config.landmark_sigma * max(self.iod, 1.0)
        lm_w = np.ones(68)
        lm_w[JAW] = fit.config.contour_weight
        self.lm_w = torch.from_numpy(lm_w)
        self.lm_t = torch.from_numpy(lm_target)
        self.id_prior = fit.config.identity_prior if cfg.identity_prior is None \
            else cfg.identity_prior  # fmt: skip
        self.ex_prior = fit.config.expression_prior if cfg.expression_prior is None \
            else cfg.expression_prior  # fmt: skip
        self.bounded = model.expression_kind == "blendshape"
        self.n_sh = n_sh = (cfg.sh_order + 1) ** 2
        self.w = torch.zeros(3, dtype=dtype, requires_grad=True)
        self.dt = torch.zeros(3, dtype=dtype, requires_grad=True)
        self.alpha = torch.tensor(fit.identity, dtype=dtype, requires_grad=True)
        self.beta = torch.tensor(fit.expression, dtype=dtype, requires_grad=True)
        self.raw_albedo = torch.ones((len(surf.used), 3), dtype=dtype)
        self.light_free = torch.zeros((n_sh, 3), dtype=dtype)
        self.priors = _AlbedoPriors(surf, cfg)
        self.band = torch.tensor(lambertian_weights(n_sh), dtype=dtype)

    def geometry(self):
        """R, t, the face vertices x (model frame), x_cam and the unit normals (camera frame)."""
        import torch

        R = _rotation(self.w) @ self.R0
        t = self.t0 + self.dt
        x = self.surf.mean + (self.surf.basis @ torch.cat([self.alpha, self.beta])).view(-1, 3)
        x_cam = x @ R.T + t
        return R, t, x, x_cam, _vertex_normals(x_cam, self.surf.triangles)

    def visibility(self):
        """Indices of the vertices the photo observes (module notes), without gradient."""
        import torch

        from datagen.mesh import MeshData
        from relightify.reconstruct.unwrap import visible_points
        from relightify.reconstruct.views import geometry_buffers

        cfg, crop = self.cfg, self.crop
        with torch.no_grad():
            R, t, x, _, normals = self.geometry()
            x_np = x.numpy()
            camera = Camera(crop.K, R.numpy(), t.numpy(), crop.width, crop.height)
            mesh = MeshData(x_np, self.surf.triangles.numpy(), self.surf.uv)
            buffers = geometry_buffers(mesh, camera)
            n_world = normals.numpy() @ R.numpy()  # camera -> model frame
            seen = visible_points(buffers, camera, x_np, n_world, cfg.min_cos, cfg.depth_tolerance)
        return torch.from_numpy(np.flatnonzero(seen))

    def albedo(self):
        return self.raw_albedo / self.raw_albedo.mean(0)

    def light_full(self):
        """The light's 9 x 3 coefficients (the bands above ``sh_order`` 0)."""
        import torch

        if self.n_sh == 9:
            return self.light_free
        return torch.cat([self.light_free, torch.zeros((9 - self.n_sh, 3), dtype=self.dtype)])

    def terms(self, visible):
        """The energy of the module notes and the RMS photometric residual."""
        import torch

        cfg, surf, alpha, beta = self.cfg, self.surf, self.alpha, self.beta
        R, t, _, x_cam, normals = self.geometry()
        photo = _sample(self.crop, _project(x_cam[visible], self.K_crop))
        colour = self.albedo()[visible] * sh_radiance_torch(normals[visible], self.light_full())
        residual = photo - colour
        photometric = (
            torch.nn.functional.huber_loss(
                residual, torch.zeros_like(residual), delta=cfg.huber_delta, reduction="mean"
            )
            / cfg.huber_delta**2
        )
        lm_x = surf.lm_mean + (surf.lm_basis @ torch.cat([alpha, beta])).view(-1, 3)
        lm_px = _project(lm_x @ R.T + t, self.K_photo)
        landmark = (self.lm_w * ((lm_px - self.lm_t) ** 2).sum(1)).sum() / self.sigma**2
        prior = self.id_prior * (alpha**2).sum() + self.ex_prior * (beta**2).sum()
        a = self.albedo()
        smooth = ((a[surf.edges[:, 0]] - a[surf.edges[:, 1]]) ** 2).sum(1).mean()
        sym = ((a[surf.mirror[:, 0]] - a[surf.mirror[:, 1]]) ** 2).sum(1).mean() if len(
            surf.mirror) else torch.zeros((), dtype=self.dtype)  # fmt: skip
        energy = (cfg.photometric_weight * photometric + cfg.landmark_weight * landmark + prior
                  + cfg.albedo_smoothness * smooth + cfg.albedo_symmetry * sym)  # fmt: skip
        rms = torch.sqrt((residual.detach() ** 2).mean())
        return energy, float(rms)

    def solve_light_albedo(self, visible) -> None:
        """Alternate the light (weighted least squares) and the albedo (a sparse linear solve
        with its priors) for the current geometry, Huber by reweighting (module notes)."""
        import torch

        cfg, n_sh = self.cfg, self.n_sh
        with torch.no_grad():
            _, _, _, x_cam, normals = self.geometry()
            photo = _sample(self.crop, _project(x_cam[visible], self.K_crop)).numpy()
            basis = (sh_basis_torch(normals[visible])[:, :n_sh] * self.band).numpy()
            a = self.albedo().numpy().copy()
            light = self.light_free.numpy().copy()
            weight = np.ones_like(photo)
            for round_ in range(cfg.light_rounds):
                av = a[visible.numpy()]
                _fit_light(basis, photo, av, weight, light, 1e-9 * np.eye(n_sh), round_ > 0)
                shading = basis @ light
                a = self.priors.solve(visible.numpy(), shading, photo, weight, a)
                residual = a[visible.numpy()] * shading - photo
                weight = np.minimum(1.0, cfg.huber_delta / np.maximum(np.abs(residual), 1e-12))
            scale = a.mean(0)
            self.raw_albedo.copy_(torch.from_numpy(a / scale).clamp_min(1e-3))
            self.light_free.copy_(torch.from_numpy(light * scale))

    def adam_stage(self, visible) -> list[float]:
        """Step (2) of the module notes: ``iterations`` Adam steps on pose and shape, the
        light and albedo re-solved every ``appearance_every``; the energy every 10 steps."""
        import torch

        cfg = self.cfg
        adam = _Adam([([self.w, self.dt], cfg.pose_lr), ([self.alpha, self.beta], cfg.shape_lr)])
        losses: list[float] = []
        for it in range(cfg.iterations):
            if it and it % cfg.visibility_every == 0:
                visible = self.visibility()
            if it and it % cfg.appearance_every == 0:
                self.solve_light_albedo(visible)
            adam.zero_grad()
            energy, _ = self.terms(visible)
            energy.backward()
            adam.step()
            if self.bounded:
                with torch.no_grad():
                    self.beta.clamp_(0.0, 1.0)
            if it % 10 == 0:
                losses.append(float(energy.detach()))
        return losses


# ----------------------------------------------------------------------------- public


def _landmark_target(fit: FitResult, image: np.ndarray, landmarks) -> np.ndarray:
    """The (68, 2) landmarks the refinement keeps the fit to; refuses an image that is not
    the one the fit's camera sees."""
    cam = fit.camera
    if image.ndim != 3 or image.shape[2] != 3 or image.shape[:2] != (cam.height, cam.width):
        raise RefineError(f"image must be ({cam.height}, {cam.width}, 3) as the fit's camera, "
                          f"got {image.shape}")  # fmt: skip
    lm_target = np.asarray(fit.detected_landmarks if landmarks is None else landmarks, np.float64)
    if lm_target.shape != (68, 2):
        raise RefineError(f"landmarks must be (68, 2) pixels, got {lm_target.shape}")
    return lm_target


def _refinement(model: FaceModel, fit: FitResult, problem: _Photometric, R, t, lm_target,
                cfg: RefineConfig, t_start: float, **stats) -> Refinement:  # fmt: skip
    """Step (3) of the module notes: the refined fit with its landmark error as fit.py reports
    it, against the landmark fit's, and the rejection rule; ``stats``: the photometric RMS,
    visible vertex counts and losses of steps (1) and (2)."""
    cam = fit.camera
    R_np, t_np = R.numpy().copy(), t.numpy().copy()
    refined_camera = Camera(np.asarray(cam.K, np.float64), R_np, t_np, cam.width, cam.height)
    identity = problem.alpha.detach().numpy().copy()
    expression = problem.beta.detach().numpy().copy()
    fitted = refined_camera.project(
        model.vertices(identity, expression)[fit.landmark_vertices].astype(np.float64)
    )
    errors = np.linalg.norm(fitted - lm_target, axis=1)
    before = float(np.linalg.norm(fit.fitted_landmarks - lm_target, axis=1).mean())
    after = float(errors.mean())
    change = np.clip((np.trace(R_np @ np.asarray(cam.R, np.float64).T) - 1.0) / 2.0, -1.0, 1.0)
    kept = after <= before + cfg.reject_tolerance_px
    reason = "" if kept else (f"landmark error rose from {before:.3f} to {after:.3f} px "
                              f"(tolerance {cfg.reject_tolerance_px} px)")  # fmt: skip
    seconds = time.perf_counter() - t_start
    stage = {"stage": "refine", "landmark_error_px": after, "seconds": seconds, "kept": kept}
    yaw, pitch, roll = head_angles(R_np)
    refined = replace(fit, identity=identity, expression=expression, camera=refined_camera,
                      yaw=yaw, pitch=pitch, roll=roll, fitted_landmarks=fitted,
                      landmark_error_px=after, landmark_error_iod=after / max(problem.iod, 1e-9),
                      stages=[*fit.stages, stage])  # fmt: skip
    return Refinement(
        fit=refined if kept else replace(fit, stages=[*fit.stages, stage]),
        refined=refined,
        kept=kept,
        reason=reason,
        landmark_error_px_before=before,
        landmark_error_px_after=after,
        photometric_rms_before=stats["rms_before"],
        photometric_rms_after=stats["rms_after"],
        visible_vertices_before=stats["visible_before"],
        visible_vertices_after=stats["visible_after"],
        sh=problem.light_full().detach().numpy().copy(),
        pose_change_deg=float(np.degrees(np.arccos(change))),
        seconds=seconds,
        loss=stats["losses"],
        config=cfg,
    )


def refine_fit(
    model: FaceModel,
    fit: FitResult,
    image: np.ndarray,
    landmarks: np.ndarray | None = None,
    cfg: RefineConfig = RefineConfig(),
) -> Refinement:
    """Refine ``fit`` (of ``model``) on ``image`` (H, W, 3) float sRGB in [0, 1], the photo the
    fit's camera sees (its pixels, not a downscaled copy), with the 68 detected ``landmarks``
    (68, 2) pixels (default: ``fit.detected_landmarks``): module notes. Raises
    :class:`RefineError` for a bad config or an image that does not match the camera."""
    import torch

    cfg.check()
    t_start = time.perf_counter()
    image = np.asarray(image, np.float64)
    lm_target = _landmark_target(fit, image, landmarks)
    problem = _Photometric(model, fit, image, lm_target, cfg)

    # (1) light and albedo alone on the landmark fit, in closed form.
    visible = problem.visibility()
    if len(visible) < 3 * problem.n_sh:
        raise RefineError(f"only {len(visible)} vertices of the face are visible in the photo")
    problem.solve_light_albedo(visible)
    visible_before = len(visible)
    with torch.no_grad():
        _, rms_before = problem.terms(visible)

    # (2) pose and shape by Adam, light and albedo re-solved every appearance_every steps.
    losses = problem.adam_stage(visible)
    visible = problem.visibility()
    problem.solve_light_albedo(visible)
    with torch.no_grad():
        _, rms_after = problem.terms(visible)
        R, t, *_ = problem.geometry()

    # (3) the landmark error as fit.py reports it, and the rejection rule.
    return _refinement(model, fit, problem, R, t, lm_target, cfg, t_start, rms_before=rms_before,
                       rms_after=rms_after, visible_before=visible_before,
                       visible_after=len(visible), losses=losses)  # fmt: skip
