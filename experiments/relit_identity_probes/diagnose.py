"""What keeps ``render_relit.png`` from looking like the photo's person (issue 13, goal 4c)?

For each reconstruction folder (``relightify.reconstruct``), the relit render is made again
from the folder's own files (``mesh.obj``, the map PNGs, the fitted camera of ``fit.json``,
the photo; ``relightify.reconstruct.views.relit_render``, the environment map and samples
per pixel of ``render_relit.png``) with one thing changed at a time, and each render's dlib
identity distance to the photo is measured (``datagen.face_detect.FaceEmbedder``, L2; under
0.6 is the same person):

- ``as exported``: nothing changed (the check that the re-render is the written one);
- ``no specular``: the specular albedo set to 0;
- ``flat normal map``: the normal map set to the surface normal (only the mesh's shape left);
- ``photo texture as albedo``: the diffuse albedo replaced by the exported texture, the photo's
  own colours with its shading in them: how far a relit render gets when the albedo carries
  all of the photo, shading and all (not a valid albedo: a bound);
- the same with no specular.

    .venv/bin/python -m experiments.relit_identity_probes.diagnose \\
        --reconstructions DIR [DIR ...] --out experiments/relit_identity_probes

Writes ``diagnose.csv``, ``table.md`` and ``config.json`` (the command)."""

from __future__ import annotations

import argparse
import csv
import json
import math
from pathlib import Path

import numpy as np

VARIANTS = ("as exported", "no specular", "flat normal map", "photo texture as albedo",
            "photo texture as albedo, no specular")  # fmt: skip
MAPS = ("texture", "diffuse_albedo", "specular_albedo", "normals")


def load_reconstruction(folder: Path):
    """-> (fit.json dict, Camera, MeshData, {map: (R, R, C) in [0, 1]}, photo (H, W, 3) [0, 1])."""
    import trimesh

    from datagen.camera import Camera
    from datagen.mesh import MeshData
    from evaluation.identity import photo_of, read_rgb
    from uvmaps.image_io import read_png

    fit = json.loads((folder / "fit.json").read_text())
    c = fit["fit"]["camera"]
    camera = Camera(np.array(c["K"]), np.array(c["R"]), np.array(c["t"]), c["width"], c["height"])
    tm = trimesh.load(folder / "mesh.obj", process=False, force="mesh")
    mesh = MeshData(np.asarray(tm.vertices), np.asarray(tm.faces), np.asarray(tm.visual.uv))
    maps = {}
    for name in MAPS:
        image = read_png(folder / f"{name}.png")
        maps[name] = image if image.ndim == 3 else image[..., None]
    photo = read_rgb(photo_of(folder)).astype(np.float32) / 255.0
    return fit, camera, mesh, maps, photo


def identity_distance(embedder, image: np.ndarray, reference: np.ndarray) -> float:
    """dlib's L2 distance of ``image`` ((H, W, 3) in [0, 1]) to the ``reference`` descriptor;
    NaN where no face is found."""
    d = embedder.embed((np.clip(image, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8))
    return math.nan if d is None else float(np.linalg.norm(d - reference))


def write_rows(rows: list[dict], csv_path: Path) -> list[str]:
    """``rows`` to ``csv_path`` (the union of their keys, in order; empty where a row has
    none) -> the same as Markdown table lines."""
    fields = list(dict.fromkeys(k for r in rows for k in r))
    csv_path.parent.mkdir(parents=True, exist_ok=True)
    with open(csv_path, "w", newline="") as f:
        writer = csv.DictWriter(f, fields, restval="")
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| " + " | ".join(fields) + " |", "|" + "---|" * len(fields)]
    return lines + ["| " + " | ".join(str(r.get(k, "")) for k in fields) + " |" for r in rows]


def variant_maps(maps: dict, variant: str) -> dict:
    """The exported maps with ``variant``'s change."""
    out = dict(maps)
    if "no specular" in variant:
        out["specular_albedo"] = np.zeros_like(maps["specular_albedo"])
    if variant == "flat normal map":
        flat = np.array([0.5, 0.5, 1.0], np.float32)  # (0, 0, 1) encoded
        out["normals"] = np.broadcast_to(flat, maps["normals"].shape).copy()
    if variant.startswith("photo texture as albedo"):
        out["diffuse_albedo"] = maps["texture"]
    return out


def main() -> None:
    from datagen.face_detect import FaceEmbedder
    from evaluation.identity import read_rgb
    from relightify.reconstruct.pipeline import ReconstructConfig
    from relightify.reconstruct.views import relit_render

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--reconstructions", type=Path, nargs="+", required=True)
    parser.add_argument("--out", type=Path, default=Path("experiments/relit_identity_probes"))
    args = parser.parse_args()
    defaults = ReconstructConfig()
    embedder = FaceEmbedder()

    rows = []
    for folder in args.reconstructions:
        _, camera, mesh, maps, photo = load_reconstruction(folder)
        reference = embedder.embed((photo * 255.0 + 0.5).astype(np.uint8))
        if reference is None:
            raise SystemExit(f"{folder}: dlib finds no face in the photo")
        written = identity_distance(embedder, read_rgb(folder / "render_relit.png") / 255.0,
                                    reference)  # fmt: skip
        row = {"reconstruction": folder.name, "render_relit.png": round(written, 3)}
        for variant in VARIANTS:
            image = relit_render(mesh, variant_maps(maps, variant), camera,
                                 defaults.relight_envmap, defaults.render_spp, photo)  # fmt: skip
            row[variant] = round(identity_distance(embedder, image, reference), 3)
            print(folder.name, variant, row[variant], flush=True)
        rows.append(row)

    lines = write_rows(rows, args.out / "diagnose.csv")
    command = "python -m experiments.relit_identity_probes.diagnose --reconstructions " + " ".join(
        str(f) for f in args.reconstructions
    )
    (args.out / "config.json").write_text(json.dumps({"command": command}, indent=1) + "\n")
    (args.out / "table.md").write_text(
        "# The relit render's identity distance, one change at a time\n\n"
        f"`{defaults.relight_envmap}`, {defaults.render_spp} spp, dlib L2 to the photo "
        "(under 0.6: the same person).\n\n" + "\n".join(lines) + "\n"
    )


if __name__ == "__main__":
    main()
