"""``python -m datagen.render_uv --envmaps envmaps/``: the dataset of quadruples [T, Ad, As, N].

Each subject (a face of the embedded model, or a folder of ``--subjects``) is rendered in UV
space under ``--per-subject`` environment maps, each with a random rotation about +Y and a
random exposure factor (``T`` is the radiance under the scaled map). Skin-tone augmentation by
histogram matching is applied to a subject's ``Ad`` with probability ``--augment-skin``.

Layout of ``--out`` (see docs/dataset_format.md):

    config.json                 the resolved config (written first; resuming checks it)
    envmaps_generated/          the --generated-envmaps maps, made first (README, contact sheet)
    samples/<id>/               texture.exr, diffuse_albedo.exr, specular_albedo.exr,
                                normals.exr, face_mask.png, record.json
    packed/<split>.npy          float16 (N, H, W, 10) in model space, + <split>_face_mask.npy
    manifest.json               written last, only once every sample exists

Splits are fixed here, by subject and by environment map (the test split is lit only by maps
that no training sample uses). By default the command first makes ``--generated-envmaps`` random
maps of the four lighting families (``envmaps.generate --random``): train and val are lit by
their shares and by ``--envmaps``' train and val maps, test by held-out generated maps only, and
a fourth split, ``test_named``, lights the test subjects again with ``--envmaps``' test maps
(an out-of-family test set). Every random draw comes from a generator seeded by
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

import ast
import importlib.util
import json
import math
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import tyro
from tqdm import tqdm

from datagen.dataset.config import DatasetError, RenderUVConfig
from datagen.dataset.inputs import (
    head_front,
    load_generated_envmaps,
    load_given_envmaps,
    make_generated_envmaps,
    subject_names,
)
from datagen.dataset.pack import SCHEMA_VERSION, merge
from datagen.dataset.plan import SamplePlan, plan_dataset
from datagen.dataset.sample import (
    check_sample,
    clean_stale_tmp,
    is_done,
    remove_sample,
    render_subject,
)
from datagen.subjects import SubjectError
from envmaps.io import EnvmapError
from mitsuba_backend import ENV_VARIANT, BackendError
from uvmaps.dataset_id import dataset_sha256
from uvmaps.image_io import atomic_path, output_folder_problem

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
    if isinstance(cfg.generated_envmaps, bool) or cfg.generated_envmaps < 0:
        raise DatasetError(f"--generated-envmaps must be 0 or more, got {cfg.generated_envmaps}")
    if cfg.generated_envmaps > 0:
        _positive_int("per_subject_named", cfg.per_subject_named)
        gres = cfg.generated_envmap_res
        if isinstance(gres, bool) or gres < 16 or gres % 4:
            raise DatasetError(
                f"--generated-envmap-res must be a multiple of 4 and at least 16, got {gres}"
            )
    lo, hi = cfg.exposure_ev
    if not lo <= hi:
        raise DatasetError(f"--exposure-ev needs low <= high, got {cfg.exposure_ev}")
    parse_shard(cfg.shard)
    distance = cfg.camera_distance
    if cfg.view == "camera" and not (math.isfinite(distance) and distance > 0):
        raise DatasetError(
            f"--camera-distance must be a positive distance in metres, got {cfg.camera_distance}"
        )
    if cfg.variant is not None:
        _check_variant(cfg.variant)
    _check_out_path(cfg.out)


CAMERA_CLEARANCE = 0.02
"""Metres the frontal camera must keep in front of the embedded model's mean face, whose
sampled identities and expressions reach a little further forward than the mean."""


def mitsuba_variants() -> list[str] | None:
    """The variants this Mitsuba build has, read from its generated ``config.py`` without
    importing mitsuba (which would load drjit before ``mitsuba_backend`` pins its LLVM); None
    when that list cannot be read."""
    try:
        spec = importlib.util.find_spec("mitsuba")
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.submodule_search_locations:
        return None
    folder = Path(next(iter(spec.submodule_search_locations)))
    try:
        tree = ast.parse((folder / "config.py").read_text())
    except (OSError, SyntaxError, ValueError):
        return None
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
            isinstance(t, ast.Name) and t.id == "MI_VARIANTS" for t in node.targets
        ):
            try:
                names = ast.literal_eval(node.value)
            except ValueError:
                return None
            return [str(n) for n in names if list(folder.glob(f"{n}.*"))]
    return None


def _check_variant(variant: str) -> None:
    known = mitsuba_variants()
    if known is not None and variant not in known:
        raise DatasetError(
            f"--variant {variant!r} is not a Mitsuba variant of this installation; "
            f"have {', '.join(known)} (or leave it out: {ENV_VARIANT} or automatic)"
        )


def _check_out_path(out: Path) -> None:
    problem = output_folder_problem(out)
    if problem:
        raise DatasetError(problem)


def _check_camera(cfg: RenderUVConfig, folders: dict[str, Path]) -> None:
    """Refuse a frontal camera inside (or grazing) a head, before anything is rendered."""
    if cfg.view != "camera":
        return
    front, who = head_front(cfg, folders)
    need = front + (CAMERA_CLEARANCE if not folders else 0.0)
    if not cfg.camera_distance > need:
        raise DatasetError(
            f"--camera-distance {cfg.camera_distance} puts the camera inside the head of "
            f"{who} (it reaches z = {front:.3f} m; use more than {need:.3f})"
        )


def _warn_map_reuse(cfg: RenderUVConfig, plan) -> None:
    """Warn when the train split has fewer maps than --per-subject (its subjects reuse maps)."""
    maps = plan.envmap_split["train"]
    if cfg.per_subject > len(maps):
        print(
            f"datagen.render_uv: warning: --per-subject {cfg.per_subject} is more than the "
            f"{len(maps)} training environment maps; each training subject reuses maps",
            file=sys.stderr,
        )


def _read_json_object(path: Path) -> dict:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as err:
        raise DatasetError(
            f"{path}: not valid JSON ({type(err).__name__}: {err}); the file is damaged or "
            "truncated: delete it (it is rebuilt) or use another --out"
        ) from None
    if not isinstance(data, dict):
        raise DatasetError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def _recheck_samples(cfg: RenderUVConfig, plan) -> list[str]:
    """Remove finished samples that are unreadable, non-finite, out of range or of another
    size, naming each on stderr; they are rendered again (by the shard they belong to)."""
    bad = []
    for s in plan.samples:
        if not is_done(cfg.out, s.id):
            continue
        why = check_sample(cfg.out, s.id, cfg.res)
        if why is not None:
            print(f"datagen.render_uv: {s.id}: {why}; rendering it again", file=sys.stderr)
            remove_sample(cfg.out, s.id)
            bad.append(s.id)
    return bad


# ----------------------------------------------------------------------------- the command


def _check_out(cfg: RenderUVConfig) -> None:
    """Refuse to mix datasets: an existing config.json must describe the same content; refuse
    a damaged config.json or manifest.json."""
    manifest = cfg.out / "manifest.json"
    if manifest.exists():
        _read_json_object(manifest)
    path = cfg.out / "config.json"
    if path.exists():
        old = _read_json_object(path)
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
    given, train_only = load_given_envmaps(cfg)
    names, folders = subject_names(cfg)
    _check_camera(cfg, folders)
    _check_out(cfg)
    # Inputs are valid: from here on the folder is written (the generated maps first).
    make_generated_envmaps(cfg, progress=progress)
    generated = sorted(load_generated_envmaps(cfg, given))
    shared = sorted(set(given) - set(train_only))
    plan = plan_dataset(cfg, names, shared, train_only, generated)
    _warn_map_reuse(cfg, plan)
    cfg.out.mkdir(parents=True, exist_ok=True)
    (cfg.out / "samples").mkdir(exist_ok=True)
    if not (cfg.out / "config.json").is_file():
        with atomic_path(cfg.out / "config.json") as tmp:
            tmp.write_text(json.dumps(cfg.content(), indent=1, sort_keys=True))
    clean_stale_tmp(cfg.out)
    _recheck_samples(cfg, plan)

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
        "dataset_sha256": dataset_sha256(cfg.out) if manifest is not None else None,
        "out": str(cfg.out),
    }


def main(argv: list[str] | None = None) -> int:
    cfg = tyro.cli(RenderUVConfig, args=argv, description=__doc__.splitlines()[0])
    try:
        summary = run(cfg)
    except (DatasetError, EnvmapError, SubjectError, BackendError) as err:
        print(f"datagen.render_uv: error: {err}", file=sys.stderr)
        return 2
    rate = summary["written"] / summary["seconds"] if summary["seconds"] > 0 else 0.0
    state = (
        f"complete: wrote manifest.json and packed/ (dataset sha256 {summary['dataset_sha256']})"
    ) if summary["complete"] else (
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
