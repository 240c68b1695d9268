"""The exported diffuse albedo's photo detail (``--albedo-detail-sigma``, ``--albedo-detail-clip``)
measured two ways, each setting from the same fits and completions (the detail only changes the
export):

- on synthetic photos of known faces (``datagen.default_faces`` at 512 px, path-traced by
  ``datagen.camera.render_camera`` at 512 x 512 under two shipped environment maps, yaw 0 and
  30), the exported ``diffuse_albedo.exr`` against the true 512 px albedo on the observed
  texels (``known_mask.png``): PSNR as is and up to one gain per channel
  (``evaluation.metrics.psnr_gain_invariant``: the albedo's level is not in a photo);
- on ``skimage.data.astronaut()`` and matplotlib's ``grace_hopper.jpg``, the identity distance of
  ``render_relit.png`` to the photo (dlib's descriptors, ``evaluation.identity``).

    .venv/bin/python -m experiments.albedo_detail_sigma_clip.sweep \
        --out experiments/albedo_detail_sigma_clip --threads 2

Writes ``sweep.csv``, ``sweep.md`` and ``sweep.png``; reconstructions go to ``--work``."""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

SETTINGS = [("off", None, 2.0, False), ("0.5", 0.5, 2.0, False), ("2", 2.0, 2.0, False),
            ("4", 4.0, 2.0, False), ("2, clip 4", 2.0, 4.0, False),
            ("0.5, SH", 0.5, 2.0, True), ("2, SH", 2.0, 2.0, True), ("4, SH", 4.0, 2.0, True),
            ("2, clip 4, SH", 2.0, 4.0, True), ("4, clip 4, SH", 4.0, 4.0, True),
            ("8, clip 4, SH", 8.0, 4.0, True), ("8, clip 8, SH", 8.0, 8.0, True),
            ("0.5, clip 4, SH", 0.5, 4.0, True), ("0.5, clip 8, SH", 0.5, 8.0, True),
            ("0.5, clip 16, SH", 0.5, 16.0, True), ("1, clip 8, SH", 1.0, 8.0, True),
            ("2, clip 8, SH", 2.0, 8.0, True), ("2, clip 16, SH", 2.0, 16.0, True),
            ("3, clip 8, SH", 3.0, 8.0, True), ("3, clip 16, SH", 3.0, 16.0, True),
            ("4, clip 8, SH", 4.0, 8.0, True), ("4, clip 16, SH", 4.0, 16.0, True)]  # fmt: skip
"""(label, sigma in model texels or None for no detail, clip, the SH shading divided out)."""
FIRST = 12
"""The settings of ``sweep.md``; the later ones (a wide clip at a small sigma: does the photo's
hair and glasses, which a clip of 2 holds back, carry the likeness?) are ``--only``'s."""
CASES = [(seed, yaw, env) for seed in (3, 5) for yaw in (0, 30)
         for env in ("overcast_01", "interior_warm_01")]  # fmt: skip
SIZE = 512


def synthetic_camera(mesh, model, yaw: float):
    """The synthetic photos' camera: 0.6 m from the landmarks' centroid at ``yaw`` degrees,
    30 degrees across, ``SIZE`` pixels square."""
    from datagen.camera import Camera

    target = mesh.vertices[model.landmark_vertices].mean(0)
    a = np.radians(yaw)
    eye = target + 0.6 * np.array([np.sin(a), 0.0, np.cos(a)])
    return Camera.look_at(tuple(eye), tuple(target), fov_x_deg=30, width=SIZE, height=SIZE)


def synthetic_subject(seed: int, model):
    """The generated face ``seed`` of the synthetic photos (a ``datagen`` subject at ``SIZE``
    px: mesh and true maps) of the face model ``model``."""
    from datagen.default_faces import FaceGenerator

    return FaceGenerator(SIZE, model).generate(np.random.default_rng(seed)).subject


def synthetic_photos(folder: Path) -> dict[str, np.ndarray]:
    """Render the synthetic photos into ``folder`` (PNG) once; -> {stem: true albedo sRGB}."""
    from datagen.camera import render_camera
    from datagen.default_faces import skin_maps
    from datagen.face_model import FaceModel
    from envmaps import DEFAULT_FOLDER, normalise_exposure, read_envmap
    from uvmaps.conventions import linear_to_srgb
    from uvmaps.image_io import write_png

    model = FaceModel.default()
    folder.mkdir(parents=True, exist_ok=True)
    truth = {}
    for seed, yaw, env_name in CASES:
        stem = f"seed{seed}_yaw{yaw}_{env_name}"
        subject = synthetic_subject(seed, model)
        mesh, maps = subject.mesh, skin_maps(subject)
        truth[stem] = linear_to_srgb(np.clip(subject.diffuse_albedo, 0, 1))
        path = folder / f"{stem}.png"
        if path.exists():
            continue
        env = normalise_exposure(read_envmap(DEFAULT_FOLDER / f"{env_name}.exr"))
        camera = synthetic_camera(mesh, model, yaw)
        render = render_camera(mesh, maps, env, camera, spp=32, max_depth=2)
        write_png(path, np.clip(linear_to_srgb(np.clip(render.image, 0, None)), 0, 1))
    return truth


def main() -> None:
    import torch

    from datagen.face_detect import DlibDetector, FaceEmbedder
    from evaluation.identity import identity_rows
    from evaluation.metrics import psnr_gain_invariant, psnr_region
    from relightify.model import DEFAULT_CHECKPOINT, LatentModel
    from relightify.reconstruct.pipeline import ReconstructConfig, reconstruct
    from uvmaps.conventions import linear_to_srgb
    from uvmaps.image_io import read_exr, read_png

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("experiments/albedo_detail_sigma_clip"))
    parser.add_argument("--work", type=Path, default=Path("out/albedo_detail"))
    parser.add_argument("--photos", type=Path, nargs="+", action="extend", required=True,
                        help="the real photos (astronaut, grace_hopper)")  # fmt: skip
    parser.add_argument("--checkpoint", type=Path, default=None)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--only", nargs="+", default=None, metavar="LABEL",
                        help="run these settings (labels of SETTINGS) instead of the first "
                        f"{FIRST}")  # fmt: skip
    args = parser.parse_args()
    labels = {s[0] for s in SETTINGS}
    unknown = sorted(set(args.only or ()) - labels)
    if unknown:
        parser.error(f"--only: unknown settings {unknown}; known: {[s[0] for s in SETTINGS]}")
    settings = [s for s in SETTINGS if s[0] in args.only] if args.only else SETTINGS[:FIRST]
    torch.set_num_threads(args.threads)
    truth = synthetic_photos(args.work / "synthetic_photos")
    model = LatentModel.from_checkpoint(args.checkpoint or DEFAULT_CHECKPOINT).eval()
    detector = DlibDetector()
    embedder = FaceEmbedder(detector)
    # The detail changes the export only: each photo is completed once, for every setting.
    import relightify.reconstruct.maps as maps

    completions: dict[bytes, np.ndarray] = {}
    complete_maps = maps.complete_maps

    def complete_once(model, partial, known, layout, cfg):
        key = partial.tobytes() + known.tobytes()
        if key not in completions:
            completions[key] = complete_maps(model, partial, known, layout, cfg)
        return completions[key]

    maps.complete_maps = complete_once
    photos = [*sorted((args.work / "synthetic_photos").glob("*.png")), *args.photos]
    base = ReconstructConfig(checkpoint=args.checkpoint, turntable_frames=0, overwrite=True,
                             threads=args.threads)  # fmt: skip
    rows = []
    for label, sigma, clip, delight in settings:
        cfg = replace(base, albedo_detail=sigma is not None, albedo_detail_sigma=sigma or 0.5,
                      albedo_detail_clip=clip, albedo_delight=delight)  # fmt: skip
        out = args.work / ("sigma_" + label.replace(", ", "_").replace(" ", ""))
        if out.exists():
            shutil.rmtree(out)
        t0 = time.perf_counter()
        summary = reconstruct(photos, out, cfg, model=model, detector=detector, progress=False)
        print(f"{label}: {len(summary.written)} faces in {time.perf_counter() - t0:.0f} s; "
              f"failed: {sorted(summary.failed)}")  # fmt: skip
        for result in summary.written:
            name = result.folder.name
            row = {"setting": label, "photo": name}
            if name in truth:
                known = read_png(result.folder / "known_mask.png")
                known = (known if known.ndim == 2 else known[..., 0]) > 0.5
                albedo = linear_to_srgb(np.clip(read_exr(result.folder / "diffuse_albedo.exr"),
                                                0, 1))  # fmt: skip
                row["albedo_psnr"] = psnr_region(albedo, truth[name], known)
                row["albedo_psnr_per_channel_gain"] = psnr_gain_invariant(
                    albedo, truth[name], known, per_channel=True)  # fmt: skip
            else:
                relit = [r for r in identity_rows(result.folder, embedder) if r.view == "relit"]
                row["relit_identity"] = relit[0].distance
            rows.append(row)
            print(row)
    args.out.mkdir(parents=True, exist_ok=True)
    keys = ["setting", "photo", "albedo_psnr", "albedo_psnr_per_channel_gain", "relit_identity"]
    with open(args.out / "sweep.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=keys)
        writer.writeheader()
        writer.writerows(rows)
    real = [p.stem for p in args.photos]
    lines = ["| sigma (model texels) | synthetic Ad PSNR | ... up to a gain per channel | "
             + " | ".join(f"relit identity, {r}" for r in real) + " |",
             "|---|---|---|" + "---|" * len(real)]  # fmt: skip
    summary_rows = []
    for label, *_ in settings:
        sel = [r for r in rows if r["setting"] == label]
        syn = [r for r in sel if "albedo_psnr" in r]
        ids = {r["photo"]: r.get("relit_identity", float("nan")) for r in sel}
        entry = (label, np.mean([r["albedo_psnr"] for r in syn]),
                 np.mean([r["albedo_psnr_per_channel_gain"] for r in syn]),
                 [ids.get(r, float("nan")) for r in real])  # fmt: skip
        summary_rows.append(entry)
        lines.append(
            f"| {label} | {entry[1]:.2f} | {entry[2]:.2f} | "
            + " | ".join(f"{d:.3f}" for d in entry[3])
            + " |"
        )
    n_syn = len({r["photo"] for r in rows if "albedo_psnr" in r})
    (args.out / "sweep.md").write_text(
        f"# Albedo detail from the photo ({n_syn} synthetic photos, {len(real)} real)\n\n"
        + "\n".join(lines) + "\n\n" + json.dumps({"command": "python -m "
        "experiments.albedo_detail_sigma_clip.sweep "
        + " ".join(f"--photos {p}" for p in args.photos)
        + ("" if args.only is None else " --only " + " ".join(f"'{x}'" for x in args.only))
        + f" --out {args.out}"}) + "\n"
    )  # fmt: skip
    print("\n".join(lines))
    _plot(summary_rows, real, args.out / "sweep.png")


def _plot(summary_rows, real: list[str], path: Path) -> None:
    """The trade-off: synthetic albedo accuracy against relit identity, one point a setting."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    markers = "os^v"
    for i, name in enumerate(real):
        x = [r[2] for r in summary_rows]
        y = [r[3][i] for r in summary_rows]
        ax.plot(x, y, markers[i % 4], label=name)
        for label, xi, yi in zip([r[0] for r in summary_rows], x, y, strict=True):
            ax.annotate(label, (xi, yi), fontsize=7, xytext=(3, 3), textcoords="offset points")
    ax.axhline(0.6, color="k", ls="--", lw=1, label="dlib same-person threshold")
    ax.set_xlabel("synthetic diffuse albedo PSNR up to a gain per channel (dB), higher is better")
    ax.set_ylabel("relit render identity distance, lower is better")
    ax.set_title("--albedo-detail-sigma [clip] [SH de-lighting]", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


if __name__ == "__main__":
    main()
