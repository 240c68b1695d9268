"""The embedded default faces: the CC0 morphable model with biophysical reflectance maps.

One place joins :mod:`datagen.face_model` (shape), :mod:`datagen.reflectance` (maps) and
:mod:`datagen.subjects` (the subject type that bring-your-own folders load into), so that the
demo, the dataset command, the previews and the benchmarks all make the same faces.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from datagen.face_layout import FaceLayout
from datagen.face_model import FaceModel
from datagen.reflectance import Reflectance, generate_reflectance
from datagen.subjects import Subject
from datagen.uv_bake import SkinMaps

__all__ = ["FaceGenerator", "GeneratedFace", "skin_maps"]


def skin_maps(subject: Subject) -> SkinMaps:
    """The reflectance maps of a subject, as the renderer takes them."""
    return SkinMaps(subject.diffuse_albedo, subject.specular_albedo, subject.normals)


@dataclass
class GeneratedFace:
    subject: Subject
    identity: np.ndarray
    """(n_identity,) coefficients in units of standard deviations."""
    expression: np.ndarray
    """(n_expression,) blendshape weights in [0, 1]."""
    reflectance: Reflectance


class FaceGenerator:
    """Draws faces from the default model at a fixed UV resolution; deterministic per rng."""

    def __init__(self, res: int, model: FaceModel | None = None, expression_sparsity=0.9):
        if res < 4:
            raise ValueError(f"UV resolution must be at least 4, got {res}")
        self.res = res
        self.model = model or FaceModel.default()
        self.layout = FaceLayout.from_model(self.model, res)
        self.expression_sparsity = expression_sparsity

    def generate(self, rng: np.random.Generator, name: str = "face") -> GeneratedFace:
        """Identity, then expression, then reflectance, all drawn from ``rng`` in that order."""
        identity = self.model.sample_identity(rng)
        expression = self.model.sample_expression(rng, sparsity=self.expression_sparsity)
        mesh = self.model.mesh(identity, expression, name=name)
        refl = generate_reflectance(self.layout, self.res, rng)
        subject = Subject(
            name, mesh, refl.diffuse_albedo, refl.specular_albedo, refl.normals,
            self.layout.face_mask,
        )  # fmt: skip
        return GeneratedFace(subject, identity, expression, refl)
