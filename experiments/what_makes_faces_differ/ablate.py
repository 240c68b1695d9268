"""Which parts of the face generator make the faces differ from their average?

    python -m experiments.what_makes_faces_differ.ablate \
        > experiments/what_makes_faces_differ/ablate.md

Faces of the embedded model at 64 texels, drawn from the dataset's face streams (the first 120
subjects of seed 0; the dataset's skin-tone augmentation with its own streams, matched to the
same face at the target tone), without rendering. The first 96 are the "train" faces whose
per-texel mean maps are the reference; the last 24 are scored with ``datagen.variety``'s
figures. Each row switches one part of the generator off (its parameters set to their neutral
values) and reports the figures; the first row is the generator as shipped.
"""

from __future__ import annotations

import copy
import dataclasses
import sys
from collections.abc import Callable

import numpy as np

from datagen.dataset.plan import FACE, SKIN, rng
from datagen.default_faces import FaceGenerator, GeneratedFace
from datagen.reflectance import ReflectanceParams, generate_reflectance, sample_params
from datagen.skin_tone import ToneReference, match_skin_tone, sample_target_tone
from datagen.variety import figures
from uvmaps.conventions import linear_to_srgb

N, TRAIN, RES = 120, 96, 64
Edit = Callable[[ReflectanceParams], ReflectanceParams]


def _flat(p: ReflectanceParams) -> ReflectanceParams:
    return dataclasses.replace(p, shape_detail=0.0, eye_bags=0.0)


def _no_lines(p: ReflectanceParams) -> ReflectanceParams:
    zero = dict.fromkeys(("forehead_lines", "frown_lines", "crows_feet", "nasolabial",
                          "marionette", "mentolabial"), 0.0)  # fmt: skip
    return dataclasses.replace(p, **zero)


ROWS: dict[str, tuple[Edit, bool]] = {
    "as shipped": (lambda p: p, True),
    "no skin-tone augmentation": (lambda p: p, False),
    "no blotches": (lambda p: dataclasses.replace(p, blotch=0.0, red_blotch=0.0), True),
    "no regional tone": (
        lambda p: dataclasses.replace(p, region_tone=(0.0,) * 5, region_red=(0.0,) * 5), True),
    "no beard": (lambda p: dataclasses.replace(p, stubble=0.0, beard_style="none"), True),
    "no spots (freckles, sun spots, moles, melasma)": (
        lambda p: dataclasses.replace(p, freckles=0, sun_spots=0, moles=0, melasma=0.0), True),
    "no shape detail or eye bags": (_flat, True),
    "no lines (wrinkles, folds)": (_no_lines, True),
    "specular: one level for all": (
        lambda p: dataclasses.replace(p, specular=0.14, oiliness=1.5, oil_blotch=0.0), True),
}  # fmt: skip


def faces(edit: Edit, augment: bool, gen: FaceGenerator) -> tuple[np.ndarray, np.ndarray]:
    maps = []
    for i in range(N):
        r = rng(0, FACE, i)
        identity = gen.model.sample_identity(r)
        expression = gen.model.sample_expression(r, sparsity=gen.expression_sparsity)
        state = copy.deepcopy(r.bit_generator.state)
        params = edit(sample_params(r))
        refl = generate_reflectance(gen.layout, RES, r, params=params)
        albedo = refl.diffuse_albedo
        skin = rng(0, SKIN, i)
        if skin.random() < 0.5 and augment:
            tone = sample_target_tone(skin)
            face = GeneratedFace(None, identity, expression, refl, state)
            ref = gen.retone(face, tone.melanin, tone.haemoglobin)
            every = np.ones((RES, RES), bool)
            match = match_skin_tone(albedo, every, ToneReference(ref, every), hair=refl.hair_cover)
            albedo = np.clip(match.albedo, 0.0, 1.0)
        maps.append(np.concatenate([np.zeros((RES, RES, 3)), linear_to_srgb(albedo),
                                    refl.specular_albedo, (refl.normals + 1) / 2], -1))  # fmt: skip
    face = np.broadcast_to(gen.layout.face_mask, (N, RES, RES))
    return np.asarray(maps, np.float64), face


def main() -> None:
    gen = FaceGenerator(RES)
    keys = ("ad_psnr_gain", "n_psnr", "n_deg_from_mean", "n_deg_from_blur", "as_psnr")
    print("| generator | Ad with gain (dB) | N (dB) | N from mean (deg) | N from blur (deg) |"
          " As (dB) |\n|---|---|---|---|---|---|")  # fmt: skip
    for name, (edit, augment) in ROWS.items():
        x, face = faces(edit, augment, gen)
        fig = figures(x[TRAIN:], face[TRAIN:], x[:TRAIN].mean(0))
        cells = " | ".join(f"{np.mean(fig[k]):.2f}" for k in keys)
        print(f"| {name} | {cells} |", flush=True)
        print(name, file=sys.stderr)


if __name__ == "__main__":
    main()
