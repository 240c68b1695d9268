"""A probe, not a feature: does a normal map that explains the photo's shading bring the relit
render closer to the person (issue 13, goal 4c; the next step that ``diagnose.py`` points to)?

For each reconstruction folder (``relightify.reconstruct``), on the observed texels of the
exported maps (``known_mask.png``, ``--tex-res``):

1. the world normals n0 of the exported normal map on the fitted mesh
   (``relightify.reconstruct.albedo.world_normals``);
2. the order-2 SH light L (9 x 3) that best explains the linear texture T as albedo A x
   SH(n0) . L (least squares; A the exported diffuse albedo), as
   ``relightify.reconstruct.albedo.sh_shading`` fits it;
3. normals n = normalise(n0 + d) minimising, over the observed texels, the mean of
   |G(A) SH(n) . L - G(T)|^2 / mean(T)^2 (G: a Gaussian of ``--band`` texels) plus
   ``--prior`` / 100 x the mean of |n - n0|^2 plus ``--smooth`` x the mean squared difference of
   neighbouring normals (Adam, 300 steps, learning rate 0.01;
   ``relightify.spherical_harmonics.sh_basis_torch``);
4. those normals back in the mesh's tangent frame, and the relit render
   (``relightify.reconstruct.views.relit_render``, the environment map and samples of
   ``render_relit.png``) made with them, against the same render with the exported normal map;
   dlib's identity distance of both.

Shape from shading cannot tell a dark albedo from a dent, so this probe also turns brows,
glasses and hair edges into relief; the mean and 95th-percentile angle between n and n0 say how
far it moved the normals. On the synthetic photos of
``experiments.albedo_detail_sigma_clip.sweep`` (folders ``seed<S>_yaw<Y>_<envmap>``) both
normal maps are also compared with the true one: the mean angle over the observed texels, in
tangent space.

    .venv/bin/python -m experiments.relit_identity_probes.sfs_probe \\
        --reconstructions DIR/astronaut DIR/grace_hopper --prior 1 10 \\
        --out experiments/relit_identity_probes

Writes ``sfs_probe.csv`` and ``sfs_probe.md``."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def shading_normals(
    texture: np.ndarray, albedo: np.ndarray, normals_world: np.ndarray, known: np.ndarray,
    prior: float, smooth: float, band: float, steps: int = 300,
) -> np.ndarray:  # fmt: skip
    """Step 2-3 of the module docstring: (R, R, 3) sRGB texture and albedo in [0, 1], unit world
    normals and the observed mask -> unit world normals (n0 where not observed)."""
    import torch
    from scipy.ndimage import gaussian_filter

    from relightify.reconstruct.albedo import sh_light
    from relightify.spherical_harmonics import sh_basis, sh_basis_torch
    from uvmaps.conventions import srgb_to_linear

    tex = srgb_to_linear(np.clip(texture, 0, 1)).astype(np.float64)
    alb = srgb_to_linear(np.clip(albedo, 0, 1)).astype(np.float64)
    light = sh_light(texture, albedo, sh_basis(normals_world.astype(np.float64)), known)

    def blur(x: np.ndarray) -> torch.Tensor:
        return torch.tensor(np.stack([gaussian_filter(x[..., c], band) for c in range(3)], -1))

    target, alb_t, k = blur(tex), blur(alb), torch.tensor(known)
    n0 = torch.tensor(normals_world.astype(np.float64))
    light_t, scale = torch.tensor(light), float(tex[known].mean())
    kv, kh = k[1:] & k[:-1], k[:, 1:] & k[:, :-1]
    delta = torch.zeros_like(n0, requires_grad=True)
    opt = torch.optim.Adam([delta], lr=0.01)
    for _ in range(steps):
        n = torch.nn.functional.normalize(n0 + delta, dim=-1)
        residual = ((alb_t * (sh_basis_torch(n) @ light_t) - target)[k] / scale) ** 2
        tv = ((n[1:] - n[:-1]) ** 2).sum(-1)[kv].mean()
        tv = tv + ((n[:, 1:] - n[:, :-1]) ** 2).sum(-1)[kh].mean()
        loss = residual.mean() + prior * 0.01 * ((n - n0) ** 2).sum(-1)[k].mean() + smooth * tv
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        n = torch.nn.functional.normalize(n0 + delta, dim=-1).numpy()
    return np.where(known[..., None], n, normals_world)


def true_normals(name: str, res: int) -> np.ndarray | None:
    """The true tangent-space unit normal map (res, res, 3) of a synthetic photo of
    ``experiments.albedo_detail_sigma_clip.sweep`` (folder ``seed<S>_yaw<Y>_<envmap>``), or None."""
    import re

    match = re.fullmatch(r"seed(\d+)_yaw\d+_.+", name)
    if match is None:
        return None
    from datagen.default_faces import FaceGenerator
    from datagen.face_model import FaceModel

    face = FaceGenerator(res, FaceModel.default()).generate(np.random.default_rng(int(match[1])))
    n = np.asarray(face.subject.normals, np.float64)
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def main() -> None:
    from datagen.face_detect import FaceEmbedder
    from datagen.uv_raster import rasterize_uv
    from experiments.relit_identity_probes.diagnose import (
        identity_distance,
        load_reconstruction,
        write_rows,
    )
    from relightify.reconstruct.albedo import world_normals
    from relightify.reconstruct.pipeline import ReconstructConfig
    from relightify.reconstruct.views import relit_render
    from uvmaps.conventions import decode_normals, encode_normals
    from uvmaps.image_io import read_png

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reconstructions", type=Path, nargs="+", required=True)
    parser.add_argument("--prior", type=float, nargs="+", default=[1.0])
    parser.add_argument("--smooth", type=float, default=1.0)
    parser.add_argument("--band", type=float, default=2.0)
    parser.add_argument("--out", type=Path, default=Path("experiments/relit_identity_probes"))
    args = parser.parse_args()
    defaults, embedder = ReconstructConfig(), FaceEmbedder()

    rows = []
    for folder in args.reconstructions:
        _, camera, mesh, maps, photo = load_reconstruction(folder)
        reference = embedder.embed((photo * 255.0 + 0.5).astype(np.uint8))
        known = read_png(folder / "known_mask.png")
        known = (known if known.ndim == 2 else known[..., 0]) > 0.5
        raster = rasterize_uv(mesh, maps["texture"].shape[0])
        known &= raster.covered
        tangent = decode_normals(maps["normals"])
        tangent /= np.linalg.norm(tangent, axis=-1, keepdims=True)
        n0 = world_normals(tangent, raster)

        def render(normal_map: np.ndarray, mesh=mesh, maps=maps, camera=camera, photo=photo):
            return relit_render(mesh, {**maps, "normals": normal_map}, camera,
                                defaults.relight_envmap, defaults.render_spp, photo)  # fmt: skip

        truth = true_normals(folder.name, tangent.shape[0])
        base = identity_distance(embedder, render(maps["normals"]), reference)
        for prior in args.prior:
            n = shading_normals(maps["texture"], maps["diffuse_albedo"], n0, known, prior,
                                args.smooth, args.band)  # fmt: skip
            angle = np.degrees(np.arccos(np.clip((n * n0).sum(-1), -1.0, 1.0)))[known]
            frame = np.stack([(n * raster.tangent).sum(-1), (n * raster.bitangent).sum(-1),
                              (n * raster.normal).sum(-1)], -1)  # fmt: skip
            frame = np.where(raster.covered[..., None], frame, tangent)
            frame /= np.linalg.norm(frame, axis=-1, keepdims=True)
            probe = identity_distance(embedder, render(encode_normals(frame).astype(np.float32)),
                                      reference)  # fmt: skip
            to_truth = {}
            if truth is not None:
                for key, m in (("exported", tangent), ("shading", frame)):
                    cos = np.clip((m * truth).sum(-1), -1.0, 1.0)[known]
                    to_truth[f"angle_to_truth_{key}_deg"] = round(
                        float(np.degrees(np.arccos(cos)).mean()), 2
                    )
            row = {"reconstruction": folder.name, "prior": prior, "smooth": args.smooth,
                   "band": args.band, "mean_angle_deg": round(float(angle.mean()), 1),
                   "p95_angle_deg": round(float(np.percentile(angle, 95)), 1),
                   "relit_exported_normals": round(base, 3),
                   "relit_shading_normals": round(probe, 3), **to_truth}  # fmt: skip
            rows.append(row)
            print(row, flush=True)

    lines = write_rows(rows, args.out / "sfs_probe.csv")
    command = "python -m experiments.relit_identity_probes.sfs_probe --reconstructions " + " ".join(
        map(str, args.reconstructions)
    ) + " --prior " + " ".join(map(str, args.prior))  # fmt: skip
    (args.out / "sfs_probe.md").write_text(
        "# Normals from the photo's shading: the relit render's identity distance\n\n"
        f"`{defaults.relight_envmap}`, {defaults.render_spp} spp, dlib L2 to the photo "
        f"(under 0.6: the same person). `{command}`\n\n" + "\n".join(lines) + "\n"
    )


if __name__ == "__main__":
    main()
