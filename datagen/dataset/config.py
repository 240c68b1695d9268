"""The dataset command's typed config and its error (imported by every part and the command)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

__all__ = ["DEFAULT_ENVMAPS", "DatasetError", "RenderUVConfig"]

DEFAULT_ENVMAPS = Path(__file__).resolve().parents[2] / "envmaps"


class DatasetError(ValueError):
    """Bad configuration or input; the message names the option or the file."""


@dataclass
class RenderUVConfig:
    envmaps: Path = DEFAULT_ENVMAPS
    """Folder of lat-long HDR environment maps (.exr, .hdr)."""
    out: Path = Path("data/default")
    """Output folder."""
    num_subjects: int = 100
    """Faces drawn from the embedded model (ignored with --subjects, which uses all)."""
    per_subject: int = 4
    """Environment maps (samples) per subject."""
    res: int = 64
    """Square UV size of every map (64: the compact model's resolution)."""
    spp: int = 64
    """Samples per texel."""
    max_depth: int = 3
    """Path depth (Mitsuba's convention: 2 = direct light, 3 = one extra bounce)."""
    view: Literal["normal", "camera"] = "normal"
    """Texels seen head-on ("normal") or from a frontal camera 0.6 m away ("camera")."""
    seed: int = 0
    subjects: Path | None = None
    """A bring-your-own subject set (folder of subject folders) instead of the embedded model."""
    augment_skin: float = 0.5
    """Probability of histogram skin-tone augmentation of a subject's diffuse albedo."""
    split: tuple[float, float, float] = (0.8, 0.1, 0.1)
    """Train, val and test fractions (of subjects, and of environment maps)."""
    split_envmaps: Literal["family", "random"] = "family"
    """How maps are split: "family" holds out maps of every lighting family (sun and sky,
    overcast, studio, interior: ``envmaps.envmap_family``) for val and test, the fractions taken
    per family; "random" splits the whole set at once (the rule of datasets made before)."""
    exposure_ev: tuple[float, float] = (-1.0, 1.0)
    """Range of the random exposure in stops, applied to each map after normalising it to
    mean radiance 1."""
    shard: str = "0/1"
    """Render only subjects i, i + N, i + 2N, ... of "i/N"; shards share --out."""
    workers: int = 1
    """Processes rendering in parallel on this machine."""
    variant: str | None = None
    """Mitsuba variant override, e.g. llvm_ad_rgb or cuda_ad_rgb (default: automatic)."""
    camera_distance: float = 0.6
    """Distance of the frontal camera for --view camera, metres."""
    generated_envmaps: int = 250
    """Random maps of the four lighting families (``envmaps.generate --random N``, seeded by
    --seed) that this command makes into OUT/envmaps_generated/ and splits by family as
    --split says: train samples are lit by the generated train maps and --envmaps' train maps,
    val samples by the generated val maps and --envmaps' val maps, test samples by held-out
    generated maps only; --envmaps' test maps light the test subjects again as a second,
    out-of-family split, test_named. 0: --envmaps only (train, val and test split its maps)."""
    generated_envmap_res: int = 128
    """Width in texels of the generated maps (a multiple of 4; height half of it)."""
    per_subject_named: int = 2
    """Samples per test subject in the test_named split (with --generated-envmaps > 0)."""
    train_envmaps: Path | None = None
    """A second folder of maps that light training samples only (``python -m envmaps.generate
    --random N``): added to the train split's maps after --envmaps is split, so val and test
    keep the same held-out maps and samples. File names must differ from --envmaps'."""

    def content(self) -> dict:
        """The settings that determine the dataset's bytes (not shard, workers, variant)."""
        skip = {"shard", "workers", "variant", "out"}
        if self.train_envmaps is None:  # left out, so datasets made before keep their bytes
            skip.add("train_envmaps")
        if self.generated_envmaps == 0:
            skip |= {"generated_envmaps", "generated_envmap_res", "per_subject_named"}
        return {
            k: (str(v) if isinstance(v, Path) else list(v) if isinstance(v, tuple) else v)
            for k, v in dataclasses.asdict(self).items()
            if k not in skip
        }
