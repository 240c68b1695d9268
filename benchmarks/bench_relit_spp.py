"""Cost and noise of the reconstruction's relit render by samples per pixel, in one process.

``relightify.reconstruct`` path-traces ``render_relit.png`` (the photo's size) and the two
relit thumbnails of ``preview.png`` (256 px) at ``--render-spp``. On a generated face of the
default model (``datagen.default_faces``, its face submesh and true maps) under
``studio_3point``, seen from 0.6 m by a ``--size`` px camera, for each spp of ``--spp``: the
median wall time of ``datagen.camera.render_camera`` over ``--repeats`` (the spp values
alternating, after one untimed warm-up render that compiles the kernels), its ratio to the
first spp's, and the Monte Carlo noise: the RMS difference over the covered pixels between
renders of seeds 0 and 1, camera-encoded as the written PNGs are (it falls as 1 / sqrt(spp)
for an unbiased estimator: a quarter of the samples' noise doubles).

    python benchmarks/bench_relit_spp.py --spp 32 128
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--spp", type=int, nargs="+", default=[32, 128])
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    import mitsuba_backend

    mitsuba_backend.load_mitsuba()
    from datagen.camera import Camera, render_camera
    from datagen.default_faces import FaceGenerator, skin_maps
    from datagen.face_model import FaceModel
    from envmaps import DEFAULT_FOLDER, normalise_exposure, read_envmap
    from relightify.reconstruct.texels import face_submesh
    from uvmaps.conventions import camera_encode

    model = FaceModel.default()
    subject = FaceGenerator(256, model).generate(np.random.default_rng(0)).subject
    mesh, maps = face_submesh(subject.mesh), skin_maps(subject)
    env = normalise_exposure(read_envmap(DEFAULT_FOLDER / "studio_3point.exr"))
    centre = mesh.vertices.mean(0)
    camera = Camera.look_at(tuple(centre + np.array([0.0, 0.0, 0.6])), tuple(centre),
                            fov_x_deg=28.0, width=args.size, height=args.size)  # fmt: skip

    def render(spp: int, seed: int = 0):
        return render_camera(mesh, maps, env, camera, spp=spp, seed=seed)

    render(args.spp[0])  # warm-up: kernel compilation
    times: dict[int, list[float]] = {s: [] for s in args.spp}
    for _ in range(args.repeats):
        for spp in args.spp:
            t0 = time.perf_counter()
            render(spp)
            times[spp].append(time.perf_counter() - t0)
    base = statistics.median(times[args.spp[0]])
    print(f"{args.size}x{args.size} px, default face, studio_3point, median of {args.repeats}")
    print("  spp   seconds   ratio   RMS noise (seed 0 vs 1, encoded)")
    for spp in args.spp:
        a, b = render(spp, 0), render(spp, 1)
        covered = a.covered
        diff = camera_encode(a.image)[covered] - camera_encode(b.image)[covered]
        noise = float(np.sqrt(np.mean(diff**2) / 2))  # one render's noise: half the difference's
        median = statistics.median(times[spp])
        print(f"{spp:5d}  {median:8.2f}  {median / base:6.2f}   {noise:.4f}")


if __name__ == "__main__":
    main()
