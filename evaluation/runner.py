"""What both table commands share: their config, the cached protocol inputs, the cached
completions of every method, and one row of metrics per sample x method x yaw.

Cache (``--cache``, default ``results/cache``): ``<protocol key>/inputs/<sample>.npz`` (the
photographed and unwrapped inputs, ``evaluation.protocol``) and ``<protocol key>/<method
key>/<sample>.npz`` (one method's completions of every yaw of one sample). With ``--fitted``
the inputs are the true-geometry inputs' photos (read from, or first written to, their own
cache) unwrapped through the fitted geometry (``evaluation.fitted``); each run then writes
``OUT/fits.csv``, one line per sample and photographed yaw (fitted or not, and why). Keys hash what
determines the bytes, so a changed setting never reads a stale file; each file is written
atomically, so a killed run resumes per sample and method.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from envmaps import envmap_family
from evaluation import methods as M
from evaluation.metrics import psnr_gain_invariant, psnr_region, ssim_region
from evaluation.protocol import (
    YAWS,
    ProtocolConfig,
    ProtocolError,
    ProtocolInputs,
    build_inputs,
    choose_samples,
    pick_samples,
    read_manifest,
)
from uvmaps.cli import write_config
from uvmaps.conventions import MAP_CHANNELS, from_network
from uvmaps.image_io import atomic_path, output_folder_problem

__all__ = [
    "EvalConfig",
    "batch_of",
    "command_main",
    "config_of_run",
    "evaluate",
    "metrics_rows",
    "read_fits",
    "read_metrics",
    "score",
    "write_metrics",
]


@dataclass
class EvalConfig:
    data: Path = Path("data/compact")
    """Dataset folder (``datagen.render_uv``) of the checkpoint's training: its test split's
    subjects and maps were never seen in training (``make dataset-compact`` builds the
    shipped checkpoint's)."""
    checkpoint: Path | None = None
    """A ``model.safetensors``; default: ``relightify.model.DEFAULT_CHECKPOINT``."""
    out: Path | None = None
    """Output folder; default ``results/<command>`` (``out/ablation`` for ``evaluation.ablation``,
    whose variants are an experiment's, not a headline)."""
    cache: Path = Path("results/cache")
    """Cache of photographed inputs and completions (shared by the commands)."""
    samples: int = 4
    """Test samples (one per subject, the split's maps alternating)."""
    split: str = "test"
    ids: tuple[str, ...] = ()
    """Explicit sample ids of the split (e.g. those whose inputs are cached) instead of the
    first ``--samples``; in the order given (it sets each sample's seed)."""
    exclude_train_of: tuple[Path, ...] = ()
    """Datasets whose train-split subjects are skipped (by subject name: datasets made with the
    same seed share their faces), e.g. the dataset another checkpoint was trained on, so that
    two checkpoints are compared on subjects neither has seen."""
    methods: tuple[str, ...] = M.CLASSICAL + M.SAMPLERS
    """Methods to run (classical baselines and the model's samplers)."""
    repaint_levels: int = 100
    """RePaint's levels (jump length and count 10 x 10: 910 model calls at 100 levels)."""
    seamless: bool = True
    """Samplers: put the observed texels back with ``seamless_paste`` (no colour step at the
    mask edge); --no-seamless: a plain paste (``paste_observed``)."""
    posterior_samples: int = 1
    """Samplers: draws per input whose per-texel mean is scored (the posterior mean, the
    least-squares estimate); 1: a single draw, as the paper."""
    sampler_param: tuple[str, ...] = ()
    """Samplers: ``FIELD=VALUE`` settings on top of their defaults (e.g. ``step_size=4`` for
    MCG and MCG+DDIM), each applied to the samplers whose ``Params`` have that field."""
    yaws: tuple[int, ...] = YAWS
    seed: int = 0
    threads: int = 2
    """torch CPU threads."""
    quick: bool = False
    """2 samples, 3 yaws, small photos, few sampler steps: a smoke run (figures mean nothing)."""
    fitted: bool = False
    """Unwrap each photo through the geometry fitted to it by ``relightify.reconstruct``'s own
    steps (dlib landmarks, the morphable-model fit) instead of the true geometry: the whole
    single-photo pipeline. A yaw whose photo has no detected face has no input for that sample
    (``OUT/fits.csv`` and the tables count the fitted photos per yaw)."""
    uvdb: Path | None = None
    """A UVDB-style folder of partial textures and ground truths (``evaluation/uvdb.py``)
    instead of the synthetic protocol; ``--data`` still gives the train split's mean maps."""
    uvdb_paper_split: bool = False
    """With --uvdb: only the last 137 identities (the paper's UVDB-MP test split)."""
    from_metrics: bool = False
    """Rebuild the tables and figures from ``OUT/metrics.csv`` without computing anything."""
    named_lights: bool = True
    """With ``--split test`` on a dataset that has a ``test_named`` split (the shipped maps'
    held-out ones lighting the test subjects again): score those samples too, as rows of
    their own (each method's name followed by ``NAMED_SUFFIX``); --no-named-lights: the
    test split alone (half the time)."""
    progress: bool = True

    def protocol(self) -> ProtocolConfig:
        if self.quick:
            return ProtocolConfig(photo_size=96, photo_spp=4, fusion_spp=4, yaws=(0, 60, -60),
                                  fitted=self.fitted)  # fmt: skip
        return ProtocolConfig(yaws=tuple(self.yaws), fitted=self.fitted)

    def num_samples(self) -> int:
        return 2 if self.quick else self.samples


@dataclass
class Row:
    """One line of metrics.csv."""

    sample: str
    subject: str
    envmap: str
    family: str
    method: str
    yaw: int
    observed_share: float
    psnr: float  # full face texture (observed kept) against the fused multi-view truth
    ssim: float
    psnr_hidden: float
    psnr_observed: float  # the observed texels alone: the unwrap's ceiling
    psnr_dataset_t: float  # the same against the dataset's normal-view texture T
    ssim_dataset_t: float
    psnr_observed_dataset_t: float
    psnr_diffuse_albedo: float
    ssim_diffuse_albedo: float
    psnr_specular_albedo: float
    ssim_specular_albedo: float
    psnr_normals: float
    ssim_normals: float
    psnr_si_diffuse_albedo: float  # up to one linear gain (the photo's exposure)
    psnr_wb_diffuse_albedo: float  # up to a linear gain per channel (exposure and light colour)
    model_calls: float  # per completion: the batch's calls (each call denoises all of it)
    seconds: float  # per completion: the batch's sampling time over its size


_UNKEYED_PARAMS = {
    "score_sde": {"num_steps": None},
    "repaint": {"num_steps": None, "jump_length": 10, "jump_n_sample": 10},
    "mcg": {"num_steps": None, "step_size": 0.5, "norm": "l2", "reflectance_step": 1.0},
    "mcg_ddim": {
        "num_steps": 200,
        "eta": 0.0,
        "step_size": 0.5,
        "norm": "l2",
        "reflectance_step": 1.0,
        "jump_n_sample": 1,
        "jump_length": 10,
    },
}
"""Per sampler, the resolved ``Params`` that its completions' cache key leaves out
(``_unkeyed_params``, ``Evaluation._method_key``): the key names a sampler's Params only where
they differ from these, so that completions cached with exactly these keep their folder names
and a user's cache stays valid. Fixed values (``reflectance_step`` 1.0: the step not scaled;
``jump_n_sample`` 1: no resampling), not the defaults: a changed default gets its own folder."""
_UNKEYED_QUICK_STEPS = {"score_sde": 20, "repaint": 10, "mcg": 20, "mcg_ddim": 10}


_UNKEYED_PASTE = {"seamless": False, "posterior_samples": 1}
"""The completion settings a sampler's cache key leaves out: a plain paste of one draw."""


def _unkeyed_params(method: str, quick: bool, repaint_levels: int) -> dict:
    """``_UNKEYED_PARAMS`` of ``method`` for a run's --quick and --repaint-levels."""
    params = dict(_UNKEYED_PARAMS[method])
    if quick:
        params["num_steps"] = _UNKEYED_QUICK_STEPS[method]
        if method == "repaint":
            params.update(jump_length=3, jump_n_sample=2)
    elif method == "repaint":
        params["num_steps"] = repaint_levels
    return params


def _train_mean_maps(data: Path, res: int) -> np.ndarray:
    """The per-texel mean of the train split's maps of dataset ``data`` at ``res`` px, (res,
    res, 10) float32 in model space (``from_network``): the "train mean maps" baseline."""
    import torch

    from relightify.data import PackedSplit

    train = PackedSplit(data, "train", res)
    mean = torch.zeros(10, res, res)
    step = 64
    for start in range(0, len(train), step):
        maps, _ = train.batch(range(start, min(start + step, len(train))))
        mean += from_network(maps).sum(0)
    return (mean / len(train)).permute(1, 2, 0).numpy().astype(np.float32)


def _key(value) -> str:
    return hashlib.sha256(json.dumps(value, sort_keys=True, default=str).encode()).hexdigest()[:12]


def _file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


class Evaluation:
    """Loads what the methods need once; serves cached inputs and completions."""

    def __init__(self, cfg: EvalConfig) -> None:
        import torch

        from relightify.model import DEFAULT_CHECKPOINT, LatentModel

        torch.set_num_threads(max(1, cfg.threads))
        self.cfg = cfg
        self.manifest = read_manifest(cfg.data)
        self.uvdb: list[ProtocolInputs] | None = None
        if cfg.uvdb is None:
            exclude: set[str] = set()
            for other in cfg.exclude_train_of:
                exclude |= set(read_manifest(other)["splits"]["train"]["subjects"])
            if cfg.ids:
                self.records = pick_samples(self.manifest, cfg.split, cfg.ids)
            else:
                self.records = choose_samples(self.manifest, cfg.split, cfg.num_samples(),
                                              exclude)  # fmt: skip
        checkpoint = Path(cfg.checkpoint or DEFAULT_CHECKPOINT)
        needs_model = any(m in M.SAMPLERS for m in cfg.methods)
        self.model = LatentModel.from_checkpoint(checkpoint) if needs_model else None
        res = self.model.res if self.model is not None else 64
        self.protocol = ProtocolConfig(**{**asdict(cfg.protocol()), "res": res})
        mean_maps = _train_mean_maps(cfg.data, res)
        from datagen.face_model import FaceModel

        layout = FaceModel.default().face_mask_texture(res)
        if cfg.posterior_samples < 1:
            raise ValueError(f"--posterior-samples must be at least 1, got {cfg.posterior_samples}")
        overrides = M.parse_sampler_overrides(cfg.sampler_param, cfg.methods)
        self.context = M.Context(mean_maps, layout, self.model, cfg.quick, cfg.repaint_levels,
                                 cfg.seamless, cfg.posterior_samples, overrides)  # fmt: skip
        # The inputs depend on the dataset as much as on the protocol: two datasets share
        # sample ids (subject index and map slot) but not their subjects' maps or lighting.
        # Keyed by the manifest's config and samples, not its bytes (its code_version stamp
        # changes whenever a finished dataset is re-merged at another commit).
        dataset = _key([self.manifest.get("config"), self.manifest.get("samples")])
        root = cfg.cache / f"protocol-{self.protocol.key()}-{dataset}"
        self.true_protocol = ProtocolConfig(**{**asdict(self.protocol), "fitted": False})
        self.true_input_dir = (cfg.cache / f"protocol-{self.true_protocol.key()}-{dataset}"
                               / "inputs")  # fmt: skip
        self.detector = None
        if cfg.uvdb is not None:
            from evaluation.uvdb import load_uvdb

            self.uvdb = load_uvdb(cfg.uvdb, res, layout, cfg.uvdb_paper_split, cfg.cache,
                                  self.protocol)  # fmt: skip
            self.records = [{"id": inputs.sample_id} for inputs in self.uvdb]
            # Keyed by the views too: a changed or refitted photo must not reuse completions.
            views = hashlib.sha256()
            for inputs in self.uvdb:
                for yaw in inputs.partial:
                    views.update(inputs.partial[yaw].tobytes() + inputs.known[yaw].tobytes())
            root = cfg.cache / f"uvdb-{_key([str(cfg.uvdb.resolve()), res, views.hexdigest()])}"
        self.input_dir = root / "inputs"
        ckpt = _file_digest(checkpoint) if self.model is not None else None
        self.method_dirs = {m: root / f"{m}-{_key(self._method_key(m, ckpt))}" for m in cfg.methods}

    def _method_key(self, method: str, ckpt: str | None) -> list:
        """Everything that changes a method's completions. A sampler's paste and draws and its
        resolved ``Params`` enter only where they differ from ``_UNKEYED_PASTE`` and
        ``_UNKEYED_PARAMS``, so that the folders cached without them stay valid; any other
        setting, a changed default included, never reuses them."""
        cfg = self.cfg
        key = [method, ckpt, cfg.quick, cfg.repaint_levels, cfg.seed, cfg.data]
        if method in M.SAMPLERS:
            extra = {"seamless": cfg.seamless, "posterior_samples": cfg.posterior_samples}
            if extra != _UNKEYED_PASTE:
                key.append(extra)
            params = asdict(M.sampler_params(method, cfg.quick, cfg.repaint_levels,
                                             self.context.sampler_overrides))  # fmt: skip
            if params != _unkeyed_params(method, cfg.quick, cfg.repaint_levels):
                key.append({"params": params})
        return key

    def inputs(self, record: dict, index: int) -> ProtocolInputs:
        if self.uvdb is not None:
            return self.uvdb[index]
        path = self.input_dir / f"{record['id']}.npz"
        if path.is_file():
            return ProtocolInputs.load(path)
        true_path = self.true_input_dir / f"{record['id']}.npz"
        if self.protocol.fitted and true_path.is_file():
            inputs = ProtocolInputs.load(true_path)
        else:
            inputs = build_inputs(self.cfg.data, self.manifest, record, self.true_protocol,
                                  seed=self.cfg.seed + index)  # fmt: skip
            inputs.save(true_path)
        if self.protocol.fitted:
            from datagen.face_detect import DlibDetector
            from evaluation.fitted import fitted_inputs

            self.detector = self.detector or DlibDetector()
            inputs = fitted_inputs(inputs, self.protocol, self.detector)
            inputs.save(path)
        return inputs

    def sample_seed(self, index: int) -> int:
        """The seed of every method's completions of the run's ``index``-th sample."""
        return self.cfg.seed * 1000 + index

    def completions(self, method: str, inputs: ProtocolInputs, index: int) -> dict:
        path = self.method_dirs[method] / f"{inputs.sample_id}.npz"
        seed = self.sample_seed(index)
        cached = read_cached(path, seed)
        if cached is not None:
            return {"maps": cached["maps"], "calls": float(cached["calls"]),
                    "seconds": float(cached["seconds"])}  # fmt: skip
        batch = batch_of(inputs)
        result = M.run_method(method, batch, self.context, seed=seed)
        record = {
            "maps": result.maps.astype(np.float32),
            "calls": result.model_calls,  # every call denoises the whole batch
            "seconds": result.seconds / len(batch),
        }
        write_cached(path, record, seed)
        return record


def samples_noun(cfg: EvalConfig, out: Path) -> str:
    """What the tables call the scored samples: "test samples", "val samples" (``--split``) or
    "UVDB faces" (``--uvdb``); when they are rebuilt from ``out/metrics.csv``
    (``--from-metrics``), as the run that computed them says in ``out/config.json``."""
    split, uvdb = cfg.split, cfg.uvdb
    saved = Path(out) / "config.json"
    if cfg.from_metrics and saved.is_file():
        run = json.loads(saved.read_text())
        split, uvdb = run.get("split", split), run.get("uvdb", uvdb)
    return "UVDB faces" if uvdb else f"{split} samples"


def config_of_run(folder: Path) -> EvalConfig:
    """The ``EvalConfig`` that made the evaluation run ``folder``, rebuilt from its
    ``config.json`` (its ``out`` pointed nowhere and no progress bar), so that an analysis can
    read the same samples, inputs and cached completions back (``Evaluation(cfg)``)."""
    saved = json.loads((Path(folder) / "config.json").read_text())
    fields = {f.name for f in dataclasses.fields(EvalConfig)}
    kw = {k: v for k, v in saved.items() if k in fields and k not in ("out", "command")}
    for name in ("data", "cache", "checkpoint", "uvdb"):
        if kw.get(name) is not None:
            kw[name] = Path(kw[name])
    for name in ("ids", "methods", "sampler_param", "yaws"):
        if name in kw:
            kw[name] = tuple(kw[name])
    kw["exclude_train_of"] = tuple(Path(p) for p in kw.get("exclude_train_of", ()))
    return EvalConfig(**{**kw, "out": Path("/nonexistent"), "progress": False})


def read_cached(path: Path, seed: int) -> dict[str, np.ndarray] | None:
    """The arrays of a cached completion file made with ``seed``; None when there is none, or
    when it was made with another seed (the sample sat at another position of an earlier run's
    ``--ids``; it is then made again). A file without a recorded seed is taken as it is."""
    if not path.is_file():
        return None
    with np.load(path, allow_pickle=False) as z:
        record = {k: z[k] for k in z.files}
    if "seed" in record and int(record.pop("seed")) != seed:
        return None
    return record


def write_cached(path: Path, record: dict, seed: int) -> None:
    """Write a completion file atomically, with the seed that made it."""
    with atomic_path(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, **record, seed=np.int64(seed))


def batch_of(inputs: ProtocolInputs) -> M.Batch:
    """Every view of a sample as one batch of the methods (in the order of ``inputs.partial``)."""
    yaws = list(inputs.partial)
    return M.Batch(
        np.stack([inputs.partial[y] for y in yaws]),
        np.stack([inputs.known[y] for y in yaws]),
        np.repeat(inputs.face_mask[None], len(yaws), 0),
        np.stack([inputs.normals(y) for y in yaws]),
    )


def score(inputs: ProtocolInputs, yaw: int, method: str, maps: np.ndarray, calls: float,
          seconds: float) -> Row:  # fmt: skip
    """One metrics row: ``maps`` (res, res, 10) in model space, completed from the ``yaw``
    view of ``inputs``, scored over the face region (``docs/protocol.md``)."""
    face = inputs.face_mask
    known = inputs.known[yaw] & face
    hidden = inputs.hidden(yaw)
    t = slice(*MAP_CHANNELS["texture"])
    texture, truth_t, fused = maps[..., t], inputs.truth[..., t], inputs.fused_texture
    figures = {}
    for name in ("diffuse_albedo", "specular_albedo", "normals"):
        if not inputs.has_reflectance:
            figures[f"psnr_{name}"] = figures[f"ssim_{name}"] = float("nan")
            continue
        c = slice(*MAP_CHANNELS[name])
        figures[f"psnr_{name}"] = psnr_region(maps[..., c], inputs.truth[..., c], face)
        figures[f"ssim_{name}"] = ssim_region(maps[..., c], inputs.truth[..., c], face)
    if inputs.has_reflectance:
        c = slice(*MAP_CHANNELS["diffuse_albedo"])
        albedo, truth = maps[..., c], inputs.truth[..., c]
        figures["psnr_si_diffuse_albedo"] = psnr_gain_invariant(albedo, truth, face)
        figures["psnr_wb_diffuse_albedo"] = psnr_gain_invariant(albedo, truth, face, True)
    else:
        figures["psnr_si_diffuse_albedo"] = figures["psnr_wb_diffuse_albedo"] = float("nan")
    return Row(
        inputs.sample_id, inputs.subject, inputs.envmap, envmap_family(inputs.envmap), method,
        yaw, float(known.sum() / max(face.sum(), 1)),
        psnr_region(texture, fused, face), ssim_region(texture, fused, face),
        psnr_region(texture, fused, hidden), psnr_region(inputs.partial[yaw], fused, known),
        psnr_region(texture, truth_t, face), ssim_region(texture, truth_t, face),
        psnr_region(inputs.partial[yaw], truth_t, known), **figures,
        model_calls=calls, seconds=seconds,
    )  # fmt: skip


def evaluate(cfg: EvalConfig, extra_methods=None, examples: list | None = None,
             fits: list | None = None) -> list[Row]:  # fmt: skip
    """Every chosen sample x method x yaw, scored; ``extra_methods`` maps a name to a function
    (inputs, yaw, context) -> maps (res, res, 10) for baselines scored beside the methods.
    ``examples``: if given, gets (inputs, {method: maps (yaws, res, res, 10)}) of the first
    sample, for a figure. ``fits``: if given, gets one dict per sample and photographed yaw of
    a fitted geometry (``fit_rows``)."""
    from tqdm import tqdm

    ev = Evaluation(cfg)
    rows: list[Row] = []
    methods = list(cfg.methods)
    total = len(ev.records) * (len(methods) + 1)
    bar = tqdm(total=total, desc="evaluation", unit="step", disable=not cfg.progress,
               dynamic_ncols=True)  # fmt: skip
    for index, record in enumerate(ev.records):
        bar.set_postfix_str(f"{record['id']}: inputs")
        inputs = ev.inputs(record, index)
        if fits is not None:
            fits += fit_rows(inputs)
        bar.update(1)
        if not inputs.partial:  # a fitted sample none of whose photos had a detected face
            bar.update(len(methods))
            continue
        shown: dict[str, np.ndarray] = {}
        for method in methods:
            bar.set_postfix_str(f"{record['id']}: {method}")
            done = ev.completions(method, inputs, index)
            shown[method] = done["maps"]
            for j, yaw in enumerate(inputs.partial):
                rows.append(score(inputs, yaw, method, done["maps"][j], done["calls"],
                                  done["seconds"]))  # fmt: skip
            bar.update(1)
        for name, fn in (extra_methods or {}).items():
            maps = [fn(inputs, yaw, ev.context) for yaw in inputs.partial]
            pairs = zip(inputs.partial, maps, strict=True)
            rows += [score(inputs, yaw, name, m, 0.0, 0.0) for yaw, m in pairs]
            shown[name] = np.stack(maps)
        if examples is not None and not examples:
            examples.append((inputs, shown))
    bar.close()
    if not rows:
        raise ProtocolError("no sample has an input: no photo had a detected face (--fitted; "
                            "each photo's record is in the inputs' cache)")  # fmt: skip
    return rows


# ----------------------------------------------------------------------------- metrics.csv

FIT_COLUMNS = ("sample", "yaw", "fitted", "reason", "detector_score", "landmark_error_px",
               "landmark_error_iod", "yaw_deg", "pitch_deg", "roll_deg", "known_iou_vs_true",
               "psnr_shared_vs_true")  # fmt: skip
"""Columns of ``fits.csv``: ``fitted`` 1 or 0; the fit's landmark error against the detected
landmarks; the fitted pose; the fitted view against the true-geometry view of the same photo
(IoU of the known masks, PSNR on the texels both observe; empty for a UVDB photo)."""


def fit_rows(inputs: ProtocolInputs) -> list[dict]:
    """One ``fits.csv`` line per photographed yaw of a fitted sample (none for the true
    geometry), in ``FIT_COLUMNS``."""
    rows = []
    for yaw, info in inputs.fits.items():
        row = {c: info.get(c, float("nan")) for c in FIT_COLUMNS}
        row.update(sample=inputs.sample_id, yaw=yaw, fitted=int(bool(info["fitted"])),
                   reason=info.get("reason", ""))  # fmt: skip
        rows.append(row)
    return rows


def read_fits(out: Path) -> list[dict]:
    """``out/fits.csv`` with numbers parsed; [] when the run used the true geometry."""
    path = out / "fits.csv"
    if not path.is_file():
        return []
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k in FIT_COLUMNS:
            if k not in ("sample", "reason"):
                r[k] = float(r[k]) if r[k] != "" else float("nan")
        r["yaw"], r["fitted"] = int(r["yaw"]), int(r["fitted"])
    return rows


def write_metrics(rows: list, path: Path, row_type: type = Row) -> None:
    """Rows of a dataclass (``Row`` by default) as a CSV, one column per field, atomically."""
    names = list(row_type.__dataclass_fields__)
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(names)
        for r in rows:
            writer.writerow([_cell(getattr(r, n)) for n in names])


def _cell(value):
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.6g}"
    return value


def read_metrics(path: Path) -> list[dict]:
    """metrics.csv -> list of dicts with numbers parsed (``--from-metrics``)."""
    if not path.is_file():
        raise ProtocolError(f"{path}: no metrics.csv to rebuild the tables from")
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k, v in r.items():
            if k in ("sample", "subject", "envmap", "family", "method"):
                continue
            r[k] = float(v)
        r["yaw"] = int(r["yaw"])
    return rows


# ----------------------------------------------------------------------------- the commands


def draw_examples(path: Path, inputs: ProtocolInputs, shown: dict[str, np.ndarray]) -> None:
    """One row per yaw of one sample: the photo, the partial texture, each method's texture,
    diffuse albedo, specular albedo and normals as separate rows below, and the truths."""
    from uvmaps.figures import image_grid

    yaws = list(inputs.partial)
    t, ad = slice(*MAP_CHANNELS["texture"]), slice(*MAP_CHANNELS["diffuse_albedo"])
    rows, labels = [], []
    for j, yaw in enumerate(yaws):
        textures = [maps[j][..., t] for maps in shown.values()]
        rows.append([inputs.photos[yaw], inputs.partial[yaw], *textures, inputs.fused_texture])
        labels.append(f"yaw {yaw}°")
    rows.append([None, None, *[maps[0][..., ad] for maps in shown.values()],
                 inputs.truth[..., ad]])  # fmt: skip
    labels.append(f"diffuse albedo\n(from yaw {yaws[0]}°)")
    titles = ["photo", "partial", *shown, "truth (multi-view T; Ad)"]
    image_grid(path, rows, col_titles=titles, row_labels=labels, panel_size=(1.6, 1.7),
               title=f"{inputs.sample_id} under {inputs.envmap}", fontsize=7)  # fmt: skip


NAMED_SPLIT = "test_named"  # = datagen.dataset.plan.NAMED_TEST (a test checks)
NAMED_SUFFIX = " · named lights"
"""Appended to a method's name in the rows of the NAMED_SPLIT samples (out-of-family light)."""


def named_split_config(cfg: EvalConfig) -> EvalConfig | None:
    """The config that scores the dataset's NAMED_SPLIT samples beside the test split's (same
    settings, ``--samples`` of them), or None when the run does not take them (another split,
    explicit ``--ids``, UVDB, --no-named-lights, or a dataset without that split)."""
    if not cfg.named_lights or cfg.split != "test" or cfg.ids or cfg.uvdb is not None:
        return None
    manifest_path = Path(cfg.data) / "manifest.json"
    if not manifest_path.is_file():
        return None
    if NAMED_SPLIT not in read_manifest(cfg.data).get("splits", {}):
        return None
    return dataclasses.replace(cfg, split=NAMED_SPLIT)


def metrics_rows(cfg: EvalConfig, out: Path, extra_methods=None) -> list[dict]:
    """The rows of ``out/metrics.csv``: computed first (and written with ``config.json``,
    ``examples.png``, a figure of the first sample, and with a fitted geometry ``fits.csv``)
    unless ``--from-metrics``. The NAMED_SPLIT samples' rows follow the test split's, their
    methods named with NAMED_SUFFIX (:func:`named_split_config`)."""
    problem = output_folder_problem(out)
    if problem:
        raise ValueError(problem)
    if not cfg.from_metrics:
        examples: list = []
        fits: list[dict] = []
        rows = evaluate(cfg, extra_methods, examples, fits)
        named = named_split_config(cfg)
        if named is not None:
            for row in evaluate(named, extra_methods):  # its fits are not tabled
                rows.append(dataclasses.replace(row, method=row.method + NAMED_SUFFIX))
        out.mkdir(parents=True, exist_ok=True)
        write_metrics(rows, out / "metrics.csv")
        if fits:
            with atomic_path(out / "fits.csv") as tmp, open(tmp, "w", newline="") as f:
                writer = csv.DictWriter(f, FIT_COLUMNS)
                writer.writeheader()
                writer.writerows({k: _cell(v) for k, v in r.items()} for r in fits)
        else:  # a true-geometry run into a folder of a fitted one: no stale fits.csv
            (out / "fits.csv").unlink(missing_ok=True)
        draw_examples(out / "examples.png", *examples[0])
        write_config(out / "config.json", cfg)
    return read_metrics(out / "metrics.csv")


def command_main(name: str, config_type: type, run, doc: str, argv: list[str] | None) -> int:
    """A table command's ``main``: parse, run, print the tables; one-line errors, exit 2."""
    from uvmaps.cli import cli_main

    def run_and_show(cfg) -> Path:
        out = run(cfg)
        print((out / "table.md").read_text())
        return out

    return cli_main(name, config_type, run_and_show, lambda _cfg, out: f"wrote {out}/",
                    (ValueError, OSError), argv, doc.splitlines()[0])  # fmt: skip
