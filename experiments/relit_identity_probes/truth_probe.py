"""How far from its photo is a relit render of the *true* face? A reference for goal 4c.

Goal 4c asks dlib's identity distance between a photo and ``render_relit.png`` (the
reconstruction under ``studio_3point``) to be under 0.6. On a real photo the truth is unknown;
on the synthetic photos of ``experiments.albedo_detail_sigma_clip.sweep`` (two generated faces,
yaw 0 and 30, under ``overcast_01`` and ``interior_warm_01``) it is known, so the same distance
can be measured for renders that no reconstruction error enters:

- ``truth relit``: the true mesh and 512 px maps under ``studio_3point`` from the photo's own
  camera, rendered as ``render_relit.png`` is (``relit_render``'s path tracer, exposure and
  encoding, ``render_spp`` samples per pixel, composited over the photo);
- ``truth, other photo light``: the other synthetic photo of the same face and yaw (the other
  shipped map): a relighting between two photo lights;
- ``reconstruction input view`` and ``reconstruction relit``: ``render_input_view.png`` and
  ``render_relit.png`` of that photo's reconstruction, the relit one for each ``--settings``
  folder of the sweep under ``--work`` (``sigma_0.5_SH``: sigma 0.5, clip 2, the SH
  de-lighting; ``sigma_2_clip8_SH``: sigma 2, clip 8);
- ``other face``: the photo of the other generated face at the same yaw and light, how far
  apart dlib puts two different synthetic people.

    .venv/bin/python -m experiments.relit_identity_probes.truth_probe --work out/albedo_detail \\
        --out experiments/relit_identity_probes

Needs the sweep's synthetic photos and those settings' reconstructions in ``--work`` (run
``experiments.albedo_detail_sigma_clip.sweep`` first, with
``--only "0.5, SH" "2, clip 8, SH"``). Writes
``truth_probe.md`` and ``truth_probe.csv``."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from experiments.albedo_detail_sigma_clip.sweep import CASES, synthetic_camera, synthetic_subject
from experiments.relit_identity_probes.diagnose import identity_distance, write_rows

SETTINGS = ["sigma_0.5_SH", "sigma_2_clip8_SH"]
"""The sweep's folders of the ``--albedo-detail`` settings compared by default."""


def truth_relit(subject, model, yaw: float, photo: np.ndarray, envmap: str, spp: int):
    """The generated ``subject`` (``synthetic_subject``) with its true maps under ``envmap``
    from the synthetic camera at ``yaw``, rendered and composited over ``photo`` as
    ``render_relit.png`` is: (H, W, 3) in [0, 1]."""
    from relightify.reconstruct.views import relit_render
    from uvmaps.conventions import encode_normals, linear_to_srgb

    maps = {
        "diffuse_albedo": linear_to_srgb(np.clip(subject.diffuse_albedo, 0.0, 1.0)),
        "specular_albedo": subject.specular_albedo,
        "normals": encode_normals(subject.normals),
    }
    camera = synthetic_camera(subject.mesh, model, yaw)
    return relit_render(subject.mesh, maps, camera, envmap, spp, photo)


def main() -> None:
    from datagen.face_detect import FaceEmbedder
    from datagen.face_model import FaceModel
    from relightify.reconstruct.pipeline import ReconstructConfig
    from uvmaps.image_io import read_png, write_png

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--work", type=Path, default=Path("out/albedo_detail"))
    parser.add_argument("--out", type=Path, default=Path("experiments/relit_identity_probes"))
    parser.add_argument("--settings", nargs="+", default=SETTINGS, metavar="FOLDER")
    args = parser.parse_args()
    defaults = ReconstructConfig()
    photos_dir = args.work / "synthetic_photos"
    stems = {(seed, yaw, env): f"seed{seed}_yaw{yaw}_{env}" for seed, yaw, env in CASES}
    missing = [p for s in stems.values()
               for p in (photos_dir / f"{s}.png",
                         *(args.work / f / s / "render_relit.png" for f in args.settings))
               if not p.is_file()]  # fmt: skip
    if missing:
        parser.error(
            f"missing {missing[:3]}...: run experiments.albedo_detail_sigma_clip.sweep first"
        )
    embedder = FaceEmbedder()
    photos = {k: read_png(photos_dir / f"{s}.png")[..., :3] for k, s in stems.items()}
    refs = {}
    for k, image in photos.items():
        d = embedder.embed((np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8))
        if d is None:
            parser.error(f"{stems[k]}: dlib finds no face in the photo")
        refs[k] = d
    renders = args.work / "truth_relit"
    renders.mkdir(parents=True, exist_ok=True)
    rows = []
    seeds = sorted({c[0] for c in CASES})
    envs = sorted({c[2] for c in CASES})
    model = FaceModel.default()
    subjects = {seed: synthetic_subject(seed, model) for seed in seeds}
    for (seed, yaw, env), stem in stems.items():
        t0 = time.perf_counter()
        relit = truth_relit(subjects[seed], model, yaw, photos[(seed, yaw, env)],
                            defaults.relight_envmap, defaults.render_spp)  # fmt: skip
        seconds = time.perf_counter() - t0
        write_png(renders / f"{stem}.png", relit)
        other_env = next(e for e in envs if e != env)
        other_seed = next(s for s in seeds if s != seed)
        ref = refs[(seed, yaw, env)]

        def dist(image: np.ndarray, ref=ref) -> float:
            return round(identity_distance(embedder, image, ref), 3)

        rows.append({
            "photo": stem,
            "truth relit": dist(relit),
            "truth, other photo light": dist(photos[(seed, yaw, other_env)]),
            "reconstruction input view": dist(read_png(
                args.work / args.settings[0] / stem / "render_input_view.png")[..., :3]),
            **{f"reconstruction relit, {f}": dist(read_png(
                args.work / f / stem / "render_relit.png")[..., :3]) for f in args.settings},
            "other face": dist(photos[(other_seed, yaw, env)]),
            "render seconds": round(seconds, 1),
        })  # fmt: skip
        print(rows[-1], flush=True)
    lines = write_rows(rows, args.out / "truth_probe.csv")
    keys = [k for k in rows[0] if k not in ("photo", "render seconds")]
    means = {k: float(np.nanmean([r[k] for r in rows])) for k in keys}
    lines += ["| mean | " + " | ".join(f"{means[k]:.3f}" for k in keys) + " | |"]
    text = (f"# A relit render of the true face against its photo ({len(rows)} synthetic photos)"
            "\n\ndlib L2 distance to the photo (under 0.6: the same person); relit under "
            f"`{defaults.relight_envmap}` at {defaults.render_spp} spp.\n\n" + "\n".join(lines)
            + "\n\n    python -m experiments.relit_identity_probes.truth_probe --work "
            + str(args.work)
            + " --out " + str(args.out) + " --settings " + " ".join(args.settings)
            + "\n")  # fmt: skip
    (args.out / "truth_probe.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
