"""The completion of one unwrapped face and what is made from it: the maps at ``--tex-res``,
the renders, the preview and the turntable (``relightify.reconstruct.pipeline`` calls these)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from uvmaps.conventions import (
    MAP_CHANNELS,
    camera_encode,
    decode_normals,
    encode_normals,
    linear_to_srgb,
    srgb_to_linear,
    to_network,
)

__all__ = [
    "DETAIL_CLIP",
    "DETAIL_SIGMA",
    "albedo_detail",
    "complete_maps",
    "draw_points",
    "export_maps",
    "relit_render",
    "sh_basis",
    "sh_light",
    "sh_shading",
    "world_normals",
    "write_renders",
]

DETAIL_SIGMA = 2.0
"""Default scale of ``--albedo-detail-sigma``: the Gaussian (in model texels) over which the
shading is taken to be smooth (chosen by measurement, with :data:`DETAIL_CLIP`: the most
accurate setting measured whose relit renders of both sample photos dlib takes for the person;
README, "Reconstruction from a photo", and ``results/albedo_detail/wide_clip``)."""
DETAIL_CLIP = 8.0
"""Default of ``--albedo-detail-clip``: the photo's detail scales the albedo by at most this
factor either way (wide enough to let hair, brows and glasses frames through)."""


def complete_maps(model, partial: np.ndarray, known: np.ndarray, layout: np.ndarray, cfg):
    """(res, res, 3) partial texture in [0, 1], its mask and the layout's face region ->
    (K, res, res, 10) completions in model space [0, 1] (the observed texels pasted back)."""
    import torch

    from relightify.complete import complete, default_params

    res = model.res
    maps = torch.zeros(1, 10, res, res)
    a, b = MAP_CHANNELS["texture"]
    maps[:, a:b] = to_network(torch.from_numpy(partial).permute(2, 0, 1))[None]
    mask = torch.from_numpy(known.astype(np.float32))[None, None]
    lay = torch.from_numpy(layout.astype(np.float32))[None, None]
    result = complete(model, maps, {"texture": mask}, layout_mask=lay, algorithm=cfg.algorithm,
                      params=default_params(cfg.algorithm), samples=cfg.samples,
                      seed=cfg.seed)  # fmt: skip
    return result.unit_maps().permute(0, 2, 3, 1).cpu().numpy().astype(np.float32)


def albedo_detail(
    texture_hi: np.ndarray, albedo_hi: np.ndarray, known_hi: np.ndarray, sigma_px: float,
    band_px: float, clip: float = 2.0, shading: np.ndarray | None = None,
) -> np.ndarray:  # fmt: skip
    """The gain (tex_res, tex_res, 3) that puts the photo's albedo detail into the upsampled
    diffuse albedo ``albedo_hi`` (sRGB [0, 1], as ``texture_hi``). ``shading``: a linear
    shading estimate (tex_res, tex_res, 3) the texture is divided by first (:func:`sh_shading`
    of the fitted geometry), so that the local ratio below only has what it misses to remove.

    In linear radiance the texture is albedo x shading; with the shading smooth over a
    Gaussian of ``sigma_px`` texels, it is estimated as the ratio of the two local means
    S = G(T k) / G(A k) over the observed texels k (a normalised convolution, so the hidden
    side does not leak in), and the albedo where observed is T / S. The gain is that over
    ``albedo_hi``, clipped to [1/clip, clip] (a specular highlight or a cast shadow is not
    albedo), and faded to 1 outside the observed region with the blend weight of
    ``pipeline.blend_texture``. So the coarse level stays the model's and the detail finer
    than ``sigma_px`` is the photo's: brows, lips, lashes and pores that a 64 px model cannot
    hold. A larger ``sigma_px`` takes more of the photo (and more of its shading)."""
    from scipy.ndimage import gaussian_filter

    from relightify.reconstruct.pipeline import blend_texture

    if not (sigma_px > 0 and clip >= 1):
        raise ValueError(f"albedo detail needs sigma_px > 0 and clip >= 1, got {sigma_px}, {clip}")
    tex = srgb_to_linear(np.clip(texture_hi, 0.0, 1.0)).astype(np.float64)
    if shading is not None:
        tex = tex / np.maximum(shading, 1e-6)
    alb = np.maximum(srgb_to_linear(np.clip(albedo_hi, 0.0, 1.0)).astype(np.float64), 1e-4)
    k = known_hi.astype(np.float64)

    def local_sum(x: np.ndarray) -> np.ndarray:
        return np.stack([gaussian_filter(x[..., c] * k, sigma_px, mode="constant")
                         for c in range(x.shape[-1])], -1)  # fmt: skip

    # The normalisation G(k) of each local mean cancels in the ratio G(T k) / G(A k).
    local = np.maximum(local_sum(tex), 1e-8) / np.maximum(local_sum(alb), 1e-8)
    gain = np.where(known_hi[..., None], np.clip(tex / local / alb, 1.0 / clip, clip), 1.0)
    return blend_texture(gain, known_hi, np.ones_like(gain), band_px).astype(np.float32)


def sh_basis(normals: np.ndarray) -> np.ndarray:
    """The 9 real spherical harmonics of bands 0-2 at unit normals (..., 3) -> (..., 9)
    (Ramamoorthi and Hanrahan 2001, "An efficient representation for irradiance environment
    maps", Eq. 3); the irradiance of any distant light on a Lambertian surface lies in their
    span to within a few percent. NumPy; ``relightify.reconstruct.refine.sh_basis`` is the same
    basis in torch, for autograd."""
    x, y, z = normals[..., 0], normals[..., 1], normals[..., 2]
    return np.stack([
        0.282095 * np.ones_like(x), 0.488603 * y, 0.488603 * z, 0.488603 * x,
        1.092548 * x * y, 1.092548 * y * z, 0.315392 * (3 * z * z - 1), 1.092548 * x * z,
        0.546274 * (x * x - y * y),
    ], -1)  # fmt: skip


def sh_light(
    texture_hi: np.ndarray, albedo_hi: np.ndarray, basis: np.ndarray, known_hi: np.ndarray
) -> np.ndarray:
    """The order-2 SH light (9, C), per channel, that best explains the observed linear
    texture as albedo x basis . L (least squares over ``known_hi``; texture and albedo sRGB in
    [0, 1], ``basis`` the :func:`sh_basis` (..., 9) of each texel's unit normal)."""
    tex = srgb_to_linear(np.clip(texture_hi, 0.0, 1.0)).astype(np.float64)
    alb = srgb_to_linear(np.clip(albedo_hi, 0.0, 1.0)).astype(np.float64)
    return np.stack([np.linalg.lstsq(alb[known_hi, c][:, None] * basis[known_hi],
                                     tex[known_hi, c], rcond=None)[0]
                     for c in range(tex.shape[-1])], -1)  # fmt: skip


def sh_shading(
    texture_hi: np.ndarray, albedo_hi: np.ndarray, normals: np.ndarray, known_hi: np.ndarray
) -> np.ndarray:
    """The photo's shading on the fitted geometry: per channel, the order-2 spherical-harmonic
    light L (9 coefficients) that best explains the observed linear texture as albedo x
    SH(n) . L (least squares over the observed texels, the albedo the model's, ``albedo_hi``
    sRGB), evaluated on every texel's unit world-space normal (tex_res, tex_res, 3) ->
    (tex_res, tex_res, 3) linear shading, at least 5 % of its median where observed. It holds
    the shading that the normals explain (the side of the nose, the brow ridge, the light's
    direction), not cast shadows."""
    basis = sh_basis(normals.astype(np.float64))
    shading = basis @ sh_light(texture_hi, albedo_hi, basis, known_hi)
    floor = 0.05 * np.median(shading[known_hi], axis=0) if known_hi.any() else 1e-3
    return np.maximum(shading, np.maximum(floor, 1e-6)).astype(np.float32)


def world_normals(tangent_normals: np.ndarray, raster) -> np.ndarray:
    """(H, W, 3) tangent-space unit normals (OpenGL) -> world space through the frame of a
    :class:`datagen.uv_raster.UVRaster` of the same size (the mesh's own normal where the
    raster has no triangle)."""
    n = (tangent_normals[..., :1] * raster.tangent + tangent_normals[..., 1:2] * raster.bitangent
         + tangent_normals[..., 2:3] * raster.normal)  # fmt: skip
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    return np.where(length > 1e-6, n / np.maximum(length, 1e-6), raster.normal).astype(np.float32)


def export_maps(
    mean, partial_hi, known_hi, region_hi, tex_res: int, res: int,
    detail_sigma: float | None = DETAIL_SIGMA, detail_clip: float = DETAIL_CLIP,
    raster=None,
) -> dict:  # fmt: skip
    """The maps written out, each (tex_res, tex_res, C) in model space [0, 1]: the texture
    blended from the photo and the completion (``pipeline.blend_texture``), the reflectance
    upsampled (the normals renormalised; with ``detail_sigma`` (in model texels; None: off),
    the diffuse albedo times :func:`albedo_detail` where observed, the photo first divided by
    :func:`sh_shading` on the completed normals when ``raster``, the fitted mesh's
    :class:`~datagen.uv_raster.UVRaster` at ``tex_res`` in the maps' layout, is given); texels
    outside the face region take the nearest inside one."""
    from relightify.reconstruct.pipeline import BLEND_BAND, blend_texture, extend_outside, upsample

    out = {}
    f = tex_res // res
    texture = None
    a, b = MAP_CHANNELS["normals"]
    normals = decode_normals(upsample(mean[..., a:b], tex_res))  # unit: the export and the SH
    normals = normals / np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-6)
    for name, (a, b) in MAP_CHANNELS.items():
        up = encode_normals(normals) if name == "normals" else upsample(mean[..., a:b], tex_res)
        if name == "texture":
            up = texture = blend_texture(partial_hi, known_hi, up, BLEND_BAND * f)
        if name == "diffuse_albedo" and detail_sigma and f > 1:
            shading = None
            if raster is not None:
                shading = sh_shading(texture, up, world_normals(normals, raster), known_hi)
            gain = albedo_detail(texture, up, known_hi, detail_sigma * f, BLEND_BAND * f,
                                 detail_clip, shading)  # fmt: skip
            up = linear_to_srgb(np.clip(srgb_to_linear(np.clip(up, 0, 1)) * gain, 0.0, 1.0))
        out[name] = extend_outside(np.clip(up, 0.0, 1.0).astype(np.float32), region_hi)
    return out


def relit_render(
    mesh,
    maps: dict,
    camera,
    envmap_name: str,
    spp: int,
    background: np.ndarray | None = None,
    holes: float | None = None,
) -> np.ndarray:
    """Mitsuba's render of the reflectance maps under a shipped map (normalised to mean
    radiance 1, as the dataset's maps are) from ``camera``, camera-encoded as the texture is:
    (H, W, 3) in [0, 1]; with ``background`` (an (H, W, 3) image in [0, 1]), the face is
    composited over it instead of over the environment. The holes through the face (eye
    sockets, mouth, nostrils) show what is behind, or with ``holes`` that grey level
    (``views.paint_holes``)."""
    from datagen.camera import render_camera
    from datagen.uv_bake import SkinMaps
    from envmaps import DEFAULT_FOLDER, normalise_exposure, read_envmap

    skin = SkinMaps(
        srgb_to_linear(maps["diffuse_albedo"]).astype(np.float32),
        maps["specular_albedo"].astype(np.float32),
        decode_normals(maps["normals"]).astype(np.float32),
    )
    env = normalise_exposure(read_envmap(DEFAULT_FOLDER / f"{envmap_name}.exr"))
    render = render_camera(mesh, skin, env, camera, spp=spp)
    image = camera_encode(render.image)
    if background is not None:
        image = np.where(render.covered[..., None], image, background)
    if holes is None:
        return image
    from relightify.reconstruct.views import paint_holes

    return paint_holes(image, render.covered, holes)


def write_renders(
    out: Path, photo, fit, mesh, final: dict, partial_hi, known_hi, region_hi, std, cfg
) -> list[str]:
    """render_input_view.png, render_yaw30.png, render_relit.png (the photo's size, from the
    fitted camera), preview.png and turntable.gif; returns the file names. ``std``: the
    (res, res, 10) standard deviation of the completions, or None for one completion."""
    from PIL import Image

    from relightify.reconstruct.views import HOLE_GREY, textured_view, turned_camera
    from uvmaps.figures import image_grid
    from uvmaps.image_io import write_png

    image = photo.image.astype(np.float32) / 255.0
    centre = mesh.vertices.mean(0).astype(np.float64)
    radius = float(np.linalg.norm(mesh.vertices - centre, axis=1).max())
    texture = final["texture"]
    names = []
    input_view = textured_view(mesh, texture, fit.camera, background=image)
    write_png(out / "render_input_view.png", input_view)
    yaw30 = textured_view(mesh, texture, turned_camera(fit.camera, centre, 30.0), 1.0)
    write_png(out / "render_yaw30.png", yaw30)
    relit = relit_render(mesh, final, fit.camera, cfg.relight_envmap, cfg.render_spp, image)
    write_png(out / "render_relit.png", relit)
    names += ["render_input_view.png", "render_yaw30.png", "render_relit.png"]

    overlay = image.copy()
    fitted = np.asarray(fit.fitted_landmarks)
    detected = np.asarray(fit.detected_landmarks)
    draw_points(overlay, detected, (0.1, 1.0, 0.1))
    draw_points(overlay, fitted, (1.0, 0.2, 0.2))
    head = _square_camera(fit.camera, centre, 256, radius)
    # The preview's and turntable's views paint the holes through the face dark (the mesh has
    # no eyeballs or mouth interior); render_yaw30.png and render_relit.png keep what is behind
    # them, as issue 13's identity figures were measured (README, "Reconstruction from a photo").
    thumbs = [relit_render(mesh, final, head, name, cfg.render_spp, holes=HOLE_GREY)
              for name in cfg.preview_envmaps]  # fmt: skip
    shown = region_hi[..., None]
    row1 = {"input": image, "landmarks (green) / fit (red)": overlay,
            "partial texture": np.where(known_hi[..., None], partial_hi, 0.0),
            "completed texture": np.where(shown, texture, 0.0)}  # fmt: skip
    row2 = {"diffuse albedo": np.where(shown, final["diffuse_albedo"], 0.0),
            "specular albedo": np.where(region_hi, final["specular_albedo"][..., 0], 0.0),
            "normals": np.where(shown, final["normals"], 0.0)}  # fmt: skip
    row3: dict = {}
    if std is not None:
        for name, (c0, c1) in MAP_CHANNELS.items():
            s = std[..., c0:c1].mean(-1)
            row3[f"{name} std (x4)"] = np.clip(4.0 * s, 0.0, 1.0)
    row4 = {f"relit: {n}": t for n, t in zip(cfg.preview_envmaps, thumbs, strict=True)}
    row4["textured, 30 deg"] = textured_view(mesh, texture, turned_camera(head, centre, 30.0),
                                              holes=HOLE_GREY)  # fmt: skip
    rows = [row1, row2, *([row3] if row3 else []), row4]
    image_grid(out / "preview.png", rows, title=f"{photo.path.name}: reconstruction")
    names.append("preview.png")

    if cfg.turntable_frames > 0:
        frames = []
        size = min(256, max(fit.camera.width, fit.camera.height))
        cam = _square_camera(fit.camera, centre, size, radius)
        for yaw in np.linspace(-60.0, 60.0, cfg.turntable_frames):
            view = textured_view(mesh, texture, turned_camera(cam, centre, float(yaw)), 1.0,
                                 HOLE_GREY)  # fmt: skip
            frames.append(Image.fromarray((np.clip(view, 0, 1) * 255 + 0.5).astype(np.uint8)))
        frames += frames[-2:0:-1]
        frames[0].save(out / "turntable.gif", save_all=True, append_images=frames[1:],
                       duration=60, loop=0)  # fmt: skip
        names.append("turntable.gif")
    return names


def _square_camera(camera, centre: np.ndarray, size: int, radius: float, margin: float = 1.1):
    """A size x size camera at the fitted camera's orientation and distance, aimed at the
    head's ``centre``, its field of view the cone that holds the sphere of ``radius`` (the
    mesh's farthest vertex from the centre) with ``margin``: the head fills the frame at any
    photo's distance (the photo's perspective is kept)."""
    from datagen.camera import Camera

    R = np.asarray(camera.R, np.float64)
    eye = camera.centre
    distance = float(np.linalg.norm(centre - eye))
    new_eye = centre - R[2] * distance
    half = np.arcsin(min(margin * radius / max(distance, 1e-9), 0.99))
    fx = 0.5 * size / np.tan(half)
    K = np.array([[fx, 0, size / 2], [0, fx, size / 2], [0, 0, 1]])
    return Camera(K, R, -R @ new_eye, size, size)


def draw_points(
    image: np.ndarray, points: np.ndarray, colour, size_fraction: float = 1 / 300
) -> None:
    """Paint a square of half-width ``size_fraction`` x the image's longer side (at least 1
    pixel) at each (x, y) pixel position inside the image, in place (landmark overlays)."""
    h, w = image.shape[:2]
    half = max(1, round(max(h, w) * size_fraction))
    for x, y in np.asarray(points, np.float64):
        cx, cy = int(x), int(y)
        if 0 <= cx < w and 0 <= cy < h:
            image[max(0, cy - half) : cy + half + 1, max(0, cx - half) : cx + half + 1] = colour
