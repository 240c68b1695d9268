"""``python -m datagen.render_uv --envmaps envmaps/``: the dataset of quadruples [T, Ad, As, N].

Each subject (a face of the embedded model, or a folder of ``--subjects``) is rendered in UV
space under ``--per-subject`` environment maps, each with a random rotation about +Y and a
random exposure factor (``T`` is the radiance under the scaled map). Skin-tone augmentation by
histogram matching is applied to a subject's ``Ad`` with probability ``--augment-skin``.

Layout of ``--out`` (see README, "Dataset format"):

    config.json                 the resolved config (written first; resuming checks it)
    samples/<id>/               texture.exr, diffuse_albedo.exr, specular_albedo.exr,
                                normals.exr, face_mask.png, record.json
    packed/<split>.npy          float16 (N, H, W, 10) in model space, + <split>_face_mask.npy
    manifest.json               written last, only once every sample exists

Splits are fixed here, by subject and by environment map (the test split is lit only by maps
that no training sample uses). Every random draw comes from a generator seeded by
``(--seed, what, subject, sample)``, so a sample's bytes do not depend on ``--shard`` or
``--workers``, on the order of work, or on interruptions. A sample folder is written under a
temporary name and renamed when complete; a run killed at any moment and started again skips
the finished samples. Shards (``--shard i/N``, in separate processes or machines sharing the
folder) each write their samples; whichever finds all of them present writes the packed arrays
and the manifest (re-running any shard later also does).

This module is the command: its options (:class:`RenderUVConfig`), their validation, ``run``
and ``main``; the parts live in :mod:`datagen.dataset` (plan, inputs, sample, pack).
"""

from __future__ import annotations

import json
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np
import tyro
from tqdm import tqdm

from datagen.dataset.config import DatasetError, RenderUVConfig
from datagen.dataset.inputs import load_envmaps, subject_names
from datagen.dataset.pack import SCHEMA_VERSION, merge
from datagen.dataset.plan import SamplePlan, plan_dataset
from datagen.dataset.sample import clean_stale_tmp, is_done, render_subject
from datagen.subjects import SubjectError
from envmaps.io import EnvmapError
from uvmaps.image_io import atomic_path

__all__ = ["SCHEMA_VERSION", "DatasetError", "RenderUVConfig", "main", "plan_dataset", "run"]


def _positive_int(name: str, value) -> None:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise DatasetError(f"--{name.replace('_', '-')} must be a positive integer, got {value!r}")


def parse_shard(shard: str) -> tuple[int, int]:
    try:
        i, n = (int(x) for x in shard.split("/"))
    except ValueError:
        raise DatasetError(f"--shard must look like i/N, got {shard!r}") from None
    if n < 1 or not 0 <= i < n:
        raise DatasetError(f"--shard i/N needs 0 <= i < N, got {shard!r}")
    return i, n


def validate_config(cfg: RenderUVConfig) -> None:
    for name in ("num_subjects", "per_subject", "res", "spp", "max_depth", "workers"):
        _positive_int(name, getattr(cfg, name))
    if cfg.res < 8:
        raise DatasetError(f"--res must be at least 8, got {cfg.res}")
    if not 0.0 <= cfg.augment_skin <= 1.0:
        raise DatasetError(f"--augment-skin is a probability in [0, 1], got {cfg.augment_skin}")
    split = np.asarray(cfg.split, float)
    if split.shape != (3,) or (split < 0).any() or not np.isclose(split.sum(), 1.0):
        raise DatasetError(
            f"--split needs three non-negative fractions summing to 1, got {cfg.split}"
        )
    if split[0] <= 0:
        raise DatasetError("--split: the train fraction must be positive")
    lo, hi = cfg.exposure_ev
    if not lo <= hi:
        raise DatasetError(f"--exposure-ev needs low <= high, got {cfg.exposure_ev}")
    parse_shard(cfg.shard)


# ----------------------------------------------------------------------------- the command


def _check_out(cfg: RenderUVConfig) -> None:
    """Refuse to mix datasets: an existing config.json must describe the same content."""
    path = cfg.out / "config.json"
    if path.is_file():
        old = json.loads(path.read_text())
        if old != cfg.content():
            diff = sorted(
                k for k in set(old) | set(cfg.content()) if old.get(k) != cfg.content().get(k)
            )
            raise DatasetError(
                f"{cfg.out} holds a dataset made with other settings ({', '.join(diff)}); "
                "use another --out or the same settings to resume"
            )


def _worker_init(threads: int, variant: str | None) -> None:
    if variant:
        os.environ["RELIGHTIFY_MITSUBA_VARIANT"] = variant
    import drjit as dr

    from mitsuba_backend import load_mitsuba

    load_mitsuba()
    dr.set_thread_count(threads)


def run(cfg: RenderUVConfig, progress: bool = True) -> dict:
    """Render this shard's unfinished samples, then merge if the dataset is complete."""
    validate_config(cfg)
    if cfg.variant:
        os.environ["RELIGHTIFY_MITSUBA_VARIANT"] = cfg.variant
    envmaps = load_envmaps(cfg.envmaps)
    names, folders = subject_names(cfg)
    plan = plan_dataset(cfg, names, sorted(envmaps))
    _check_out(cfg)
    # Inputs are valid: from here on the folder is written.
    cfg.out.mkdir(parents=True, exist_ok=True)
    (cfg.out / "samples").mkdir(exist_ok=True)
    if not (cfg.out / "config.json").is_file():
        with atomic_path(cfg.out / "config.json") as tmp:
            tmp.write_text(json.dumps(cfg.content(), indent=1, sort_keys=True))
    clean_stale_tmp(cfg.out)

    shard, n_shards = parse_shard(cfg.shard)
    mine = [(i, n) for i, n in enumerate(names) if i % n_shards == shard]
    by_subject: dict[str, list[SamplePlan]] = {}
    for s in plan.samples:
        by_subject.setdefault(s.subject, []).append(s)
    total = sum(len(by_subject[n]) for _, n in mine)
    done_before = sum(is_done(cfg.out, s.id) for _, n in mine for s in by_subject[n])
    t0 = time.perf_counter()
    bar = tqdm(total=total, initial=done_before, desc="render_uv", unit="sample",
               disable=not progress, dynamic_ncols=True)  # fmt: skip
    written = 0
    if cfg.workers == 1:
        for i, name in mine:
            ids = render_subject(cfg, i, name, folders, by_subject[name])
            written += len(ids)
            bar.update(len(ids))
    else:
        import multiprocessing as mp

        threads = max(1, (os.cpu_count() or 1) // cfg.workers)
        with ProcessPoolExecutor(
            cfg.workers, mp_context=mp.get_context("spawn"), initializer=_worker_init,
            initargs=(threads, cfg.variant),
        ) as pool:  # fmt: skip
            futures = [
                pool.submit(render_subject, cfg, i, name, folders, by_subject[name])
                for i, name in mine
            ]
            for future in futures:
                ids = future.result()
                written += len(ids)
                bar.update(len(ids))
    bar.close()
    seconds = time.perf_counter() - t0
    manifest = merge(cfg, plan)
    return {
        "planned": len(plan.samples),
        "shard_samples": total,
        "written": written,
        "skipped": done_before,
        "seconds": seconds,
        "complete": manifest is not None,
        "out": str(cfg.out),
    }


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(RenderUVConfig, args=argv, description=__doc__.splitlines()[0])
    try:
        summary = run(cfg)
    except (DatasetError, EnvmapError, SubjectError) as err:
        print(f"datagen.render_uv: error: {err}", file=sys.stderr)
        return 2
    rate = summary["written"] / summary["seconds"] if summary["seconds"] > 0 else 0.0
    state = "complete: wrote manifest.json and packed/" if summary["complete"] else (
        "incomplete: other shards still to run"
    )  # fmt: skip
    print(
        f"datagen.render_uv: {summary['written']} samples rendered, {summary['skipped']} already "
        f"there, in {summary['seconds']:.1f} s ({rate:.2f} samples/s); dataset of "
        f"{summary['planned']} samples in {summary['out']} is {state}"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
