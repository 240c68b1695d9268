"""The contract every sampler in relightify.inpaint keeps, written once and run for each:
output shape, determinism, the known region kept, the number of model calls its parameters
imply, and memory that does not grow with the number of steps."""

from __future__ import annotations

import gc

import pytest
import torch

from relightify.denoiser import CountingDenoiser, EpsDenoiser
from relightify.inpaint import ALGORITHMS, INPAINTING, UNCONDITIONAL, Constraint, algorithm
from relightify.schedule import linear_schedule
from tests.inpaint_helpers import TinyEps, single_thread  # noqa: F401 (autouse fixture)

SCHEDULE = linear_schedule(24)
SHAPE = (2, 12, 4, 4)

# name -> (params, the model calls they imply, written out by hand)
CASES = {
    "ddpm": ({}, 24),
    "ddim": ({"num_steps": 8, "eta": 0.5}, 8),
    "score_sde": ({"num_steps": 12}, 12),
    # 24 levels, points every 5 from the clean end below the top block: 0, 5, 10, 15 (4
    # points), each re-denoised 5 levels twice more: 24 + 4 * 2 * 5.
    "repaint": ({"jump_length": 5, "jump_n_sample": 3}, 64),
    "mcg": ({}, 24),
    "mcg_ddim": ({"num_steps": 6, "eta": 0.0}, 6),
}


@pytest.fixture(scope="module")
def denoiser() -> EpsDenoiser:
    return EpsDenoiser(TinyEps(num_steps=24), SCHEDULE)


def texture_constraint() -> Constraint:
    g = torch.Generator().manual_seed(5)
    known = torch.randn(SHAPE, generator=g)
    spatial = torch.zeros(1, 1, *SHAPE[-2:])
    spatial[..., :, :2] = 1.0  # the left half of the texture is observed
    return Constraint.from_channels(known, spatial, channels=range(3))


def run(name: str, den, constraint: Constraint | None, seed: int = 0, callback=None, **over):
    mod = algorithm(name)
    params = mod.Params(**{**CASES[name][0], **over})
    g = torch.Generator().manual_seed(seed)
    z_T = torch.randn(SHAPE, generator=g)
    return mod.sample(den, z_T, SCHEDULE, constraint, params, generator=g, callback=callback)


def constraint_for(name: str) -> Constraint | None:
    return texture_constraint() if name in INPAINTING else None


def test_every_algorithm_has_a_case() -> None:
    assert set(CASES) == set(ALGORITHMS) == set(INPAINTING) | set(UNCONDITIONAL)


@pytest.mark.parametrize("name", list(ALGORITHMS))
class TestSamplerContract:
    def test_shape_and_finite(self, name: str, denoiser) -> None:
        z0 = run(name, denoiser, constraint_for(name))
        assert z0.shape == SHAPE and z0.dtype == torch.float32
        assert torch.isfinite(z0).all()

    def test_same_generator_same_result(self, name: str, denoiser) -> None:
        c = constraint_for(name)
        a, b = run(name, denoiser, c, seed=3), run(name, denoiser, c, seed=3)
        assert torch.equal(a, b)
        assert not torch.equal(a, run(name, denoiser, c, seed=4))

    def test_known_region_kept(self, name: str, denoiser) -> None:
        if name in UNCONDITIONAL:
            with pytest.raises(ValueError, match="no constraint"):
                run(name, denoiser, texture_constraint())
            return
        c = texture_constraint()
        z0 = run(name, denoiser, c)
        m = c.known_mask.bool()
        assert torch.equal(z0[m], c.known.expand_as(z0)[m])
        assert not torch.equal(z0[~m], c.known.expand_as(z0)[~m])

    def test_model_calls(self, name: str, denoiser) -> None:
        counter = CountingDenoiser(denoiser)
        run(name, counter, constraint_for(name))
        params = algorithm(name).Params(**CASES[name][0])
        assert counter.calls == params.model_calls(SCHEDULE) == CASES[name][1]
        # Only MCG differentiates through the model, once per call.
        assert counter.grad_calls == (counter.calls if name.startswith("mcg") else 0)

    def test_memory_flat(self, name: str, denoiser) -> None:
        """No autograd graph survives a step, and the number of live tensors is the same at
        every step: nothing accumulates over the loop."""
        live: list[int] = []

        def callback(info: dict) -> None:
            assert info["z"].grad_fn is None and not info["z"].requires_grad
            assert info["z0_hat"].grad_fn is None
            gc.collect()
            live.append(sum(issubclass(type(o), torch.Tensor) for o in gc.get_objects()))

        z0 = run(name, denoiser, constraint_for(name), callback=callback)
        assert z0.grad_fn is None
        assert len(live) == CASES[name][1]
        assert max(live[1:]) - min(live[1:]) <= 2, live

    def test_reports_every_step(self, name: str, denoiser) -> None:
        seen: list[dict] = []
        run(name, denoiser, constraint_for(name), callback=seen.append)
        assert [s["step"] for s in seen] == list(range(len(seen)))
        assert seen[-1]["t_next"] == -1 and all(s["num_steps"] == len(seen) for s in seen)
        if name in INPAINTING:
            assert all(s["residual"].shape == (SHAPE[0],) for s in seen)


def test_repaint_costs_what_its_authors_report(denoiser) -> None:
    """250 levels, jump_length 10, jump_n_sample 10: 2,410 model calls, 9.64 plain runs."""
    schedule = linear_schedule(250)
    den = CountingDenoiser(EpsDenoiser(TinyEps(num_steps=250), schedule))
    mod = algorithm("repaint")
    g = torch.Generator().manual_seed(0)
    z_T = torch.randn(1, 12, 2, 2, generator=g)
    known = Constraint.from_channels(torch.zeros(1, 12, 2, 2), torch.ones(1, 1, 2, 2), [0])
    mod.sample(den, z_T, schedule, known, mod.Params(), generator=g)
    assert den.calls == mod.Params().model_calls(schedule) == 2410
    assert abs(den.calls / 250 - 9.64) < 1e-9


@pytest.mark.parametrize("name", INPAINTING)
def test_no_constraint_is_unconditional(name: str, denoiser) -> None:
    """None and an all-zero mask mean the same: sampling the prior."""
    empty = Constraint(torch.zeros(SHAPE), torch.zeros(SHAPE))
    assert torch.equal(run(name, denoiser, None), run(name, denoiser, empty))


def test_shared_steps_agree(denoiser) -> None:
    """The algorithms share their steps: MCG with alpha 0 is Score-SDE; MCG+DDIM with eta 1
    is strided MCG; Score-SDE without a constraint is DDPM."""
    c = texture_constraint()
    assert torch.allclose(
        run("mcg", denoiser, c, step_size=0.0), run("score_sde", denoiser, c, num_steps=None)
    )
    assert torch.allclose(
        run("mcg_ddim", denoiser, c, eta=1.0, num_steps=6, step_size=0.7),
        run("mcg", denoiser, c, num_steps=6, step_size=0.7),
        atol=1e-5,
    )
    assert torch.equal(
        run("score_sde", denoiser, None, num_steps=None), run("ddpm", denoiser, None)
    )


@pytest.mark.parametrize("norm", ["l2", "squared"])
def test_mcg_moves_towards_the_known_texture(norm: str, denoiser) -> None:
    """The gradient step lowers the residual of z0_hat in the known region, on average over
    the run, compared with no step."""
    c = texture_constraint()

    def mean_residual(step: float) -> float:
        seen: list[float] = []
        run("mcg", denoiser, c, step_size=step, norm=norm, callback=lambda i: seen.append(
            float(i["residual"].mean())))  # fmt: skip
        return sum(seen) / len(seen)

    assert mean_residual(0.05 if norm == "squared" else 0.5) < mean_residual(0.0)


@pytest.mark.parametrize("name", ["mcg", "mcg_ddim"])
def test_reflectance_step_scales_only_the_unobserved_channels(name: str, denoiser) -> None:
    """One step: with reflectance_step 0 the channels a sample observes nowhere move by the
    reverse step alone (as with alpha 0), the observed ones by the full MCG step (as with
    reflectance_step 1); the step is linear in it; and "observed" is per sample (here
    sample 1 also observes channels 3-5)."""
    known = texture_constraint().known
    spatial = torch.zeros(SHAPE)
    spatial[..., :2] = 1.0
    spatial[:, 6:] = 0.0
    spatial[0, 3:] = 0.0
    c = Constraint(known * spatial, spatial)
    one = {"num_steps": 1}

    def step(**over) -> torch.Tensor:
        return run(name, denoiser, c, **one, step_size=0.7, **over)

    full, none = step(reflectance_step=1.0), step(reflectance_step=0.0)
    half = step(reflectance_step=0.5)
    plain = run(name, denoiser, c, **one, step_size=0.0)
    assert torch.equal(full, step())  # 1 is the sampler as it was
    for b, first_unobserved in ((0, 3), (1, 6)):
        assert torch.allclose(none[b, first_unobserved:], plain[b, first_unobserved:], atol=1e-6)
        assert torch.allclose(none[b, :first_unobserved], full[b, :first_unobserved], atol=1e-6)
        assert not torch.allclose(full[b, first_unobserved:], plain[b, first_unobserved:])
    assert torch.allclose(half, (full + none) / 2, atol=1e-5)
    with pytest.raises(ValueError, match="reflectance_step"):
        algorithm(name).Params(reflectance_step=-1.0)


def test_mcg_ddim_resampling_walks_repaints_path(denoiser) -> None:
    """MCG+DDIM with jumps: 6 DDIM levels, points every 2 from the clean end below the top
    block (0 and 2), each re-walked twice more: 6 + 2 * 2 * 2 = 14 model calls, each reported,
    the known region kept. With eta 1 (the ancestral step) and alpha 0 it is RePaint on the
    same levels and jumps, draw for draw; jump_n_sample 1 is the sampler without resampling."""
    c = texture_constraint()
    jumps = {"num_steps": 6, "jump_length": 2, "jump_n_sample": 3}
    counter = CountingDenoiser(denoiser)
    seen: list[dict] = []
    z0 = run("mcg_ddim", counter, c, callback=seen.append, step_size=0.7, **jumps)
    params = algorithm("mcg_ddim").Params(**jumps)
    assert counter.calls == params.model_calls(SCHEDULE) == len(seen) == 14
    assert [s["step"] for s in seen] == list(range(14)) and seen[-1]["t_next"] == -1
    assert [s["t"] for s in seen].count(seen[0]["t"]) == 1  # the top block is walked once
    m = c.known_mask.bool().expand_as(z0)
    assert torch.equal(z0[m], c.known.expand_as(z0)[m])
    assert not torch.allclose(z0, run("mcg_ddim", denoiser, c, step_size=0.7, num_steps=6))
    assert torch.equal(
        run("mcg_ddim", denoiser, c, step_size=0.7, num_steps=6, jump_n_sample=1, jump_length=2),
        run("mcg_ddim", denoiser, c, step_size=0.7, num_steps=6),
    )
    assert torch.allclose(
        run("mcg_ddim", denoiser, c, eta=1.0, step_size=0.0, **jumps),
        run("repaint", denoiser, c, **jumps),
        atol=1e-5,
    )
    with pytest.raises(ValueError, match="jump_n_sample"):
        algorithm("mcg_ddim").Params(jump_n_sample=0)


def test_mcg_reports_its_effective_step(denoiser) -> None:
    seen: list[dict] = []
    run("mcg", denoiser, texture_constraint(), step_size=0.3, norm="l2", callback=seen.append)
    for s in seen:
        assert torch.allclose(s["step_size"], 0.3 / (2 * s["residual"]))


def test_bad_inputs() -> None:
    with pytest.raises(ValueError, match="unknown algorithm 'dps'"):
        algorithm("dps")
    with pytest.raises(ValueError, match="norm"):
        algorithm("mcg").Params(norm="l1")
    with pytest.raises(ValueError, match="jump_length"):
        algorithm("repaint").Params(jump_length=0)
    with pytest.raises(ValueError, match="does not fit"):
        run(
            "score_sde",
            EpsDenoiser(TinyEps(num_steps=24), SCHEDULE),
            Constraint(torch.zeros(2, 3), torch.ones(2, 3)),
        )
