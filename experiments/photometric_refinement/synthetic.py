"""Refinement on synthetic photos of known faces and poses: pose and landmark error with and
without ``relightify.reconstruct.refine`` (a face of ``datagen.default_faces`` at the cameras of
tests/test_reconstruct_fit.py, path-traced by ``datagen.camera.render_camera`` under
``overcast_01`` or ``interior_warm_01``, landmarks from dlib).

    OPENBLAS_NUM_THREADS=1 .venv/bin/python -m experiments.photometric_refinement.synthetic \
        --out experiments/photometric_refinement

Writes ``synthetic.csv`` and ``synthetic.md`` (one row per photo x method)."""

from __future__ import annotations

import argparse
import csv
import time
from pathlib import Path

import numpy as np

from datagen.camera import Camera, render_camera
from datagen.default_faces import FaceGenerator, skin_maps
from datagen.face_detect import LandmarkError, detect_landmarks
from datagen.face_model import FaceModel
from envmaps import DEFAULT_FOLDER, read_envmap
from relightify.reconstruct.fit import fit_landmarks, overlay_error
from relightify.reconstruct.refine import RefineConfig, refine_fit
from uvmaps.conventions import linear_to_srgb

CASES = [(seed, yaw, pitch, env) for seed in (3, 5) for yaw, pitch in ((0, 0), (30, 10), (-45, 0))
         for env in ("overcast_01", "interior_warm_01")]  # fmt: skip
SIZE = 256


def orbit_camera(target: np.ndarray, yaw: float, pitch: float) -> Camera:
    """A camera 0.6 m from ``target`` at azimuth ``yaw`` (towards +x) and elevation ``pitch``,
    30 degrees across, ``SIZE`` pixels square."""
    a, b = np.radians(yaw), np.radians(pitch)
    eye = target + 0.6 * np.array([np.sin(a) * np.cos(b), np.sin(b), np.cos(a) * np.cos(b)])
    return Camera.look_at(tuple(eye), tuple(target), fov_x_deg=30, width=SIZE, height=SIZE)


def rotation_error_deg(R: np.ndarray, truth: np.ndarray) -> float:
    c = np.clip((np.trace(R @ truth.T) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.degrees(np.arccos(c)))


def main() -> None:
    import torch

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("experiments/photometric_refinement"))
    args = parser.parse_args()
    torch.set_num_threads(1)
    model = FaceModel.default()
    rows = []
    for seed, yaw, pitch, env_name in CASES:
        face = FaceGenerator(64, model).generate(np.random.default_rng(seed))
        mesh, maps = face.subject.mesh, skin_maps(face.subject)
        env = read_envmap(DEFAULT_FOLDER / f"{env_name}.exr")
        camera = orbit_camera(mesh.vertices[model.landmark_vertices].mean(0), yaw, pitch)
        render = render_camera(mesh, maps, env, camera, spp=16, max_depth=2)
        photo = np.round(255 * np.clip(linear_to_srgb(np.clip(render.image, 0, None)), 0, 1))
        try:
            landmarks, _ = detect_landmarks(photo.astype(np.uint8))
        except LandmarkError as err:
            print(f"seed {seed} yaw {yaw} pitch {pitch} {env_name}: skipped ({err})")
            continue
        t0 = time.perf_counter()
        fit = fit_landmarks(model, landmarks, SIZE, SIZE)
        fit_s = time.perf_counter() - t0
        ref = refine_fit(model, fit, photo / 255.0, landmarks, RefineConfig())
        for method, result, seconds in (("landmarks", fit, fit_s), ("refine", ref.refined,
                                        ref.seconds), ("refine, with rejection", ref.fit,
                                        ref.seconds)):  # fmt: skip
            rows.append({
                "seed": seed, "yaw": yaw, "pitch": pitch, "env": env_name, "method": method,
                "rotation_error_deg": rotation_error_deg(result.camera.R, camera.R),
                "yaw_error_deg": abs(result.yaw - yaw),
                "pitch_error_deg": abs(result.pitch - pitch),
                "landmark_error_px": result.landmark_error_px,
                "overlay_error_px": overlay_error(model, result, mesh.vertices, camera),
                "photometric_rms": ref.photometric_rms_after if result is ref.refined
                else ref.photometric_rms_before,
                "kept": ref.kept, "seconds": seconds,
            })  # fmt: skip
            print({k: round(v, 3) if isinstance(v, float) else v for k, v in rows[-1].items()})
    args.out.mkdir(parents=True, exist_ok=True)
    with open(args.out / "synthetic.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| method | rotation error (deg) | landmark error (px) | overlay error (px) | "
             "photometric RMS | kept | seconds |", "|---|---|---|---|---|---|---|"]  # fmt: skip
    for method in dict.fromkeys(r["method"] for r in rows):
        sel = [r for r in rows if r["method"] == method]
        mean = {k: np.mean([r[k] for r in sel]) for k in ("rotation_error_deg",
                "landmark_error_px", "overlay_error_px", "photometric_rms", "seconds")}  # fmt: skip
        kept = sum(r["kept"] for r in sel)
        lines.append(f"| {method} | {mean['rotation_error_deg']:.2f} | "
                     f"{mean['landmark_error_px']:.2f} | {mean['overlay_error_px']:.2f} | "
                     f"{mean['photometric_rms']:.4f} | {kept}/{len(sel)} | "
                     f"{mean['seconds']:.2f} |")  # fmt: skip
    (args.out / "synthetic.md").write_text(
        f"# Refinement on {len(CASES)} synthetic photos ({SIZE} px, dlib landmarks)\n\n"
        + "\n".join(lines)
        + "\n"
    )
    print("\n".join(lines))


if __name__ == "__main__":
    main()
