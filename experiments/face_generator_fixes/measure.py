"""Figures of the three fixes to the face generator (this folder's README), at 64 texels.

Run from a checkout's root: ``python -m experiments.face_generator_fixes.measure``; the
"before" figures are the same code run on the commit before the fixes (then without the hair
cover).
"""

from __future__ import annotations

import json

import numpy as np

from datagen.default_faces import FaceGenerator
from datagen.face_layout import face_regions
from datagen.face_model import FaceModel
from datagen.skin_spectral import SkinTone, linear_srgb_to_lab, melanin_for_ita
from datagen.skin_tone import match_skin_tone
from datagen.uv_raster import rasterize_uv

RES = 64


def main() -> None:
    gen = FaceGenerator(RES)
    reg = face_regions(gen.layout, RES)
    lips = reg["lips"] > 0.5
    brows = reg["brows"] > 0.5
    eye_ring = (reg["eye_surround"] > 0.3) & (reg["brows"] < 0.2) & (reg["eyes"] < 0.2)
    skin = (reg["skin"] > 0.5) & (reg["beard"] < 0.2) & (reg["cheeks"] < 0.3)
    skin &= (reg["eye_surround"] < 0.2) & (reg["nose"] < 0.2)
    light = SkinTone(float(melanin_for_ita(60.0, 0.02)), 0.02)

    contrast, hair_lab, brow_lab = [], [], []
    for i in range(24):
        face = gen.generate(np.random.default_rng([7, i]))
        lab = linear_srgb_to_lab(face.subject.diffuse_albedo)
        s = lab[skin].mean(0)
        contrast.append([np.linalg.norm(lab[m].mean(0) - s) for m in (lips, brows, eye_ring)])
        if face.reflectance.params.target_ita < -20:  # dark subjects re-toned to ITA 60
            covered = rasterize_uv(face.subject.mesh, RES).covered
            hair = getattr(face.reflectance, "hair_cover", None)
            extra = {} if hair is None else {"hair": hair}
            out = linear_srgb_to_lab(
                match_skin_tone(face.subject.diffuse_albedo, covered, light, **extra).albedo
            )
            brow_lab.append(out[brows].mean(0))
            # hair-dominated texels: the brows' cores and stubble dots (as the generator drew them)
            dots = (reg["beard"] > 0.5) & (lab[..., 0] < np.median(lab[skin][:, 0]) - 8)
            dark = covered & ((reg["brows"] > 0.8) | dots)
            hair_lab.append(out[dark])

    mask = FaceModel.default().face_mask_texture(RES)
    cols = np.flatnonzero(mask[:32].any(0))[3:-3]
    top = np.array([np.argmax(mask[:, c]) for c in cols])
    c = np.array(contrast)
    figures = {
        "lab_dE_vs_skin_at_64_median_lips_brows_eye_surround": np.median(c, 0).round(1).tolist(),
        "lab_dE_vs_skin_at_64_min_lips_brows_eye_surround": c.min(0).round(1).tolist(),
        "retoned_dark_to_ita60_brow_mean_Lab": np.mean(brow_lab, 0).round(1).tolist(),
        "retoned_dark_to_ita60_hair_texels_median_Lab": np.median(np.concatenate(hair_lab), 0)
        .round(1)
        .tolist(),
        "face_mask_64_top_edge_total_variation_rows": int(np.abs(np.diff(top)).sum()),
        "face_mask_64_texels": int(mask.sum()),
    }
    print(json.dumps(figures, indent=1))


if __name__ == "__main__":
    main()
