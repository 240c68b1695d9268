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
"""

from __future__ import annotations

import dataclasses
import functools
import json
import os
import shutil
import socket
import subprocess
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
import tyro
from tqdm import tqdm

from datagen.default_faces import FaceGenerator
from datagen.subjects import Subject, SubjectError, list_subjects, load_subject
from envmaps.io import EnvmapError, list_envmaps, read_envmap
from envmaps.latlong import mean_radiance, sample_exposure, sample_rotation
from uvmaps.conventions import (
    CAMERA_GAIN,
    FACE_MASK_CHANNEL,
    MAPS,
    PACKED_CHANNELS,
    manifest_channels,
    model_space,
)
from uvmaps.image_io import atomic_path, read_exr, write_exr, write_png

__all__ = ["SCHEMA_VERSION", "DatasetError", "RenderUVConfig", "main", "plan_dataset", "run"]

SCHEMA_VERSION = 1
DEFAULT_ENVMAPS = Path(__file__).resolve().parents[1] / "envmaps"
SPLITS = ("train", "val", "test")
# Streams of the seed tree: (seed, stream, subject, sample).
_FACE, _SPLIT_SUBJECTS, _SPLIT_ENVMAPS, _SAMPLE, _SKIN, _BAKE = range(6)


class DatasetError(ValueError):
    """Bad configuration or input; the message names the option or the file."""


@dataclass
class RenderUVConfig:
    envmaps: Path = DEFAULT_ENVMAPS
    """Folder of lat-long HDR environment maps (.exr, .hdr)."""
    out: Path = Path("data/default")
    """Output folder."""
    num_subjects: int = 200
    """Faces drawn from the embedded model (ignored with --subjects, which uses all)."""
    per_subject: int = 4
    """Environment maps (samples) per subject."""
    res: int = 128
    """Square UV size of every map."""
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

    def content(self) -> dict:
        """The settings that determine the dataset's bytes (not shard, workers, variant)."""
        skip = {"shard", "workers", "variant", "out"}
        return {
            k: (str(v) if isinstance(v, Path) else list(v) if isinstance(v, tuple) else v)
            for k, v in dataclasses.asdict(self).items()
            if k not in skip
        }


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


# ----------------------------------------------------------------------------- the plan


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


def _rng(seed: int, *stream: int) -> np.random.Generator:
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


def plan_dataset(cfg: RenderUVConfig, subjects: list[str], envmaps: list[str]) -> Plan:
    """Splits and every sample's envmap, rotation, exposure and seed: a pure function."""
    by_split = _assign(subjects, cfg.split, _rng(cfg.seed, _SPLIT_SUBJECTS))
    subject_split = {s: split for split, names in by_split.items() for s in names}
    env_split = _assign(envmaps, cfg.split, _rng(cfg.seed, _SPLIT_ENVMAPS))
    shared = any(by_split[s] and not env_split[s] for s in SPLITS)
    if shared:  # too few maps to keep the splits' lighting apart: all splits share all maps
        env_split = {s: sorted(envmaps) for s in SPLITS}
    plan = Plan(subjects, subject_split, env_split, shared)
    for si, name in enumerate(subjects):
        split = subject_split[name]
        pool = env_split[split]
        rng = _rng(cfg.seed, _SAMPLE, si)
        order = rng.permutation(len(pool))
        for k in range(cfg.per_subject):
            env = pool[order[k % len(pool)]]
            rotation = sample_rotation(rng)
            exposure = sample_exposure(rng, *cfg.exposure_ev)
            seed = int(np.random.SeedSequence([cfg.seed, _BAKE, si, k]).generate_state(1)[0])
            plan.samples.append(
                SamplePlan(f"{name}_{k:02d}", name, si, k, split, env, rotation, exposure, seed)
            )
    return plan


# ----------------------------------------------------------------------------- inputs


def load_envmaps(folder: Path) -> dict[str, np.ndarray]:
    """Every map of the folder, read and validated (errors name the file)."""
    maps = {}
    for path in list_envmaps(folder):
        maps[path.name] = read_envmap(path)
    return maps


def subject_names(cfg: RenderUVConfig) -> tuple[list[str], dict[str, Path]]:
    if cfg.subjects is None:
        names = [f"face_{i:04d}" for i in range(cfg.num_subjects)]
        return names, {}
    folders = list_subjects(cfg.subjects)
    if not folders:
        raise DatasetError(f"{cfg.subjects}: no subject folders (with mesh.obj) inside")
    for folder in folders:  # validate all before anything is written
        load_subject(folder)
    return [f.name for f in folders], {f.name: f for f in folders}


# ----------------------------------------------------------------------------- rendering


def _resize(image: np.ndarray, res: int, order: int = 1) -> np.ndarray:
    if image.shape[0] == res and image.shape[1] == res:
        return image
    from skimage.transform import resize

    return resize(image, (res, res, image.shape[2]), order=order, anti_aliasing=order > 0)


def _byo_subject(folder: Path, res: int) -> Subject:
    s = load_subject(folder)
    normals = _resize(s.normals, res)
    normals /= np.maximum(np.linalg.norm(normals, axis=-1, keepdims=True), 1e-12)
    mask = None
    if s.face_mask is not None:
        mask = _resize(s.face_mask[..., None].astype(np.float32), res, order=0)[..., 0] > 0.5
    return Subject(
        s.name, s.mesh, _resize(s.diffuse_albedo, res).astype(np.float32),
        _resize(s.specular_albedo, res).astype(np.float32), normals.astype(np.float32), mask,
    )  # fmt: skip


@functools.cache
def _face_generator(res: int) -> FaceGenerator:
    return FaceGenerator(res)


_BAKER: list = []  # this process's UVBaker, reused across subjects (kernel reuse)


def _baker(subject: Subject, raster, env: np.ndarray, max_depth: int):
    from datagen.default_faces import skin_maps
    from datagen.uv_bake import UVBaker

    maps = skin_maps(subject)
    if _BAKER and _BAKER[0].max_depth == max_depth:
        _BAKER[0].set_subject(subject.mesh, maps, raster)
    else:
        _BAKER[:] = [UVBaker(subject.mesh, maps, env, raster=raster, max_depth=max_depth)]
    return _BAKER[0]


def _make_subject(cfg: RenderUVConfig, index: int, name: str, folders: dict[str, Path]):
    """The subject's mesh and maps, after skin-tone augmentation, and its record."""
    from datagen.skin_spectral import ita_degrees
    from datagen.skin_tone import match_skin_tone, sample_target_tone
    from datagen.uv_raster import rasterize_uv

    record: dict = {"name": name}
    if name in folders:
        subject = _byo_subject(folders[name], cfg.res)
        record["source"] = str(folders[name])
    else:
        face = _face_generator(cfg.res).generate(_rng(cfg.seed, _FACE, index), name=name)
        subject = face.subject
        record.update(
            source="embedded face model",
            identity=np.round(face.identity, 6).tolist(),
            expression=np.round(face.expression, 6).tolist(),
            reflectance=face.reflectance.params.to_dict(),
        )
    raster = rasterize_uv(subject.mesh, cfg.res)
    face_mask = raster.face_mask
    if subject.face_mask is not None:
        face_mask = face_mask & subject.face_mask
    raster.face_mask = face_mask
    rng = _rng(cfg.seed, _SKIN, index)
    augment = bool(rng.random() < cfg.augment_skin)
    target = sample_target_tone(rng)
    ita_before = float(ita_degrees(subject.diffuse_albedo, face_mask))
    ita_after = ita_before
    if augment:
        # Re-tone all of the head's skin (every covered texel), not only the face region:
        # the albedo map is learnt over the whole layout, and a seam at the face-mask edge
        # would be learnt with it.
        match = match_skin_tone(subject.diffuse_albedo, raster.covered, target)
        subject.diffuse_albedo = np.clip(match.albedo, 0.0, 1.0).astype(np.float32)
        ita_after = float(ita_degrees(subject.diffuse_albedo, face_mask))
    record.update(
        augmented=augment,
        target_tone=[float(target.melanin), float(target.haemoglobin)] if augment else None,
        ita_before=round(ita_before, 4),
        ita_after=round(ita_after, 4),
    )
    return subject, raster, record


def _sample_dir(out: Path, sample_id: str) -> Path:
    return out / "samples" / sample_id


def _is_done(out: Path, sample_id: str) -> bool:
    return (_sample_dir(out, sample_id) / "record.json").is_file()


def _render_subject(cfg: RenderUVConfig, index: int, name: str, folders: dict[str, Path],
                    samples: list[SamplePlan]) -> list[str]:  # fmt: skip
    """Render the subject's unfinished samples; returns the ids written."""
    from datagen.uv_bake import BakeSettings

    todo = [s for s in samples if not _is_done(cfg.out, s.id)]
    if not todo:
        return []
    subject, raster, subject_record = _make_subject(cfg, index, name, folders)
    baker = None
    written = []
    env_cache: dict[str, tuple[np.ndarray, float]] = {}
    for s in todo:
        if s.envmap not in env_cache:
            env = read_envmap(cfg.envmaps / s.envmap)
            scale = 1.0 / max(mean_radiance(env), 1e-12)
            env_cache[s.envmap] = (env * np.float32(scale), scale)
        env, scale = env_cache[s.envmap]
        camera = None
        if cfg.view == "camera":
            camera = (0.0, 0.0, cfg.camera_distance)
        settings = BakeSettings(
            spp=cfg.spp, max_depth=cfg.max_depth, view=cfg.view, camera_position=camera,
            seed=s.seed,
        )  # fmt: skip
        if baker is None:
            baker = _baker(subject, raster, env, cfg.max_depth)
        baker.set_lighting(env, s.rotation_deg, s.exposure)
        texture = baker.bake(settings)
        record = {
            **dataclasses.asdict(s),
            "envmap_normalisation": scale,
            "ita_before": subject_record["ita_before"],
            "ita_after": subject_record["ita_after"],
            "augmented": subject_record["augmented"],
            "face_texels": int(raster.face_mask.sum()),
        }
        _write_sample(cfg.out, s.id, texture, subject, raster.face_mask, record, subject_record)
        written.append(s.id)
    return written


def _write_sample(out: Path, sample_id: str, texture, subject: Subject, face_mask, record,
                  subject_record) -> None:  # fmt: skip
    final = _sample_dir(out, sample_id)
    tmp = final.parent / f".tmp-{sample_id}-{socket.gethostname()}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    maps = {"texture": texture, "diffuse_albedo": subject.diffuse_albedo,
            "specular_albedo": subject.specular_albedo, "normals": subject.normals}  # fmt: skip
    for name, spec in MAPS.items():
        write_exr(tmp / spec.file, maps[name])
    write_png(tmp / FACE_MASK_CHANNEL["file"], face_mask.astype(np.float32))
    (tmp / "subject.json").write_text(json.dumps(subject_record, indent=1, sort_keys=True))
    (tmp / "record.json").write_text(json.dumps(record, indent=1, sort_keys=True))
    try:
        os.rename(tmp, final)  # atomic: the sample appears complete or not at all
    except OSError:
        if not _is_done(out, sample_id):
            raise
        shutil.rmtree(tmp)  # another process finished it first


def _clean_stale_tmp(out: Path) -> None:
    """Remove temporary sample folders of dead processes on this host."""
    host = socket.gethostname()
    for tmp in (out / "samples").glob(".tmp-*"):
        parts = tmp.name.rsplit("-", 2)
        if len(parts) == 3 and parts[1] == host and parts[2].isdigit():
            try:
                os.kill(int(parts[2]), 0)
            except ProcessLookupError:
                shutil.rmtree(tmp, ignore_errors=True)
            except PermissionError:
                pass


# ----------------------------------------------------------------------------- merging


def code_version() -> str:
    from importlib.metadata import version

    root = Path(__file__).resolve().parents[1]
    try:
        commit = subprocess.run(
            ["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"],
            capture_output=True, text=True, check=True, timeout=10,
        ).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        commit = "unknown"
    return f"relightify-toolkit {version('relightify-toolkit')} ({commit})"


def pack_sample(folder: Path) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 10) float32 in model space, and the face mask.

    Model space: T as a camera records it (:func:`uvmaps.conventions.camera_encode`: fixed gain,
    sRGB, clipped to [0, 1]); Ad sRGB-encoded; As as is; N as (n + 1) / 2. All in [0, 1].
    """
    from uvmaps.image_io import read_png

    face_mask = read_png(folder / FACE_MASK_CHANNEL["file"])[..., 0] > 0.5
    maps = {name: read_exr(folder / spec.file) for name, spec in MAPS.items()}
    return model_space(**maps), face_mask


def merge(cfg: RenderUVConfig, plan: Plan) -> dict | None:
    """Write packed arrays and manifest.json if every planned sample exists, else None."""
    if not all(_is_done(cfg.out, s.id) for s in plan.samples):
        return None
    records, subjects = [], {}
    for s in plan.samples:
        folder = _sample_dir(cfg.out, s.id)
        records.append(json.loads((folder / "record.json").read_text()))
        subjects.setdefault(s.subject, json.loads((folder / "subject.json").read_text()))
    packed_info = {}
    for split in SPLITS:
        ids = [r for r in records if r["split"] == split]
        if not ids:
            continue
        data = np.zeros((len(ids), cfg.res, cfg.res, len(PACKED_CHANNELS)), np.float16)
        masks = np.zeros((len(ids), cfg.res, cfg.res), np.uint8)
        for i, r in enumerate(ids):
            data[i], masks[i] = pack_sample(_sample_dir(cfg.out, r["id"]))
        for name, array in ((f"{split}.npy", data), (f"{split}_face_mask.npy", masks)):
            with atomic_path(cfg.out / "packed" / name) as tmp, open(tmp, "wb") as f:
                np.save(f, array)
        packed_info[split] = {
            "data": f"packed/{split}.npy",
            "face_mask": f"packed/{split}_face_mask.npy",
            "ids": [r["id"] for r in ids],
        }
    manifest = {
        "schema_version": SCHEMA_VERSION,
        "code_version": code_version(),
        "config": cfg.content(),
        "uv_size": [cfg.res, cfg.res],
        "channels": manifest_channels(),
        "packed": {
            "dtype": "float16",
            "layout": "(N, H, W, C), row 0 = top of the texture",
            "channels": PACKED_CHANNELS,
            "notes": f"T: radiance times the camera gain {CAMERA_GAIN}, sRGB-encoded, clipped "
            "to [0, 1] (maps are normalised to mean radiance 1 before their exposure factor). "
            "Ad: sRGB-encoded. As: linear. N: (n + 1) / 2.",
            "splits": packed_info,
        },
        "splits": {
            split: {
                "subjects": sorted(s for s, sp in plan.subject_split.items() if sp == split),
                "envmaps": plan.envmap_split[split],
            }
            for split in SPLITS
        },
        "envmaps_shared_between_splits": plan.envmaps_shared,
        "subjects": [subjects[name] for name in plan.subjects],
        "samples": records,
    }
    with atomic_path(cfg.out / "manifest.json") as tmp:
        tmp.write_text(json.dumps(manifest, indent=1))
    return manifest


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
    _clean_stale_tmp(cfg.out)

    shard, n_shards = parse_shard(cfg.shard)
    mine = [(i, n) for i, n in enumerate(names) if i % n_shards == shard]
    by_subject: dict[str, list[SamplePlan]] = {}
    for s in plan.samples:
        by_subject.setdefault(s.subject, []).append(s)
    total = sum(len(by_subject[n]) for _, n in mine)
    done_before = sum(_is_done(cfg.out, s.id) for _, n in mine for s in by_subject[n])
    t0 = time.perf_counter()
    bar = tqdm(total=total, initial=done_before, desc="render_uv", unit="sample",
               disable=not progress, dynamic_ncols=True)  # fmt: skip
    written = 0
    if cfg.workers == 1:
        for i, name in mine:
            ids = _render_subject(cfg, i, name, folders, by_subject[name])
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
                pool.submit(_render_subject, cfg, i, name, folders, by_subject[name])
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
