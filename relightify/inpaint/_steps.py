"""The steps the samplers share, one copy of each (private to ``relightify.inpaint``).

Code name -> paper symbol (Relightify Eq. 9a-9f; DDPM: Ho et al. 2020; DDIM: Song et al. 2021):

    z, z_t          z_t, the latent at level t (all 12 channels: T, Ad, As, N)
    t, s            the current level and the next, less noisy one (s < t); s = -1 is clean
    a_t, a_s        alpha_bar_t, alpha_bar_s
    eps, z0_hat     eps_theta(z_t, t) and hat z_0 (Eq. 9c; DDPM Eq. 15)
    known, M        z_{T_0} and the known mask m, spread over the observed channels
    z_unknown       z_{t-1}^unknown (Eq. 9a), the reverse step before the known part is pasted
    sq              L = ||(z_{T_0} - hat z_{T_0}) . m||^2 per sample (Eq. 9d)
    step_size       alpha of Eq. 9e-9f

Levels come as a descending list ``[t_{N-1}, ..., t_0, -1]``: all T levels, or a strided
subset for fewer steps. A step between non-adjacent levels uses the betas of the strided chain,
``1 - a_t / a_s`` (Nichol and Dhariwal 2021, Sec. 4), so that one function serves both.

The loops are here too, so that a sampler module holds only its Params and the line that
builds its ``sample``: ``run_path`` walks the path of ``jump_schedule`` over the levels with a
``Step`` and reports each through ``report_step`` (``run_chain``: straight down, no jumps);
``run_prior`` (ddpm, ddim) and ``run_mcg`` (mcg, mcg_ddim, with or without resampling) build
that step from a ``Reverse`` (``ddpm_reverse``, ``ddim_reverse``); score_sde and RePaint (with
its jumps) step with ``replacement_step``. ``sampler`` writes the public signature once;
``prior_sampler``, ``replacement_sampler`` and ``mcg_sampler`` build a module's ``sample`` on it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from itertools import pairwise
from typing import Any, Literal, Protocol

import torch

from relightify.denoiser import Denoiser
from relightify.inpaint.constraint import Constraint
from relightify.schedule import NoiseSchedule, ddim_timesteps

Callback = Callable[[dict], None]
Norm = Literal["l2", "squared"]


def levels(schedule: NoiseSchedule, num_steps: int | None) -> list[int]:
    """The descending levels a sampler visits, ending with -1: all T when num_steps is None or
    T, else LDM's uniform DDIM sub-sequence (for T = 1000, N = 200: 996, 991, ..., 1, -1)."""
    T = schedule.num_steps
    grid = range(T) if num_steps in (None, T) else ddim_timesteps(T, num_steps)
    return [int(t) for t in reversed(grid)] + [-1]


def active(constraint: Constraint | None, z: torch.Tensor) -> Constraint | None:
    """The constraint if it observes anything (checked against z), else None."""
    if constraint is None or constraint.is_empty:
        return None
    constraint.check_against(z)
    return constraint


def require_unconditional(constraint: Constraint | None, name: str) -> None:
    if constraint is not None and not constraint.is_empty:
        raise ValueError(
            f"{name} samples the prior and takes no constraint; for inpainting use mcg, mcg_ddim,"
            " score_sde or repaint"
        )


def check_num_steps(num_steps: int | None) -> None:
    if num_steps is not None and num_steps < 1:
        raise ValueError(f"num_steps must be positive or None (all levels), got {num_steps}")


@dataclass(frozen=True)
class LevelParams:
    """Params of a sampler whose only setting is how many levels it visits (ddpm, score_sde:
    each module subclasses it as its own ``Params``)."""

    num_steps: int | None = None
    """Reverse steps; None: every level of the schedule (T); fewer: a strided chain."""

    def __post_init__(self) -> None:
        check_num_steps(self.num_steps)

    def model_calls(self, schedule: NoiseSchedule) -> int:
        return self.num_steps or schedule.num_steps


def check_gradient_params(step_size: float, norm: str, reflectance_step: float = 1.0) -> None:
    if norm not in ("l2", "squared"):
        raise ValueError(f"norm must be 'l2' or 'squared', got {norm!r}")
    if not step_size >= 0:
        raise ValueError(f"step_size must be >= 0, got {step_size}")
    if not reflectance_step >= 0:
        raise ValueError(f"reflectance_step must be >= 0, got {reflectance_step}")


def check_eta(eta: float) -> None:
    if not eta >= 0:
        raise ValueError(f"eta must be >= 0, got {eta}")


def check_jumps(jump_length: int, jump_n_sample: int) -> None:
    if jump_length < 1 or jump_n_sample < 1:
        raise ValueError(
            f"jump_length and jump_n_sample must be >= 1, got {jump_length}, {jump_n_sample}"
        )


def jump_schedule(num_steps: int, jump_length: int, jump_n_sample: int) -> list[int]:
    """The positions the chain visits, as indices into its N = num_steps levels: from N - 1
    (the noisiest) to -1 (clean), each move +1 (re-noise) or -1 (a model call).

    Resampling points sit every jump_length levels counted from the clean end (positions
    -1, jump_length - 1, ...), below the top block (a point needs jump_length levels above it
    that are not the start); arriving at one from above, the chain goes back up jump_length
    levels and down again, jump_n_sample - 1 times. N = 250, 10, 10 gives 2,410 down steps.
    """
    if num_steps < 1 or jump_length < 1 or jump_n_sample < 1:
        raise ValueError("num_steps, jump_length and jump_n_sample must all be >= 1")
    # remaining[p]: resamplings left at the point p levels above clean (position p - 1).
    remaining = {p: jump_n_sample - 1 for p in range(0, num_steps - jump_length, jump_length)}
    path, p = [num_steps - 1], num_steps
    while p > 0:
        p -= 1
        path.append(p - 1)
        if remaining.get(p, 0) > 0:
            remaining[p] -= 1
            path.extend(range(p, p + jump_length))  # up to position p + jump_length - 1
            p += jump_length
    return path


def down_steps(path: list[int]) -> int:
    """The model calls of a ``jump_schedule`` path: its moves down."""
    return sum(b < a for a, b in pairwise(path))


def _noise(z: torch.Tensor, generator: torch.Generator) -> torch.Tensor:
    return torch.randn(z.shape, generator=generator, dtype=z.dtype, device=z.device)


@dataclass(frozen=True)
class Prediction:
    """One model call: eps, z0_hat (B, ...); grad = dL/dz_t (B, ...) for MCG, else None;
    residual = ||(z_{T_0} - hat z_{T_0}) . m|| (B,) when constrained, else None."""

    eps: torch.Tensor
    z0_hat: torch.Tensor
    residual: torch.Tensor | None = None
    grad: torch.Tensor | None = None


def _squared_residual(constraint: Constraint, z0_hat: torch.Tensor) -> torch.Tensor:
    """Eq. 9d per sample: sum over the observed entries of (z_{T_0} - hat z_0)^2, (B,)."""
    r = (constraint.known - z0_hat) * constraint.known_mask
    return r.pow(2).flatten(1).sum(1)


def predict(
    denoiser: Denoiser, z_t: torch.Tensor, t: int, constraint: Constraint | None
) -> Prediction:
    """A model call without autograd (Eq. 9c); the residual is logged when constrained."""
    with torch.no_grad():
        eps, z0_hat = denoiser(z_t, t)
        residual = None if constraint is None else _squared_residual(constraint, z0_hat).sqrt()
    return Prediction(eps, z0_hat, residual)


def predict_with_gradient(
    denoiser: Denoiser, z_t: torch.Tensor, t: int, constraint: Constraint, norm: Norm
) -> Prediction:
    """Eq. 9c-9d and the manifold-constraint gradient dL/dz_t (Chung et al. 2022, "MCG", Sec. 3).

    ``norm="squared"`` differentiates L = ||r||^2 (Eq. 9d as printed); ``norm="l2"``
    differentiates ||r||, as the official MCG and DPS code do: the same direction with
    ``1 / (2 ||r||)`` folded into the step. Samples are independent, so the gradient of the
    batch sum gives every sample its own gradient. Only z_t is differentiated, so the
    backward pass skips the weights' gradients.
    """
    with torch.enable_grad():
        z = z_t.detach().requires_grad_(True)
        eps, z0_hat = denoiser(z, t)
        sq = _squared_residual(constraint, z0_hat)
        # The floor keeps d||r|| finite (and zero) where r = 0, e.g. a fully matched sample.
        loss = sq if norm == "squared" else sq.clamp_min(torch.finfo(sq.dtype).tiny).sqrt()
        (grad,) = torch.autograd.grad(loss.sum(), z)
    return Prediction(eps.detach(), z0_hat.detach(), sq.detach().sqrt(), grad)


def ddpm_step(
    schedule: NoiseSchedule,
    z_t: torch.Tensor,
    t: int,
    s: int,
    eps: torch.Tensor,
    generator: torch.Generator,
) -> torch.Tensor:
    """Ancestral reverse step z_t -> z_s ~ N(mu_theta, sigma^2 I) (Eq. 9a).

    mu_theta = (z_t - beta / sqrt(1 - a_t) eps) / sqrt(alpha) (DDPM Eq. 11, Relightify Eq. 5)
    with alpha = a_t / a_s, beta = 1 - alpha; sigma^2 = beta (1 - a_s) / (1 - a_t), the
    posterior variance (DDPM Eq. 7; LDM's "fixed small" choice), zero on the last step.
    """
    a_t, a_s = schedule.alpha_bar(t, z_t), schedule.alpha_bar(s, z_t)
    alpha = a_t / a_s
    beta = 1.0 - alpha
    mean = (z_t - beta / (1.0 - a_t).sqrt() * eps) / alpha.sqrt()
    if s < 0:
        return mean
    var = beta * (1.0 - a_s) / (1.0 - a_t)
    return mean + var.sqrt() * _noise(z_t, generator)


def ddim_step(
    schedule: NoiseSchedule,
    z_t: torch.Tensor,
    t: int,
    s: int,
    eps: torch.Tensor,
    z0_hat: torch.Tensor,
    eta: float,
    generator: torch.Generator,
) -> torch.Tensor:
    """DDIM step z_t -> z_s (DDIM Eq. 12): sqrt(a_s) z0_hat + sqrt(1 - a_s - sigma^2) eps
    + sigma noise, with sigma = eta sqrt((1 - a_s) / (1 - a_t)) sqrt(1 - a_t / a_s) (Eq. 16).
    eta = 0 is deterministic; eta = 1 is the ancestral step in another form."""
    a_t, a_s = schedule.alpha_bar(t, z_t), schedule.alpha_bar(s, z_t)
    sigma = eta * ((1.0 - a_s) / (1.0 - a_t) * (1.0 - a_t / a_s)).sqrt()
    z_s = a_s.sqrt() * z0_hat + (1.0 - a_s - sigma**2).clamp_min(0.0).sqrt() * eps
    if eta == 0 or s < 0:
        return z_s
    return z_s + sigma * _noise(z_t, generator)


def paste_known(
    schedule: NoiseSchedule,
    z: torch.Tensor,
    s: int,
    constraint: Constraint | None,
    generator: torch.Generator,
) -> torch.Tensor:
    """Eq. 9b and the first term of Eq. 9e: M . z^known_s + (1 - M) . z, with the known
    latent forward-diffused to level s, z^known_s ~ N(sqrt(a_s) z_{T_0}, (1 - a_s) I)."""
    if constraint is None:
        return z
    known = constraint.known.expand_as(z)
    known_s = known if s < 0 else schedule.q_sample(known, s, _noise(z, generator))
    m = constraint.known_mask
    return m * known_s + (1.0 - m) * z


def renoise(
    schedule: NoiseSchedule, z_s: torch.Tensor, s: int, t: int, generator: torch.Generator
) -> torch.Tensor:
    """Forward jump z_s -> z_t (t > s): q(z_t | z_s) = N(sqrt(a_t / a_s) z_s, (1 - a_t / a_s) I),
    the composition of DDPM Eq. 2 steps (RePaint, Algorithm 1 line 10)."""
    ratio = schedule.alpha_bar(t, z_s) / schedule.alpha_bar(s, z_s)
    return ratio.sqrt() * z_s + (1.0 - ratio).sqrt() * _noise(z_s, generator)


def replacement_step(
    schedule: NoiseSchedule,
    denoiser: Denoiser,
    z_t: torch.Tensor,
    t: int,
    s: int,
    constraint: Constraint | None,
    generator: torch.Generator,
) -> tuple[torch.Tensor, Prediction, dict]:
    """Score-SDE-style step (Eq. 9 without the gradient term): ancestral reverse step of all
    channels (Eq. 9a), then the known part pasted at level s (Eq. 9b, 9e), and the figures to
    report (the residual, None without a constraint). Without a constraint this is the plain
    DDPM step."""
    pred = predict(denoiser, z_t, t, constraint)
    z_unknown = ddpm_step(schedule, z_t, t, s, pred.eps, generator)
    z_s = paste_known(schedule, z_unknown, s, constraint, generator)
    return z_s, pred, {"residual": pred.residual}


Reverse = Callable[[torch.Tensor, int, int, Prediction], torch.Tensor]
"""(z_t, t, s, prediction) -> z_s^unknown: the reverse step a sampler is built on."""


def mcg_step(
    schedule: NoiseSchedule,
    denoiser: Denoiser,
    reverse: Reverse,
    z_t: torch.Tensor,
    t: int,
    s: int,
    constraint: Constraint,
    step_size: float,
    norm: Norm,
    generator: torch.Generator,
    grad_scale: torch.Tensor | None = None,
) -> tuple[torch.Tensor, Prediction, dict]:
    """One MCG step z_t -> z_s, Eq. 9a-9f, and the figures to report (residual and effective
    alpha). The last line is Eq. 9e and 9f at once: (1 - M) covers the unknown texture and
    every unobserved channel (the reflectance maps). ``grad_scale`` (``channel_step``), when
    given, multiplies the step per channel (None: Eq. 9f as written)."""
    pred = predict_with_gradient(denoiser, z_t, t, constraint, norm)  # Eq. 9c, 9d
    z_unknown = reverse(z_t, t, s, pred)  # Eq. 9a
    grad = pred.grad if grad_scale is None else pred.grad * grad_scale
    z_s = paste_known(schedule, z_unknown - step_size * grad, s, constraint, generator)
    info = {"residual": pred.residual, "step_size": effective_step(pred, step_size, norm)}
    return z_s, pred, info


def channel_step(constraint: Constraint, z: torch.Tensor, reflectance_step: float) -> torch.Tensor:
    """(B|1, C, 1, ...) multiplier of the MCG step: 1 on a channel the constraint observes
    anywhere (per sample), ``reflectance_step`` on one it observes nowhere (1 is the paper's;
    0 leaves those channels to the reverse step alone, as Score-SDE and RePaint do)."""
    m = constraint.known_mask
    observed = m.reshape(m.shape[0], m.shape[1], -1).amax(-1) > 0
    scale = torch.where(observed, 1.0, reflectance_step).to(z.dtype)
    return scale.reshape(*scale.shape, *([1] * (z.ndim - 2)))


def effective_step(pred: Prediction, step_size: float, norm: Norm) -> torch.Tensor:
    """The alpha of Eq. 9e that the step amounts to for the squared loss, (B,): step_size for
    norm="squared", step_size / (2 ||r||) for norm="l2"."""
    if norm == "squared":
        return torch.full_like(pred.residual, step_size)
    return step_size / (2.0 * pred.residual.clamp_min(torch.finfo(pred.residual.dtype).tiny))


Step = Callable[[torch.Tensor, int, int], tuple[torch.Tensor, Prediction, dict]]
"""(z_t, t, s) -> (z_s, the prediction at z_t, the step's own figures to report)."""


def report_step(
    callback: Callback | None,
    step: int,
    num_steps: int,
    t: int,
    t_next: int,
    z: torch.Tensor,
    pred: Prediction,
    info: dict,
) -> None:
    """Hand one step's figures to the callback (the samplers never print or write):
    {step, num_steps, t, t_next, z, z0_hat} and then the step's own (``info``)."""
    if callback is not None:
        figures = dict(step=step, num_steps=num_steps, t=t, t_next=t_next, z=z, z0_hat=pred.z0_hat)
        callback(figures | info)


def run_chain(
    schedule: NoiseSchedule,
    num_steps: int | None,
    z_T: torch.Tensor,
    step: Step,
    callback: Callback | None,
) -> torch.Tensor:
    """The loop of a sampler that walks straight down: z_T through ``levels(schedule,
    num_steps)``, one ``step`` from each level to the next, each reported (``run_path``
    without jumps)."""
    return run_path(schedule, num_steps, z_T, step, callback, None)


def run_path(
    schedule: NoiseSchedule,
    num_steps: int | None,
    z_T: torch.Tensor,
    step: Step,
    callback: Callback | None,
    generator: torch.Generator | None,
    jumps: tuple[int, int] = (1, 1),
) -> torch.Tensor:
    """The loop of every sampler: the path of ``jump_schedule(N, *jumps)`` over the N levels
    of ``levels(schedule, num_steps)``, a ``step`` (reported) on every move down and, with
    RePaint's resampling (jump_n_sample > 1), ``renoise`` with ``generator`` (not reported) on
    every move up. jumps (jump_length, 1) is the plain descent, ``run_chain``."""
    ascending = levels(schedule, num_steps)[-2::-1]  # position k -> level; -1 -> clean
    path = jump_schedule(len(ascending), *jumps)
    total, i, z = down_steps(path), 0, z_T
    for a, b in pairwise(path):
        t, s = (ascending[a] if a >= 0 else -1), (ascending[b] if b >= 0 else -1)
        if b > a:
            z = renoise(schedule, z, t, s, generator)
            continue
        z, pred, info = step(z, t, s)
        report_step(callback, i, total, t, s, z, pred, info)
        i += 1
    return z


def run_prior(
    schedule: NoiseSchedule,
    denoiser: Denoiser,
    reverse: Reverse,
    z_T: torch.Tensor,
    num_steps: int | None,
    callback: Callback | None,
) -> torch.Tensor:
    """Unconditional sampling: at every level a model call (no autograd), then ``reverse``."""

    def step(z_t: torch.Tensor, t: int, s: int) -> tuple[torch.Tensor, Prediction, dict]:
        pred = predict(denoiser, z_t, t, None)
        return reverse(z_t, t, s, pred), pred, {}

    return run_chain(schedule, num_steps, z_T, step, callback)


class GradientParams(Protocol):
    """What ``run_mcg`` reads of an MCG sampler's Params."""

    @property
    def num_steps(self) -> int | None: ...
    @property
    def step_size(self) -> float: ...
    @property
    def norm(self) -> Norm: ...
    @property
    def reflectance_step(self) -> float: ...


def run_mcg(
    schedule: NoiseSchedule,
    denoiser: Denoiser,
    reverse: Reverse,
    z_T: torch.Tensor,
    constraint: Constraint | None,
    params: GradientParams,
    generator: torch.Generator,
    callback: Callback | None,
    jumps: tuple[int, int] = (1, 1),
) -> torch.Tensor:
    """MCG (Eq. 9) built on ``reverse``: ``mcg_step`` at every level, reported with the
    residual and the effective alpha; with ``jumps`` (jump_length, jump_n_sample > 1),
    RePaint's resampling on the same levels (``run_path``). Without a constraint (None or
    empty): ``run_prior``, no gradient and no resampling."""
    constraint = active(constraint, z_T)
    if constraint is None:
        return run_prior(schedule, denoiser, reverse, z_T, params.num_steps, callback)
    alpha, norm, rho = params.step_size, params.norm, params.reflectance_step
    scale = None if rho == 1.0 else channel_step(constraint, z_T, rho)  # fixed over the run

    def step(z_t: torch.Tensor, t: int, s: int) -> tuple[torch.Tensor, Prediction, dict]:
        return mcg_step(schedule, denoiser, reverse, z_t, t, s, constraint, alpha, norm,
                        generator, scale)  # fmt: skip

    return run_path(schedule, params.num_steps, z_T, step, callback, generator, jumps)


Sampler = Callable[..., torch.Tensor]
"""A sampler module's public ``sample(denoiser, z_T, schedule, constraint, params=None, *,
generator, callback=None) -> z0`` (built by ``sampler``)."""
Run = Callable[..., torch.Tensor]
"""(denoiser, z_T, schedule, constraint, params, generator, callback) -> z0: a sampler's body,
params filled in."""
ReverseFor = Callable[[NoiseSchedule, Any, torch.Generator], Reverse]
"""(schedule, params, generator) -> the ``Reverse`` step of one run."""


def sampler(params_type: type, run: Run, doc: str) -> Sampler:
    """The public ``sample`` of a sampler module, in the one signature all of them share, so
    that a caller runs any of them alike: params None means ``params_type()``; ``run`` gets
    the arguments and returns z0; ``doc`` is the docstring."""

    def sample(
        denoiser: Denoiser,
        z_T: torch.Tensor,
        schedule: NoiseSchedule,
        constraint: Constraint | None,
        params: Any = None,
        *,
        generator: torch.Generator,
        callback: Callback | None = None,
    ) -> torch.Tensor:
        params = params or params_type()
        return run(denoiser, z_T, schedule, constraint, params, generator, callback)

    sample.__doc__ = doc
    return sample


def ddpm_reverse(schedule: NoiseSchedule, params: Any, generator: torch.Generator) -> Reverse:
    """``ddpm_step`` as the reverse step of one run (params are not read)."""
    return lambda z_t, t, s, pred: ddpm_step(schedule, z_t, t, s, pred.eps, generator)


def ddim_reverse(schedule: NoiseSchedule, params: Any, generator: torch.Generator) -> Reverse:
    """``ddim_step`` with ``params.eta`` as the reverse step of one run."""

    def reverse(z_t: torch.Tensor, t: int, s: int, pred: Prediction) -> torch.Tensor:
        return ddim_step(schedule, z_t, t, s, pred.eps, pred.z0_hat, params.eta, generator)

    return reverse


def _jumps(params: Any, resampling: bool) -> tuple[int, int]:
    """RePaint's (jump_length, jump_n_sample) of params when the sampler resamples, else the
    plain descent."""
    return (params.jump_length, params.jump_n_sample) if resampling else (1, 1)


def prior_sampler(name: str, params_type: type, reverse: ReverseFor) -> Sampler:
    """ddpm, ddim: ``run_prior`` on the steps of ``reverse``; a constraint that observes
    anything is refused (``require_unconditional``, naming the sampler ``name``)."""

    def run(denoiser, z_T, schedule, constraint, params, generator, callback):
        require_unconditional(constraint, name)
        step = reverse(schedule, params, generator)
        return run_prior(schedule, denoiser, step, z_T, params.num_steps, callback)

    doc = """z_T (B, ...) start noise -> z0 (B, ...), a sample of the prior. constraint must be
    None or empty. callback gets {step, num_steps, t, t_next, z, z0_hat} after each step."""
    return sampler(params_type, run, doc)


def replacement_sampler(params_type: type, resampling: bool = False) -> Sampler:
    """score_sde, and repaint with ``resampling`` (params.jump_length, params.jump_n_sample):
    ``replacement_step`` on every move down of ``run_path``."""

    def run(denoiser, z_T, schedule, constraint, params, generator, callback):
        constraint = active(constraint, z_T)

        def step(z_t: torch.Tensor, t: int, s: int) -> tuple[torch.Tensor, Prediction, dict]:
            return replacement_step(schedule, denoiser, z_t, t, s, constraint, generator)

        jumps = _jumps(params, resampling)
        return run_path(schedule, params.num_steps, z_T, step, callback, generator, jumps)

    doc = """z_T (B, C, ...) start noise -> z0 (B, C, ...) with the observed entries equal to
    constraint.known. callback gets {step, num_steps, t, t_next, z, z0_hat, residual (B,)}
    after each down step (model call); up steps (resampling) are not reported."""
    return sampler(params_type, run, doc)


def mcg_sampler(params_type: type, reverse: ReverseFor, resampling: bool = False) -> Sampler:
    """mcg, mcg_ddim: ``run_mcg`` on the steps of ``reverse``, with RePaint's resampling when
    ``resampling`` (params.jump_length, params.jump_n_sample)."""

    def run(denoiser, z_T, schedule, constraint, params, generator, callback):
        step = reverse(schedule, params, generator)
        jumps = _jumps(params, resampling)
        return run_mcg(
            schedule, denoiser, step, z_T, constraint, params, generator, callback, jumps
        )

    doc = """z_T (B, C, ...) start noise -> z0 (B, C, ...) with the observed entries equal to
    constraint.known. callback gets {step, num_steps, t, t_next, z, z0_hat, residual (B,),
    step_size (B,): the effective alpha for the squared loss} after each down step. Without a
    constraint this is the prior sampler on the same reverse step (ddpm or ddim)."""
    return sampler(params_type, run, doc)
