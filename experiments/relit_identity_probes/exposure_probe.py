"""Is the relit render's identity distance a matter of its exposure or its render noise?

For each reconstruction folder (``relightify.reconstruct``), the relit render is made again
from the folder's own files (``diagnose.load_reconstruction``) under each ``--envmaps`` map at
``render_relit.png``'s samples per pixel, and scored (dlib L2 to the photo, under 0.6 the same
person) three ways:

- ``as rendered``;
- ``exposure matched``: the face's pixels (where the fitted mesh covers the photo) scaled in
  linear light by one gain, so that their mean equals the photo's over the same pixels (the
  exposure a metering camera would pick);
- ``exposure and white balance matched``: one such gain per channel.

Then the default map at ``--spp`` samples per pixel (render noise), with the render's seconds.

    .venv/bin/python -m experiments.relit_identity_probes.exposure_probe \\
        --reconstructions DIR/astronaut DIR/grace_hopper --out experiments/relit_identity_probes

Writes ``exposure_probe.md`` and ``exposure_probe.csv``."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from experiments.relit_identity_probes.diagnose import (
    identity_distance,
    load_reconstruction,
    write_rows,
)


def matched(image: np.ndarray, photo: np.ndarray, covered: np.ndarray, per_channel: bool):
    """``image`` with its ``covered`` pixels scaled in linear light so that their mean (per
    channel or over all channels) equals ``photo``'s there."""
    from uvmaps.conventions import linear_to_srgb, srgb_to_linear

    lin, ref = srgb_to_linear(np.clip(image, 0, 1)), srgb_to_linear(np.clip(photo, 0, 1))
    axis = 0 if per_channel else None
    gain = ref[covered].mean(axis) / np.maximum(lin[covered].mean(axis), 1e-8)
    out = image.copy()
    out[covered] = linear_to_srgb(np.clip(lin[covered] * gain, 0.0, 1.0))
    return out, gain


def main() -> None:
    from datagen.face_detect import FaceEmbedder
    from relightify.reconstruct.pipeline import ReconstructConfig
    from relightify.reconstruct.views import geometry_buffers, relit_render

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reconstructions", type=Path, nargs="+", required=True)
    parser.add_argument("--envmaps", nargs="+",
                        default=["studio_3point", "studio_clamshell", "overcast_01"])  # fmt: skip
    parser.add_argument("--spp", type=int, nargs="+", default=[128, 512])
    parser.add_argument("--out", type=Path, default=Path("experiments/relit_identity_probes"))
    args = parser.parse_args()
    defaults = ReconstructConfig()
    embedder = FaceEmbedder()
    rows, noise = [], []
    for folder in args.reconstructions:
        _, camera, mesh, maps, photo = load_reconstruction(folder)
        reference = embedder.embed((photo * 255.0 + 0.5).astype(np.uint8))
        if reference is None:
            raise SystemExit(f"{folder}: dlib finds no face in the photo")
        covered = geometry_buffers(mesh, camera).triangle >= 0
        for env in args.envmaps:
            image = relit_render(mesh, maps, camera, env, defaults.render_spp, photo)
            one, gain = matched(image, photo, covered, per_channel=False)
            rgb, gains = matched(image, photo, covered, per_channel=True)
            rows.append({
                "reconstruction": folder.name, "envmap": env,
                "as rendered": round(identity_distance(embedder, image, reference), 3),
                "exposure matched": round(identity_distance(embedder, one, reference), 3),
                "exposure and white balance matched":
                    round(identity_distance(embedder, rgb, reference), 3),
                "gain": round(float(gain), 3),
                "gains RGB": " / ".join(f"{g:.2f}" for g in gains),
            })  # fmt: skip
            print(rows[-1], flush=True)
        for spp in [defaults.render_spp, *args.spp]:
            t0 = time.perf_counter()
            image = relit_render(mesh, maps, camera, defaults.relight_envmap, spp, photo)
            seconds = time.perf_counter() - t0
            noise.append(
                {
                    "reconstruction": folder.name,
                    "envmap": defaults.relight_envmap,
                    "spp": spp,
                    "seconds": round(seconds, 1),
                    "distance": round(identity_distance(embedder, image, reference), 3),
                }
            )
            print(noise[-1], flush=True)
    lines = write_rows(rows, args.out / "exposure_probe.csv")
    noise_lines = write_rows(noise, args.out / "exposure_probe_spp.csv")
    command = (
        "python -m experiments.relit_identity_probes.exposure_probe --reconstructions "
        + " ".join(str(f) for f in args.reconstructions)
    )
    (args.out / "exposure_probe.md").write_text(
        "# The relit render's identity distance: exposure, white balance, render noise\n\n"
        f"`{command}`; dlib L2 to the photo (under 0.6: the same person), "
        f"{defaults.render_spp} spp unless the second table says otherwise. A gain under 1: "
        "the render is brighter than the photo.\n\n"
        + "\n".join(lines)
        + "\n\n"
        + "\n".join(noise_lines)
        + "\n"
    )


if __name__ == "__main__":
    main()
