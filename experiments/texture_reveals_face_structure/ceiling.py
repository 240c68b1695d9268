"""Does each face's structure show in its texture, and can it be inferred from it, before any
prior is trained?

    python -m experiments.texture_reveals_face_structure.ceiling data/compact_v1 data/compact \
        > experiments/texture_reveals_face_structure/ceiling.md
    python -m experiments.texture_reveals_face_structure.ceiling data/compact_v1 data/compact \
        --no-ridge --spp 64      # (a) at the dataset's own 64 spp

For each dataset (the first is the reference, e.g. the faces made before):

(a) Normals in the texture: the first ``--renders`` test samples re-rendered in UV space as the
    dataset renders them (``datagen.uv_bake.UVBaker``: the sample's mesh from its identity and
    expression, its map, rotation, exposure, bake seed, ``--spp``), once with the sample's own
    maps and once with its normal map replaced by the train split's mean normal map
    (renormalised), the same albedo, specular albedo, light and seed; PSNR (dB) between the two
    renders over the sample's face region in model space (camera-encoded, sRGB, [0, 1]). The
    lower it is, the more the face's own normals change what a camera sees. Beside it, the
    noise floor: the own-normals render against itself at the next bake seed (the default,
    512 spp: at 64 spp the noise sets the old faces' figure, README.md).
(b) Inferred from the texture: kernel ridge regressions (linear kernel, the dual of the best
    linear map) from the whole texture ``T`` (every face texel of the model's 64 x 64, model
    space as packed) to each map, fitted on the train split, the ridge weight chosen on the val
    split, scored on the test split with ``datagen.variety``'s figures: Ad up to one
    least-squares gain per channel, N and As PSNR over each sample's face region; beside the
    train mean maps scored the same way.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from datagen.variety import figures, mean_maps
from uvmaps.conventions import MAP_CHANNELS, camera_encode, srgb_to_linear
from uvmaps.packed import load_packed_array, packed_split_files, read_manifest

ALPHAS = (1e-3, 1e-2, 1e-1, 1.0, 10.0, 100.0, 1e3)
TARGETS = {"diffuse_albedo": "ad_psnr_gain", "specular_albedo": "as_psnr", "normals": "n_psnr"}
SHORT = {"diffuse_albedo": "Ad (gain)", "specular_albedo": "As", "normals": "N"}


def split(data: Path, name: str) -> tuple[np.ndarray, np.ndarray, list[str]]:
    manifest = read_manifest(data)
    ids, data_path, mask_path = packed_split_files(data, manifest, name)
    maps = np.asarray(load_packed_array(data_path, ndim=4), np.float64)
    masks = np.asarray(load_packed_array(mask_path, ndim=3)) > 0
    return maps, masks, ids


def unit(n: np.ndarray) -> np.ndarray:
    return n / np.linalg.norm(n, axis=-1, keepdims=True)


def normals_in_texture(data: Path, mean: np.ndarray, n: int, spp: int) -> list[tuple]:
    """(a): for each of the first n test samples, the PSNR of its render with its own normals
    against its render with the train mean normal map (same seed), and against its own render
    with the next seed (the Monte Carlo noise floor of the comparison)."""
    from datagen.face_model import FaceModel
    from datagen.uv_bake import BakeSettings, SkinMaps, UVBaker
    from datagen.uv_raster import rasterize_uv
    from envmaps.io import read_envmap
    from envmaps.latlong import mean_radiance
    from uvmaps.image_io import read_exr, read_png

    manifest = read_manifest(data)
    cfg = manifest["config"]
    model = FaceModel.default()
    records = [r for r in manifest["samples"] if r["split"] == "test"][:n]
    a, b = MAP_CHANNELS["normals"]
    mean_n = unit(2.0 * mean[..., a:b] - 1.0).astype(np.float32)
    folders = [Path(cfg["envmaps"]), data / "envmaps_generated"]
    if cfg.get("train_envmaps"):
        folders.append(Path(cfg["train_envmaps"]))
    out = []
    baker = None
    for r in records:
        folder = data / "samples" / r["id"]
        subject = json.loads((folder / "subject.json").read_text())
        mesh = model.mesh(np.asarray(subject["identity"]), np.asarray(subject["expression"]))
        maps = {
            k: read_exr(folder / f"{k}.exr")
            for k in ("diffuse_albedo", "specular_albedo", "normals")
        }
        face = read_png(folder / "face_mask.png")[..., 0] > 0.5
        res = maps["normals"].shape[0]
        raster = rasterize_uv(mesh, res)
        env_path = next(f / r["envmap"] for f in folders if (f / r["envmap"]).is_file())
        env = read_envmap(env_path)
        env = env / np.float32(mean_radiance(env))
        renders = []
        for normals, seed in ((maps["normals"], r["seed"]), (mean_n, r["seed"]),
                              (maps["normals"], r["seed"] + 1)):  # fmt: skip
            skin = SkinMaps(maps["diffuse_albedo"], maps["specular_albedo"], normals)
            if baker is None:
                baker = UVBaker(mesh, skin, env, raster=raster, max_depth=cfg["max_depth"])
            else:
                baker.set_subject(mesh, skin, raster)
            baker.set_lighting(env, r["rotation_deg"], r["exposure"])
            settings = BakeSettings(spp=spp, max_depth=cfg["max_depth"], seed=seed)
            renders.append(camera_encode(baker.bake(settings)).astype(np.float64))
        out.append(tuple(_psnr(renders[0], other, face) for other in renders[1:]))
    return out


def _psnr(a: np.ndarray, b: np.ndarray, face: np.ndarray) -> float:
    return float(-10.0 * np.log10(max(float(((a - b) ** 2)[face].mean()), 1e-20)))


def _predict(flat: np.ndarray, like: np.ndarray, mean: np.ndarray, lo: int, hi: int) -> np.ndarray:
    """``like`` with channels lo:hi replaced by the mean plus the predicted offsets, clipped."""
    pred = like.copy()
    offsets = flat.reshape(len(flat), *mean.shape[:2], hi - lo)
    pred[..., lo:hi] = np.clip(offsets + mean[..., lo:hi], 0.0, 1.0)
    return pred


def ridge(data: Path, features: str = "srgb") -> dict[str, dict[str, float]]:
    """(b): per map, the test figure of the ridge from T and of the train mean maps. features:
    "srgb", T as packed; "log", the log of the linear T (+ 0.01) less each sample's mean over
    its face texels per channel (so that an exposure or a light's colour, one factor per
    channel, moves nothing)."""
    (tr, tr_m, _), (va, va_m, _), (te, te_m, _) = (split(data, s) for s in ("train", "val", "test"))
    region = tr_m.any(0) | va_m.any(0) | te_m.any(0)
    a, b = MAP_CHANNELS["texture"]

    def feats(x: np.ndarray) -> np.ndarray:
        t = x[:, region, a:b]
        if features == "log":
            t = np.log(srgb_to_linear(t).astype(np.float64) + 0.01)
            t = t - t.mean(1, keepdims=True)
        return t.reshape(len(x), -1)

    xt, xv, xe = feats(tr), feats(va), feats(te)
    centre = xt.mean(0)
    xt, xv, xe = xt - centre, xv - centre, xe - centre
    k, kv, ke = xt @ xt.T, xv @ xt.T, xe @ xt.T
    scale = np.trace(k) / len(k)
    mean = mean_maps(tr)
    out: dict[str, dict[str, float]] = {}
    base_val = figures(va, va_m, mean, 1.5)
    base_test = figures(te, te_m, mean, 1.5)
    eig, vec = np.linalg.eigh(k)
    for name, key in TARGETS.items():
        lo, hi = MAP_CHANNELS[name]
        y = tr[..., lo:hi].reshape(len(tr), -1) - mean[..., lo:hi].reshape(1, -1)
        proj = vec.T @ y
        best = None
        for alpha in ALPHAS:
            coef = vec @ (proj / (eig + alpha * scale)[:, None])
            pv, pe = (_predict(kx @ coef, like, mean, lo, hi) for kx, like in ((kv, va), (ke, te)))
            val = float(np.mean(figures(va, va_m, pv, 1.5)[key]))
            if best is None or val > best[0]:
                best = (val, alpha, float(np.mean(figures(te, te_m, pe, 1.5)[key])))
        out[name] = {
            "ridge": best[2],
            "mean": float(np.mean(base_test[key])),
            "alpha": best[1],
            "val_gain": best[0] - float(np.mean(base_val[key])),
        }
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="+", type=Path)
    parser.add_argument("--renders", type=int, default=32)
    parser.add_argument("--no-ridge", action="store_true", help="(a) only")
    parser.add_argument("--no-renders", action="store_true", help="(b) only")
    parser.add_argument(
        "--features",
        choices=("srgb", "log"),
        default="srgb",
        help="the ridge's texture features (ridge's docstring)",
    )
    parser.add_argument("--spp", type=int, default=512)
    args = parser.parse_args()
    rows_a, rows_b = [], []
    for data in args.data:
        if not args.no_renders:
            tr, _, _ = split(data, "train")
            psnrs = np.array(normals_in_texture(data, mean_maps(tr), args.renders, args.spp))
            del tr
            rows_a.append((data, *psnrs.mean(0), float(psnrs[:, 0].std()), len(psnrs)))
        if not args.no_ridge:
            rows_b.append((data, ridge(data, args.features)))
    print("# Does the texture show and reveal each face's structure?\n")
    if rows_a:
        print("(a) Render with own normals vs with the train mean normal map (PSNR dB, face "
              f"region, first {args.renders} test samples, {args.spp} spp; lower: the normals "
              "show more)\n")  # fmt: skip
        print("| dataset | PSNR own vs mean normals | sd | change from the first | noise floor "
              "(own, next seed) | samples |\n|---|---|---|---|---|---|")  # fmt: skip
        for data, m, floor, sd, n in rows_a:
            print(f"| `{data}` | {m:.2f} | {sd:.2f} | {m - rows_a[0][1]:+.2f} | {floor:.2f} "
                  f"| {n} |")  # fmt: skip
    if not rows_b:
        return
    print(f"\n(b) Ridge from the whole texture T ({args.features} features) vs the train mean "
          "maps (test split PSNR dB)\n")  # fmt: skip
    print("| dataset | map | train mean | ridge from T | ridge - mean | ridge weight |")
    print("|---|---|---|---|---|---|")
    for data, res in rows_b:
        for name, r in res.items():
            print(f"| `{data}` | {SHORT[name]} | {r['mean']:.2f} | {r['ridge']:.2f} | "
                  f"{r['ridge'] - r['mean']:+.2f} | {r['alpha']:g} |")  # fmt: skip


if __name__ == "__main__":
    main()
