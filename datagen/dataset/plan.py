"""The plan of a dataset: splits and every sample's envmap, rotation, exposure and seed.

Every random draw comes from a generator seeded by ``(seed, stream, subject, sample)``, so a
sample does not depend on shards, workers, the order of work or interruptions.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from datagen.dataset.config import RenderUVConfig
from envmaps import envmap_family
from envmaps.latlong import sample_exposure, sample_rotation

__all__ = ["NAMED_TEST", "SAMPLE_SPLITS", "SPLITS", "Plan", "SamplePlan", "plan_dataset", "rng"]

SPLITS = ("train", "val", "test")
"""The splits of subjects (and of each set of environment maps)."""
NAMED_TEST = "test_named"
"""The test subjects again, lit by --envmaps' test maps, when the main lighting is generated."""
SAMPLE_SPLITS = (*SPLITS, NAMED_TEST)
"""The splits of samples (packed arrays and manifest), in that order."""
# Streams of the seed tree: (seed, stream, subject, sample).
FACE, SPLIT_SUBJECTS, SPLIT_ENVMAPS, SAMPLE, SKIN, BAKE, SPLIT_GENERATED = range(7)


@dataclass
class SamplePlan:
    id: str
    subject: str
    subject_index: int
    k: int
    split: str
    envmap: str
    rotation_deg: float
    exposure: float
    seed: int


@dataclass
class Plan:
    subjects: list[str]
    subject_split: dict[str, str]
    envmap_split: dict[str, list[str]]
    envmaps_shared: bool
    samples: list[SamplePlan] = field(default_factory=list)


def rng(seed: int, *stream: int) -> np.random.Generator:
    """The generator of one stream of the seed tree."""
    return np.random.default_rng([seed, *stream])


def _split_counts(n: int, fractions: tuple[float, float, float]) -> list[int]:
    """Counts per split summing to n, each non-empty split at least 1 when n allows."""
    counts = [round(f * n) for f in fractions]
    for i in (1, 2):
        if fractions[i] > 0 and counts[i] == 0 and n >= 3:
            counts[i] = 1
    counts[0] = n - counts[1] - counts[2]
    if counts[0] < 1:
        counts = [n, 0, 0]
    return counts


def _assign(names: list[str], fractions, rng: np.random.Generator) -> dict[str, list[str]]:
    order = [names[i] for i in rng.permutation(len(names))]
    counts = _split_counts(len(names), fractions)
    out, start = {}, 0
    for split, count in zip(SPLITS, counts, strict=True):
        out[split] = sorted(order[start : start + count])
        start += count
    return out


def _assign_by_family(names: list[str], fractions, rng: np.random.Generator) -> dict:
    """``_assign`` within each lighting family (sorted by family, one generator), so that val
    and test get maps of every family with at least three maps (a family of two gives one to
    train and one to test; a family of one stays in train). When that leaves val or test
    without maps (a small set of unlike maps), the whole set is split at once, as ``_assign``."""
    out = {split: [] for split in SPLITS}
    families: dict[str, list[str]] = {}
    for name in sorted(names):
        families.setdefault(envmap_family(name), []).append(name)
    for family in sorted(families):
        members = families[family]
        if len(members) == 2:
            order = [members[i] for i in rng.permutation(2)]
            part = {"train": order[:1], "val": [], "test": order[1:] if fractions[2] > 0 else []}
            if not part["test"]:
                part["train"] = members
        else:
            part = _assign(members, fractions, rng)
        for split in SPLITS:
            out[split] += part[split]
    if any(f > 0 and not out[s] for s, f in zip(SPLITS, fractions, strict=True)):
        return _assign(names, fractions, rng)
    return {split: sorted(v) for split, v in out.items()}


def plan_dataset(
    cfg: RenderUVConfig,
    subjects: list[str],
    envmaps: list[str],
    train_only: list[str] = (),
    generated: list[str] = (),
) -> Plan:
    """Splits and every sample's envmap, rotation, exposure and seed: a pure function.

    ``envmaps`` are split between train, val and test; ``train_only`` maps (--train-envmaps)
    join the train split's afterwards, so that val and test samples do not change with them.
    ``generated`` maps (--generated-envmaps) are split by family on their own: their train and
    val shares join those of ``envmaps``, their test share is the test split's lighting, and
    the test share of ``envmaps`` lights the test subjects' NAMED_TEST samples."""
    by_split = _assign(subjects, cfg.split, rng(cfg.seed, SPLIT_SUBJECTS))
    subject_split = {s: split for split, names in by_split.items() for s in names}
    assign = _assign_by_family if cfg.split_envmaps == "family" else _assign
    env_split = assign(envmaps, cfg.split, rng(cfg.seed, SPLIT_ENVMAPS))
    shared = any(by_split[s] and not env_split[s] for s in SPLITS)
    if shared:  # too few maps to keep the splits' lighting apart: all splits share all maps
        env_split = {s: sorted(envmaps) for s in SPLITS}
    if train_only:
        env_split["train"] = sorted([*env_split["train"], *train_only])
    if generated:
        gen_split = _assign_by_family(list(generated), cfg.split, rng(cfg.seed, SPLIT_GENERATED))
        env_split[NAMED_TEST] = env_split["test"]
        env_split["test"] = gen_split["test"]
        for split in ("train", "val"):
            env_split[split] = sorted([*env_split[split], *gen_split[split]])
    plan = Plan(subjects, subject_split, env_split, shared)
    for si, name in enumerate(subjects):
        split = subject_split[name]
        stream = rng(cfg.seed, SAMPLE, si)
        runs = [(split, cfg.per_subject)]
        if split == "test" and NAMED_TEST in env_split:
            runs.append((NAMED_TEST, cfg.per_subject_named))
        k = 0
        for sample_split, count in runs:
            pool = env_split[sample_split]
            order = stream.permutation(len(pool))
            for j in range(count):
                env = pool[order[j % len(pool)]]
                rotation = sample_rotation(stream)
                exposure = sample_exposure(stream, *cfg.exposure_ev)
                seed = int(np.random.SeedSequence([cfg.seed, BAKE, si, k]).generate_state(1)[0])
                plan.samples.append(
                    SamplePlan(f"{name}_{k:02d}", name, si, k, sample_split, env, rotation,
                               exposure, seed)
                )  # fmt: skip
                k += 1
    return plan
