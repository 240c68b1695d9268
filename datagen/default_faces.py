"""The embedded default faces: the CC0 morphable model with biophysical reflectance maps.

One place joins :mod:`datagen.face_model` (shape), :mod:`datagen.reflectance` (maps) and
:mod:`datagen.subjects` (the subject type that bring-your-own folders load into), so that the
demo, the dataset command, the previews and the benchmarks all make the same faces.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field, replace

import numpy as np

from datagen.face_layout import FaceLayout
from datagen.face_model import FaceModel
from datagen.reflectance import Reflectance, generate_reflectance, sample_params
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
    reflectance_state: dict | None = field(default=None, repr=False)
    """The generator's state before the reflectance was drawn (for :meth:`FaceGenerator.retone`)."""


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
        state = copy.deepcopy(rng.bit_generator.state)
        refl = generate_reflectance(self.layout, self.res, rng)
        subject = Subject(
            name, mesh, refl.diffuse_albedo, refl.specular_albedo, refl.normals,
            self.layout.face_mask,
        )  # fmt: skip
        return GeneratedFace(subject, identity, expression, refl, state)

    def retone(self, face: GeneratedFace, melanin: float, haemoglobin: float) -> np.ndarray:
        """The same face's diffuse albedo (H, W, 3) at another base skin tone: every draw of
        its maps repeated, only the base melanin and haemoglobin fractions replaced (the
        reference that skin-tone augmentation matches a generated face to, so that the face
        keeps its own spread of tone)."""
        if face.reflectance_state is None:
            raise ValueError(f"{face.subject.name}: made without its generator state")
        state = copy.deepcopy(face.reflectance_state)
        bit_generator = getattr(np.random, state["bit_generator"])()  # e.g. PCG64
        bit_generator.state = state
        rng = np.random.Generator(bit_generator)
        sample_params(rng)  # the same draws as generate_reflectance's own
        params = replace(face.reflectance.params, melanin=melanin, haemoglobin=haemoglobin)
        return generate_reflectance(self.layout, self.res, rng, params=params).diffuse_albedo
