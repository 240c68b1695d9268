"""How far each sampler is from exact, on a prior where the exact answer is known.

Data x ~ N(mu, Sigma) in 6 dimensions (correlations up to 0.84), the optimal noise predictor
in closed form, the linear schedule with T = 1000 (relightify.inpaint.gaussian_oracle); the
first 3 dims are known (one draw from the prior) and the other 3 are inpainted. For every
sampler setting: KL(law || exact) in nats, where the law is the sampler's exact output
distribution propagated by moments (every step is affine; not for MCG with the non-squared
norm), and KL(fitted || exact) of a Gaussian fitted to ``--samples`` samples (its sampling
bias is about 9 / (2 N): 5e-5 at N = 100,000). Prior samplers (ddpm, ddim) are compared with
N(mu, Sigma) over all 6 dims instead. Also: the best constant MCG alpha (squared norm) per N.

    python benchmarks/bench_gaussian_kl.py                   # about 25 min on this shared CPU
    python benchmarks/bench_gaussian_kl.py --samples 20000   # about 5 min
    python benchmarks/bench_gaussian_kl.py --with jump_n_sample   # MCG+DDIM resampled only
"""

from __future__ import annotations

import argparse

import numpy as np
import torch
from scipy.optimize import minimize_scalar

from relightify.denoiser import EpsDenoiser
from relightify.inpaint import Constraint, algorithm
from relightify.inpaint.gaussian_oracle import (
    GaussianEps,
    SamplerLaw,
    conditional,
    fit,
    kl_divergence,
)
from relightify.schedule import linear_schedule

D, K = 6, 3

SETTINGS = [
    ("ddpm", {}),
    ("ddpm", {"num_steps": 200}),
    ("ddim", {"num_steps": 200}),
    ("score_sde", {}),
    ("score_sde", {"num_steps": 200}),
    ("repaint", {}),
    ("repaint", {"num_steps": 250}),
    ("repaint", {"num_steps": 100}),
    ("mcg", {}),
    ("mcg", {"num_steps": 200}),
    ("mcg", {"step_size": 0.02}),
    ("mcg", {"num_steps": 200, "step_size": 0.05}),
    ("mcg", {"step_size": 4 / 1000, "norm": "squared"}),
    ("mcg", {"num_steps": 200, "step_size": 4 / 200, "norm": "squared"}),
    ("mcg", {"num_steps": 50, "step_size": 4 / 50, "norm": "squared"}),
    ("mcg", {"step_size": 0.02, "norm": "squared"}),
    ("mcg_ddim", {}),
    ("mcg_ddim", {"eta": 1.0}),
    ("mcg_ddim", {"step_size": 1.7 / 200, "norm": "squared"}),
    ("mcg_ddim", {"eta": 1.0, "step_size": 4 / 200, "norm": "squared"}),
    ("mcg_ddim", {"step_size": 1.7 / 200, "norm": "squared", "jump_n_sample": 2}),
    ("mcg_ddim", {"step_size": 1.7 / 200, "norm": "squared", "jump_n_sample": 4}),
]


def problem(seed: int = 0):
    """The same prior and observation as tests/test_inpaint_gaussian.py."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(D, D)) * 0.6
    cov = a @ a.T + 0.1 * np.eye(D)
    mean = rng.normal(size=D) * 0.5
    known = np.arange(D) < K
    return mean, cov, known, rng.multivariate_normal(mean, cov)[known]


def sampled(name, params, mean, cov, known, values, schedule, n: int) -> np.ndarray:
    den = EpsDenoiser(GaussianEps(mean, cov, schedule), schedule)
    g = torch.Generator().manual_seed(1)
    z_T = torch.randn(n, D, generator=g, dtype=torch.float64)
    constraint = None
    if name not in ("ddpm", "ddim"):
        mask = torch.from_numpy(known.astype(np.float64))[None]
        y = torch.zeros(1, D, dtype=torch.float64)
        y[0, known] = torch.from_numpy(values)
        constraint = Constraint(y, mask)
    mod = algorithm(name)
    return mod.sample(den, z_T, schedule, constraint, params, generator=g).numpy()


def describe(name: str, params) -> str:
    defaults = type(params)()
    changed = {k: v for k, v in vars(params).items() if getattr(defaults, k) != v}
    shown = {"num_steps": params.num_steps or 1000, **changed}
    return ", ".join(
        f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}" for k, v in shown.items()
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=100_000)
    ap.add_argument("--only", default=None, help="only the settings of this algorithm")
    ap.add_argument("--with", dest="having", default=None,
                    help="only the settings that set this field")  # fmt: skip
    args = ap.parse_args()
    torch.set_num_threads(1)
    schedule = linear_schedule(1000)
    mean, cov, known, values = problem()
    target = conditional(mean, cov, known, values)
    law = SamplerLaw(mean, cov, schedule, known, values)
    u = ~known

    def distance(name: str, m: np.ndarray, c: np.ndarray) -> float:
        """KL from the prior (prior samplers, all dims) or the exact conditional (unknown dims)
        of a full (D,) mean and (D, D) covariance."""
        if name in ("ddpm", "ddim"):
            return kl_divergence(m, c, mean, cov)
        return kl_divergence(m[u], c[np.ix_(u, u)], *target)

    print(f"| algorithm | settings | KL(law ‖ exact) | KL(fitted ‖ exact), N = {args.samples:,} |")
    print("|---|---|---|---|")
    for name, over in SETTINGS:
        if (args.only and name != args.only) or (args.having and args.having not in over):
            continue
        params = algorithm(name).Params(**over)
        try:
            exact_text = f"{distance(name, *law.run(name, params)):.4f}"
        except ValueError:
            exact_text = "(not affine)"
        z0 = sampled(name, params, mean, cov, known, values, schedule, args.samples)
        fitted = distance(name, *fit(z0))
        print(f"| {name} | {describe(name, params)} | {exact_text} | {fitted:.4f} |", flush=True)

    print("\nBest constant alpha for MCG with the squared norm (minimising KL(law ‖ exact)):\n")
    print("| algorithm | N | best alpha | alpha N | KL |")
    print("|---|---|---|---|---|")
    for name, n, eta in [("mcg", 1000, None), ("mcg", 200, None), ("mcg", 50, None),
                         ("mcg_ddim", 200, 0.0), ("mcg_ddim", 50, 0.0)]:  # fmt: skip
        extra = {} if eta is None else {"eta": eta}

        def kl_at(log_alpha: float, name=name, n=n, extra=extra) -> float:
            p = algorithm(name).Params(num_steps=n, step_size=float(np.exp(log_alpha)),
                                       norm="squared", **extra)  # fmt: skip
            return distance(name, *law.run(name, p))

        best = minimize_scalar(kl_at, bounds=(np.log(1e-4), 0.0), method="bounded",
                               options={"xatol": 1e-3})  # fmt: skip
        alpha = float(np.exp(best.x))
        print(f"| {name} | {n} | {alpha:.4g} | {alpha * n:.2f} | {best.fun:.4f} |")


if __name__ == "__main__":
    main()
