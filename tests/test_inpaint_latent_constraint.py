"""Encode-side helpers: conservative mask downsampling, hole filling, constraints from a
partial texture (channel-wise), paste-back after decoding (plain and seamless)."""

from __future__ import annotations

import pytest
import torch

from relightify.denoiser import EpsDenoiser
from relightify.inpaint import Constraint
from relightify.inpaint.latent_constraint import (
    downsample_known_mask,
    encode_partial,
    fill_holes,
    paste_observed,
    seamless_paste,
)
from relightify.model import LatentModel
from tests.inpaint_helpers import single_thread  # noqa: F401 (autouse fixture)


@pytest.fixture(scope="module")
def model() -> LatentModel:
    return LatentModel.random("tiny", seed=0)


def test_downsampling_is_conservative() -> None:
    g = torch.Generator().manual_seed(0)
    for factor in (2, 4, 8):
        known = torch.rand(3, 1, 32, 32, generator=g) > 0.1
        cells = downsample_known_mask(known, factor)
        assert cells.shape == (3, 1, 32 // factor, 32 // factor)
        blocks = known.reshape(3, 1, 32 // factor, factor, 32 // factor, factor)
        assert torch.equal(cells.bool(), blocks.all(5).all(3))
    # One unknown texel makes its cell unknown, and only that cell.
    known = torch.ones(1, 1, 8, 8, dtype=torch.bool)
    known[0, 0, 5, 2] = False
    cells = downsample_known_mask(known, 4)
    assert cells[0, 0].tolist() == [[1.0, 1.0], [0.0, 1.0]]


def test_downsampling_rejects_sizes_that_do_not_divide() -> None:
    with pytest.raises(ValueError, match="not divisible"):
        downsample_known_mask(torch.ones(1, 1, 10, 10), 4)
    with pytest.raises(ValueError, match=r"\(B, 1, H, W\)"):
        downsample_known_mask(torch.ones(10, 10), 2)


def test_fill_holes_keeps_known_and_fills_smoothly() -> None:
    h = w = 32
    yy, xx = torch.meshgrid(torch.linspace(-1, 1, h), torch.linspace(-1, 1, w), indexing="ij")
    image = torch.stack([xx, yy, xx * yy])[None]
    known = (xx < 0.2)[None, None]  # the right part is a hole
    holed = torch.where(known, image, torch.zeros_like(image))
    filled = fill_holes(holed, known)
    assert torch.equal(filled[known.expand_as(filled)], image[known.expand_as(image)])
    # Near the border the fill continues the known values, not the zeros of the hole.
    border = filled[0, 0, :, 19]  # just inside the hole (x ~ 0.23)
    assert (border - image[0, 0, :, 16]).abs().max() < 0.35
    assert border.min() > 0.0
    # A constant image is filled with that constant; an empty mask gives zeros.
    const = torch.full((1, 3, 16, 16), 0.7)
    mask = torch.zeros(1, 1, 16, 16)
    mask[..., 3:6, 3:9] = 1
    assert torch.allclose(fill_holes(const * mask, mask), const, atol=1e-6)
    assert torch.equal(fill_holes(const, torch.zeros(1, 1, 16, 16)), torch.zeros_like(const))


def test_constraint_from_channels() -> None:
    known = torch.randn(2, 12, 4, 4)
    spatial = torch.zeros(1, 1, 4, 4)
    spatial[..., :2] = 1
    c = Constraint.from_channels(known, spatial, [0, 1, 2, 9, 10, 11])
    assert c.known_mask.shape == (2, 12, 4, 4)
    assert c.observed_channels == (0, 1, 2, 9, 10, 11)
    assert torch.equal(c.known_mask[:, 3:9], torch.zeros(2, 6, 4, 4))
    assert torch.equal(c.known[c.known_mask == 0], torch.zeros(int((c.known_mask == 0).sum())))
    with pytest.raises(ValueError, match="subset"):
        Constraint.from_channels(known, spatial, [12])
    with pytest.raises(ValueError, match="only 0 and 1"):
        Constraint(known, torch.full_like(known, 0.5))


def test_encode_partial_texture_only(model: LatentModel) -> None:
    res, (_, h, w) = model.res, model.latent_shape
    maps = torch.rand(1, 10, res, res) * 2 - 1
    known = torch.zeros(1, 1, res, res)
    known[..., :, : res // 2 + 1] = 1  # the column just right of the middle is known too
    c = encode_partial(model, maps, {"texture": known})
    f = res // w
    assert c.known.shape == (1, 12, h, w) and c.observed_channels == (0, 1, 2)
    # Conservative: the latent column that covers texels res/2 and res/2 + 1 is not known.
    assert c.known_mask[0, 0].sum(0).tolist() == [h] * (res // 2 // f) + [0] * (w - res // 2 // f)
    # The known latents are the encoding of the hole-filled texture, not of the zeroed one.
    prepared = torch.zeros_like(maps)
    prepared[:, :3] = fill_holes(maps[:, :3], known)
    full = model.encode(prepared)
    m = c.known_mask.bool()
    assert torch.allclose(c.known[m], full[m], atol=1e-5)


def test_encode_partial_fills_only_inside_the_layout(model: LatentModel) -> None:
    res = model.res
    maps = torch.rand(2, 10, res, res) * 2 - 1
    layout = torch.zeros(1, 1, res, res)
    layout[..., 2:-2, 3:-3] = 1
    known = layout.clone()
    known[..., :, res // 2 :] = 0
    c = encode_partial(model, maps, {"texture": known}, layout_mask=layout)
    prepared = torch.zeros_like(maps)
    filled = fill_holes(maps[:, :3], known)
    prepared[:, :3] = torch.where(layout > 0.5, filled, maps[:, :3])
    m = c.known_mask.bool()
    assert torch.allclose(c.known[m], model.encode(prepared)[m], atol=1e-5)
    with pytest.raises(ValueError, match="layout_mask is"):
        encode_partial(model, maps, {"texture": known}, layout_mask=layout[..., 1:, :])


def test_layout_fill_keeps_known_latents_of_the_trained_model() -> None:
    """On the committed checkpoint, a texture of its own prior (black outside the face, like
    its training maps) half observed: the known latents with the fill kept to the layout are
    close to the full texture's, and much closer than with the background filled too."""
    from datagen.face_model import FaceModel
    from relightify.inpaint import algorithm

    model = LatentModel.from_checkpoint()
    res = model.res
    g = torch.Generator().manual_seed(0)
    z_T = torch.randn(2, *model.latent_shape, generator=g)
    den = EpsDenoiser(model.unet_eps, model.schedule)
    ddim = algorithm("ddim")
    z = ddim.sample(den, z_T, model.schedule, None, ddim.Params(num_steps=20), generator=g)
    with torch.no_grad():
        maps = model.decode(z)
        full = model.encode(maps)
    layout = torch.from_numpy(FaceModel.default().face_mask_texture(res)).float()[None, None]
    known = layout.clone()
    known[..., :, int(0.6 * res) :] = 0
    errors = {}
    for name, lay in (("layout", layout), ("everywhere", None)):
        c = encode_partial(model, maps, {"texture": known}, layout_mask=lay)
        m = c.known_mask.bool()
        errors[name] = float((c.known[m] - full[m]).pow(2).mean())
    assert errors["layout"] < 0.05 and errors["layout"] < errors["everywhere"] / 5, errors


def test_encode_partial_texture_and_normals(model: LatentModel) -> None:
    res = model.res
    maps = torch.rand(1, 10, res, res) * 2 - 1
    known = torch.zeros(1, 1, res, res)
    known[..., : res // 2, :] = 1
    c = encode_partial(model, maps, {"texture": known, "normals": torch.ones(1, 1, res, res)})
    assert c.observed_channels == (0, 1, 2, 9, 10, 11)
    assert bool(c.known_mask[:, 9:].all())


def test_encode_partial_errors(model: LatentModel) -> None:
    res = model.res
    maps = torch.zeros(1, 10, res, res)
    with pytest.raises(ValueError, match="no latent cell is fully known"):
        sparse = torch.zeros(1, 1, res, res)
        sparse[..., ::2, ::2] = 1
        encode_partial(model, maps, {"texture": sparse})
    with pytest.raises(ValueError, match="known mask of texture"):
        encode_partial(model, maps, {"texture": torch.ones(1, 1, res // 2, res // 2)})
    with pytest.raises(ValueError, match="unknown map 'albedo'"):
        encode_partial(model, maps, {"albedo": torch.ones(1, 1, res, res)})
    with pytest.raises(ValueError, match=r"maps must be \(B, 10"):
        encode_partial(model, maps[:, :3], {"texture": torch.ones(1, 1, res, res)})


def test_paste_observed(model: LatentModel) -> None:
    res = model.res
    decoded, partial = torch.zeros(1, 10, res, res), torch.ones(1, 10, res, res)
    known = torch.zeros(1, 1, res, res)
    known[..., :4, :] = 1
    out = paste_observed(decoded, partial, {"texture": known}, model.map_channels)
    assert torch.equal(out[:, :3, :4], torch.ones(1, 3, 4, res))
    assert torch.equal(out[:, :3, 4:], torch.zeros(1, 3, res - 4, res))
    assert torch.equal(out[:, 3:], torch.zeros(1, 7, res, res))


CHANNELS = {"texture": (0, 3), "diffuse_albedo": (3, 6), "specular_albedo": (6, 7),
            "normals": (7, 10)}  # fmt: skip


def _maps(texture: torch.Tensor) -> torch.Tensor:
    maps = torch.zeros(texture.shape[0], 10, *texture.shape[-2:], dtype=texture.dtype)
    maps[:, :3] = texture
    return maps


def test_seamless_paste_removes_a_constant_offset_exactly() -> None:
    """A completion that is the truth plus a colour offset in the holes: the Poisson paste keeps
    its differences and takes its level from the observed texels, so it returns the truth (up
    to the weak tie to the completion), while a plain paste keeps the offset."""
    g = torch.Generator().manual_seed(1)
    h = w = 24
    yy, xx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
    truth = torch.stack([torch.sin(xx / 4.0) + yy / 30.0, torch.cos(yy / 5.0), xx * yy / 400.0])
    truth = (truth + 0.05 * torch.rand(3, h, w, generator=g))[None].double()
    known = (xx < 10).double()[None, None]  # one-sided: the left part observed
    layout = ((xx > 1) & (yy > 1) & (yy < h - 2)).double()[None, None]
    offset = torch.tensor([0.3, -0.2, 0.1], dtype=torch.double).reshape(1, 3, 1, 1)
    completion = _maps(truth + offset)
    partial = _maps(truth * known)
    observed = {"texture": known}
    out = seamless_paste(completion, partial, observed, CHANNELS, layout)
    inside = layout[0, 0] > 0.5
    err = (out[0, :3] - truth[0]).abs()[:, inside].max()
    assert err < 1e-3
    plain = paste_observed(completion, partial, observed, CHANNELS)
    hole = inside & (known[0, 0] < 0.5)
    assert torch.allclose((plain[0, :3] - truth[0])[:, hole].mean(1), offset.flatten())
    # Outside the layout as a plain paste, and the unobserved maps as they were completed.
    assert torch.equal(out[0, :3][:, ~inside], plain[0, :3][:, ~inside])
    assert torch.equal(out[:, 3:], completion[:, 3:])


def test_seamless_paste_interpolates_linearly_between_two_observed_ends() -> None:
    """A flat completion in a strip between two observed columns of different values: the
    harmonic solution of a 1-D Laplace equation is the straight line between them."""
    h, w = 3, 12
    known = torch.zeros(1, 1, h, w, dtype=torch.double)
    known[..., 0] = known[..., -1] = 1.0
    partial = torch.zeros(1, 10, h, w, dtype=torch.double)
    partial[:, :3, :, 0], partial[:, :3, :, -1] = 0.2, 0.8
    completion = torch.full((1, 10, h, w), 0.5, dtype=torch.double)
    out = seamless_paste(completion, partial, {"texture": known}, CHANNELS, tie=0.0)
    line = 0.2 + 0.6 * torch.arange(w, dtype=torch.double) / (w - 1)
    assert torch.allclose(out[0, 0], line.expand(h, w), atol=1e-9)


def test_seamless_paste_keeps_holes_that_see_no_observed_texel() -> None:
    """A hole region cut off from every observed texel by the layout keeps the completion."""
    h, w = 8, 16
    known = torch.zeros(1, 1, h, w, dtype=torch.double)
    known[..., :4] = 1.0
    layout = torch.ones(1, 1, h, w, dtype=torch.double)
    layout[..., 8] = 0.0  # a wall: columns 9.. are not connected to the observed ones
    completion = torch.rand(1, 10, h, w, generator=torch.Generator().manual_seed(2)).double()
    partial = torch.zeros_like(completion)
    out = seamless_paste(completion, partial, {"texture": known}, CHANNELS, layout)
    assert torch.allclose(out[0, :3, :, 9:], completion[0, :3, :, 9:], atol=1e-9)
    assert torch.equal(out[0, :3, :, :4], partial[0, :3, :, :4])
