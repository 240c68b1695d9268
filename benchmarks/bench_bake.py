"""UV bake throughput against Mitsuba's own camera render of the same scene.

Both render the same face scene (mesh, maps, environment, path tracer, depth); the camera
image is sized so that the face covers about as many pixels as it has texels, and both use
the same samples per covered pixel / texel. Samples per second count only samples that land on
the face (covered pixels, face texels). Each is run once to compile its kernels, then timed
(best of ``--repeat``) after ``dr.sync_thread()``.

    python benchmarks/bench_bake.py            # 256x256 maps, 64 spp, depth 4
    python benchmarks/bench_bake.py --res 128 --spp 16

Peak memory of the bake is measured in a fresh subprocess (its peak RSS, VmHWM), beside the
peak of the same process without the bake (imports, face generation).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from datagen.camera import Camera, render_camera
from datagen.default_faces import FaceGenerator, skin_maps
from datagen.mesh import MeshData, uv_sphere
from datagen.uv_bake import BakeSettings, SkinMaps, build_face_scene, render_uv
from datagen.uv_raster import rasterize_uv
from envmaps.io import list_envmaps, read_envmap
from mitsuba_backend import load_mitsuba

ROOT = Path(__file__).resolve().parents[1]


def bench_subject(res: int, kind: str = "face") -> tuple[str, MeshData, SkinMaps]:
    """The default face (model + generated maps), or a textured sphere."""
    if kind == "face":
        face = FaceGenerator(res).generate(np.random.default_rng(0))
        return "default face", face.subject.mesh, skin_maps(face.subject)
    maps = SkinMaps.constant(res, (0.6, 0.45, 0.35), specular=0.3)
    return "uv sphere", uv_sphere(0.1, 64, 128), maps


def _time(fn, repeat: int) -> float:
    import drjit as dr

    fn()  # compile
    best = np.inf
    for _ in range(repeat):
        dr.sync_thread()
        t0 = time.perf_counter()
        fn()
        dr.sync_thread()
        best = min(best, time.perf_counter() - t0)
    return best


def camera_for(mesh: MeshData, n_texels: int) -> Camera:
    """A frontal camera whose image the mesh covers with about ``n_texels`` pixels."""
    centre = mesh.vertices.mean(0)
    size = float(np.ptp(mesh.vertices, 0).max())
    eye = centre + np.array([0.0, 0.0, 3.0 * size])
    probe = Camera.look_at(tuple(eye), tuple(centre), fov_x_deg=25.0, width=128, height=128)
    mi = load_mitsuba()
    from datagen.camera import ray_buffers
    from datagen.scene import mitsuba_mesh

    scene = mi.load_dict({"type": "scene", "m": mitsuba_mesh(mi, mesh), "s": probe.sensor(1)})
    covered = (ray_buffers(mi, scene, probe)[0] >= 0).mean()
    side = round(np.sqrt(n_texels / max(covered, 1e-6)))
    return Camera.look_at(tuple(eye), tuple(centre), fov_x_deg=25.0, width=side, height=side)


def peak_rss_mb(res: int, spp: int, depth: int, kind: str, bake: bool) -> float:
    code = (
        "import sys; sys.path.insert(0, {root!r}); import numpy as np;"
        "from benchmarks.bench_bake import bench_subject, first_envmap;"
        "from datagen.uv_bake import BakeSettings, render_uv;"
        "_, mesh, maps = bench_subject({res}, {kind!r});"
        "env = first_envmap();"
        "{call}"
        # VmHWM, not ru_maxrss: Linux carries ru_maxrss over from the forking parent.
        "hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0];"
        "print(int(hwm.split()[1]) / 1024)"
    ).format(
        root=str(ROOT),
        res=res,
        kind=kind,
        call=(
            f"render_uv(mesh, maps, env, settings=BakeSettings(spp={spp}, max_depth={depth}));"
            if bake
            else ""
        ),
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout.strip().splitlines()[-1])


def first_envmap() -> np.ndarray:
    return read_envmap(list_envmaps(ROOT / "envmaps")[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--res", type=int, default=256)
    parser.add_argument("--spp", type=int, default=64)
    parser.add_argument("--depth", type=int, default=4)
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--subject", choices=["face", "sphere"], default="face")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    args = parser.parse_args()

    mi = load_mitsuba()
    name, mesh, maps = bench_subject(args.res, args.subject)
    env = first_envmap()
    raster = rasterize_uv(mesh, args.res)
    n_texels = int(raster.face_mask.sum())
    cam = camera_for(mesh, n_texels)
    settings = BakeSettings(spp=args.spp, max_depth=args.depth)

    t_bake = _time(
        lambda: render_uv(mesh, maps, env, settings=settings, raster=raster), args.repeat
    )
    scene = build_face_scene(
        mi, mesh, maps, raster, env, 0.0, 1.0, args.depth, 0.35, cam.sensor(args.spp)
    )
    t_cam = _time(lambda: mi.render(scene, spp=args.spp), args.repeat)
    covered = int(render_camera(mesh, maps, env, cam, spp=1).covered.sum())

    bake_rate = n_texels * args.spp / t_bake
    cam_rate = covered * args.spp / t_cam
    rss_bake = peak_rss_mb(args.res, args.spp, args.depth, args.subject, bake=True)
    rss_base = peak_rss_mb(args.res, args.spp, args.depth, args.subject, bake=False)
    figures = {
        "subject": name,
        "variant": mi.variant(),
        "res": args.res,
        "spp": args.spp,
        "max_depth": args.depth,
        "face_texels": n_texels,
        "camera_pixels_covered": covered,
        "camera_size": cam.width,
        "bake_seconds": round(t_bake, 3),
        "camera_seconds": round(t_cam, 3),
        "bake_msamples_per_s": round(bake_rate / 1e6, 3),
        "camera_msamples_per_s": round(cam_rate / 1e6, 3),
        "ratio_bake_over_camera": round(bake_rate / cam_rate, 3),
        "peak_rss_mb_bake": round(rss_bake, 1),
        "peak_rss_mb_imports_only": round(rss_base, 1),
    }
    for key, value in figures.items():
        print(f"{key:>28}: {value}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2))


if __name__ == "__main__":
    main()
