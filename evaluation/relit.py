"""``python -m evaluation.relit``: the reconstructed reflectance relit under new light, beside
the truth (the paper's relit comparison figures), with the relit-image error as its own table.

Synthetic protocol (default): for the first ``--samples`` test subjects of ``--data`` (as the
table commands choose them), the reflectance maps of each row are rendered with Mitsuba
(``relightify.reconstruct.views.relit_render``: each held-out map normalised to mean radiance
1, camera-encoded) through the subject's true geometry, from the protocol's yaw-0 camera and from
a second camera at ``--view-yaw`` degrees, with the same seed for every row. Rows: the ground
truth (the sample's own maps at the model's resolution), each of ``--algorithms`` (the cached
completion of the ``--yaw`` unwrap, ``evaluation.runner.Evaluation``), and the baselines of the
reflectance table (``evaluation.reflectance_psnr.BASELINES``). Columns: the test split's
environment maps (``--envmaps`` for others; a tone-mapped thumbnail above each) and the second
view under the sample's own map. Under every render: its PSNR / SSIM against the ground truth's
render of the same column over the face pixels (rendered pixels whose surface point lies in the
layout's face region). Writes into ``--out`` (default ``results/relit``): ``<sample>.png`` (one
grid per subject), ``relit_metrics.csv`` (sample, method, envmap, family, view, psnr, ssim),
``table.md`` (per method; per method and family; per method and view), ``summary.png`` and
``config.json``. Renders are cached by a digest of everything that determines them
(``--cache``/relit), so a killed run resumes.

Reconstruction folders (``--reconstructions DIR``, from ``python -m relightify.reconstruct``):
one grid, ``reconstructions.png``, a row per photo: the photo, the fit (detected landmarks green,
fitted red), the textured view over the photo (``render_input_view.png``) and the saved
reflectance PNGs relit from the fitted camera under each map, over the photo. No truth, no
scores.

    python -m evaluation.relit --threads 1
    python -m evaluation.relit --quick --out /tmp/relit
    python -m evaluation.relit --reconstructions out/faces --out results/relit_photos
"""

from __future__ import annotations

import csv
import hashlib
import json
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datagen.dataset.inputs import GENERATED_FOLDER as GENERATED
from evaluation.tables import Table, mean_of
from uvmaps.cli import write_config
from uvmaps.conventions import MAP_CHANNELS
from uvmaps.image_io import atomic_path, output_folder_problem

__all__ = ["RelitConfig", "face_pixels", "main", "make_tables", "reflectance_maps", "run"]

REFLECTANCE = ("diffuse_albedo", "specular_albedo", "normals")
TRUTH = "ground truth"
BACKGROUND = 1.0
"""Grey level behind the face in the renders (white)."""


@dataclass
class RelitConfig:
    data: Path = Path("data/compact")
    """Dataset folder of the checkpoint's training (its test split is rendered)."""
    checkpoint: Path | None = None
    """A ``model.safetensors``; default: ``relightify.model.DEFAULT_CHECKPOINT``."""
    out: Path | None = None
    """Output folder; default ``results/relit``."""
    cache: Path = Path("results/cache")
    """Shared cache of protocol inputs and completions; renders go to ``CACHE/relit``."""
    samples: int = 3
    """Test subjects (one grid each)."""
    algorithms: tuple[str, ...] = ("mcg_ddim", "repaint")
    """The model's samplers whose completions are relit (``evaluation.methods.SAMPLERS``): the
    default one (``relightify.complete.DEFAULT_ALGORITHM``) and RePaint."""
    yaw: int = 0
    """The view whose unwrap is completed."""
    envmaps: tuple[str, ...] = ()
    """Environment maps of the columns (shipped names); default: the first test-split map of
    each lighting family (the dataset's generated maps where it made them)."""
    view_yaw: float = 30.0
    """Yaw in degrees of the second view (under the sample's own map)."""
    render_size: int = 128
    """Renders are render_size x render_size pixels."""
    spp: int = 32
    seed: int = 0
    """Seed of the completions (the renders all use Mitsuba's seed 0)."""
    threads: int = 2
    """torch CPU threads."""
    reconstructions: Path | None = None
    """Folders of ``relightify.reconstruct`` instead of the synthetic protocol."""
    quick: bool = False
    """1 subject, 2 maps, 48 px renders at 4 spp, few sampler steps (a smoke run)."""
    progress: bool = True

    def effective(self) -> RelitConfig:
        """The settings actually used (``--quick`` shrinks them)."""
        if not self.quick:
            return self
        from dataclasses import replace

        return replace(self, samples=1, render_size=48, spp=4)


@dataclass
class RelitRow:
    """One line of relit_metrics.csv."""

    sample: str
    method: str
    envmap: str
    family: str
    view: str
    psnr: float
    ssim: float


def reflectance_maps(maps: np.ndarray) -> dict[str, np.ndarray]:
    """A quadruple (H, W, 10) in model space -> {diffuse_albedo (sRGB), specular_albedo
    (linear), normals ((n + 1) / 2)}, the maps ``relit_render`` takes. The normals are
    renormalised (a sampler's are not exactly unit), a vanishing one replaced by (0, 0, 1)."""
    from uvmaps.conventions import decode_normals, encode_normals

    out = {name: maps[..., slice(*MAP_CHANNELS[name])] for name in REFLECTANCE}
    n = decode_normals(out["normals"]).astype(np.float64)
    length = np.linalg.norm(n, axis=-1, keepdims=True)
    n = np.where(length > 1e-3, n / np.maximum(length, 1e-3), [0.0, 0.0, 1.0])
    out["normals"] = encode_normals(n).astype(np.float32)
    return out


def face_pixels(mesh, camera, layout: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels of ``camera`` whose ray hits ``mesh`` at a UV inside ``layout``
    ((R, R) bool texture, row 0 at v = 1)."""
    from relightify.reconstruct.views import geometry_buffers

    buffers = geometry_buffers(mesh, camera)
    r = layout.shape[0]
    col = np.clip((buffers.uv[..., 0] * r).astype(int), 0, r - 1)
    row = np.clip(((1.0 - buffers.uv[..., 1]) * r).astype(int), 0, r - 1)
    return buffers.covered & layout[row, col]


def _digest(*parts) -> str:
    h = hashlib.sha256()
    for p in parts:
        if isinstance(p, np.ndarray):
            h.update(np.ascontiguousarray(p).tobytes())
            h.update(str((p.dtype, p.shape)).encode())
        else:
            h.update(json.dumps(p, sort_keys=True, default=str).encode())
    return h.hexdigest()[:20]


class RenderCache:
    """``relit_render`` results on disk, keyed by a digest of the mesh, maps, camera, map name
    and sample count (each file written atomically)."""

    def __init__(self, folder: Path) -> None:
        self.folder = folder
        self.rendered = 0
        self.seconds = 0.0

    def render(self, mesh, maps: dict, camera, envmap: str, spp: int) -> np.ndarray:
        from relightify.reconstruct.views import relit_render

        key = _digest(mesh.vertices, mesh.faces, *[maps[n].astype(np.float32) for n in REFLECTANCE],
                      np.asarray(camera.K), np.asarray(camera.R), np.asarray(camera.t),
                      [camera.width, camera.height, envmap, spp])  # fmt: skip
        path = self.folder / f"{key}.npy"
        if path.is_file():
            return np.load(path)
        start = time.perf_counter()
        background = np.full((camera.height, camera.width, 3), BACKGROUND, np.float32)
        image = relit_render(mesh, maps, camera, envmap, spp, background).astype(np.float32)
        self.seconds += time.perf_counter() - start
        self.rendered += 1
        self.folder.mkdir(parents=True, exist_ok=True)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.save(f, image)
        return image


def _envmap_stem(name: str, data: Path | None = None) -> str:
    """A shipped map's name, or the path of a map the dataset generated (``data/GENERATED``)."""
    from envmaps import DEFAULT_FOLDER

    stem = Path(name).stem
    if (DEFAULT_FOLDER / f"{stem}.exr").is_file():
        return stem
    if data is not None and (Path(data) / GENERATED / f"{stem}.exr").is_file():
        return str(Path(data) / GENERATED / f"{stem}.exr")
    raise ValueError(f"environment map {name}: no {stem}.exr among the shipped maps in "
                     f"{DEFAULT_FOLDER} or the dataset's generated maps")  # fmt: skip


def _thumbnail(stem: str, width: int = 128) -> np.ndarray:
    """A tone-mapped (sRGB) latitude-longitude thumbnail of a map (a shipped map's name or a
    path), (width / 2, width, 3)."""
    from envmaps import DEFAULT_FOLDER, normalise_exposure, read_envmap
    from envmaps.generate import tone_map

    path = Path(stem) if Path(stem).suffix else DEFAULT_FOLDER / f"{stem}.exr"
    env = tone_map(normalise_exposure(read_envmap(path)))
    h, w = env.shape[:2]
    rows = (np.arange(width // 2) * h // (width // 2)).astype(int)
    cols = (np.arange(width) * w // width).astype(int)
    return np.clip(env[rows][:, cols], 0.0, 1.0).astype(np.float32)


def _captioned(image: np.ndarray, text: str) -> np.ndarray:
    """``image`` (H, W, 3) in [0, 1] with ``text`` printed in a white strip under it."""
    from PIL import Image, ImageDraw, ImageFont

    w = image.shape[1]
    lines = text.count("\n") + 1
    size = max(8, w // 11)
    strip = Image.new("RGB", (w, int(size * 1.25 * lines + size * 0.5)), "white")
    draw = ImageDraw.Draw(strip)
    try:
        font = ImageFont.load_default(size=size)
    except TypeError:  # Pillow without FreeType sizes
        font = ImageFont.load_default()
    draw.multiline_text((w / 2, size * 0.25), text, fill="black", font=font, anchor="ma",
                        align="center", spacing=size // 4)  # fmt: skip
    below = np.asarray(strip, np.float32) / 255.0
    return np.concatenate([np.clip(image, 0, 1), below], 0)


# ----------------------------------------------------------------------------- synthetic


def _columns(cfg: RelitConfig, manifest: dict) -> list[str]:
    """The column maps: ``--envmaps``, else the test split's (the first two with --quick)."""
    from envmaps import envmap_family

    names = list(cfg.envmaps)
    if not names:
        test = sorted(manifest.get("splits", {}).get("test", {}).get("envmaps", []))
        first: dict[str, str] = {}
        for name in test:  # one map per lighting family: the first of each, by name
            first.setdefault(envmap_family(name), name)
        names = sorted(first.values())
        names = names[:2] if cfg.quick else names
    if not names:
        raise ValueError(f"{cfg.data}/manifest.json names no test-split maps; pass --envmaps")
    return [_envmap_stem(n, cfg.data) for n in names]


def _eval_config(cfg: RelitConfig):
    from evaluation.protocol import YAWS
    from evaluation.runner import EvalConfig

    yaws = (0, 60, -60) if cfg.quick else (cfg.yaw,)  # --quick: EvalConfig's own yaws
    if cfg.yaw not in yaws or cfg.yaw not in YAWS:
        raise ValueError(f"--yaw {cfg.yaw}: not a protocol view; choose one of "
                         f"{list(yaws if cfg.quick else YAWS)}")  # fmt: skip
    return EvalConfig(data=cfg.data, checkpoint=cfg.checkpoint, cache=cfg.cache,
                      samples=cfg.samples, methods=tuple(cfg.algorithms), yaws=yaws,
                      seed=cfg.seed, threads=cfg.threads, quick=cfg.quick,
                      progress=False)  # fmt: skip


def _scores(image: np.ndarray, truth: np.ndarray, region: np.ndarray) -> tuple[float, float]:
    from evaluation.metrics import psnr_region, ssim_region

    return psnr_region(image, truth, region), ssim_region(image, truth, region)


def _caption_of(method: str, psnr: float, ssim: float) -> str:
    if method == TRUTH:
        return "reference"
    return f"{psnr:.2f} dB\nSSIM {ssim:.3f}"


def _synthetic(cfg: RelitConfig, out: Path) -> list[RelitRow]:
    from tqdm import tqdm

    from datagen.face_model import FaceModel
    from datagen.uv_raster import rasterize_uv
    from envmaps import envmap_family
    from evaluation import methods as M
    from evaluation.protocol import ProtocolConfig, protocol_camera, subject_mesh
    from evaluation.reflectance_psnr import BASELINES
    from evaluation.runner import Evaluation
    from uvmaps.figures import image_grid

    unknown = [a for a in cfg.algorithms if a not in M.SAMPLERS]
    if unknown:
        raise ValueError(f"--algorithms {unknown}: not samplers; choose from {list(M.SAMPLERS)}")
    ev = Evaluation(_eval_config(cfg))
    columns = _columns(cfg, ev.manifest)
    renders = RenderCache(cfg.cache / "relit")
    layout = FaceModel.default().face_mask_texture(256)
    geometry = ProtocolConfig()
    records = ev.records[: cfg.samples]
    rows: list[RelitRow] = []
    bar = tqdm(total=len(records), desc="relit", unit="subject", disable=not cfg.progress)
    for index, record in enumerate(records):
        inputs = ev.inputs(record, index)
        shown = {TRUTH: inputs.truth}
        view_index = list(inputs.partial).index(cfg.yaw)
        for name in cfg.algorithms:
            shown[name] = ev.completions(name, inputs, index)["maps"][view_index]
        for name, baseline in BASELINES.items():
            shown[name] = baseline(inputs, cfg.yaw, ev.context)
        mesh = subject_mesh(ev.manifest, inputs.subject)
        raster = rasterize_uv(mesh, 128)
        target = raster.position[raster.face_mask].mean(0).astype(np.float64)
        own = _envmap_stem(inputs.envmap, cfg.data)
        views = [("yaw 0°", 0.0, m) for m in columns] + [
            (f"yaw {cfg.view_yaw:g}°", cfg.view_yaw, own)
        ]
        grid: dict[str, list] = {m: [] for m in shown}
        for view, yaw, envmap in views:
            camera = protocol_camera(yaw, 0.0, target, geometry, cfg.render_size)
            region = face_pixels(mesh, camera, layout)
            truth = renders.render(mesh, reflectance_maps(inputs.truth), camera, envmap, cfg.spp)
            for method, maps in shown.items():
                image = renders.render(mesh, reflectance_maps(maps), camera, envmap, cfg.spp)
                psnr, ssim = _scores(image, truth, region)
                rows.append(RelitRow(inputs.sample_id, method, Path(envmap).stem,
                                     envmap_family(envmap), view, psnr, ssim))  # fmt: skip
                grid[method].append(_captioned(image, _caption_of(method, psnr, ssim)))
        header = {f"{envmap_family(m)}\n{Path(m).stem}" + ("" if v == "yaw 0°" else f"\n{v}"):
                  _thumbnail(m) for v, _, m in views}  # fmt: skip
        labels = ["light", *[f"{m} (ours)" if m in cfg.algorithms else m for m in shown]]
        image_grid(out / f"{inputs.sample_id}.png", [header, *grid.values()], row_labels=labels,
                   panel_size=(1.55, 1.75), fontsize=6.5, label_fontsize=7,
                   title=f"{inputs.sample_id}: relit from the {cfg.yaw}° unwrap "
                         f"(own light {own})")  # fmt: skip
        bar.update(1)
    bar.close()
    if cfg.progress:
        print(f"relit: {renders.rendered} renders in {renders.seconds:.0f} s (others cached)")
    return rows


def write_rows(rows: list[RelitRow], path: Path) -> None:
    from evaluation.runner import write_metrics

    write_metrics(rows, path, RelitRow)


def make_tables(rows: list[dict]) -> list[Table]:
    """Mean relit PSNR / SSIM per method, per method and family (yaw-0 view), and per method
    and view; the ground truth (scored against itself) left out."""
    scored = [r for r in rows if r["method"] != TRUTH]
    methods = list(dict.fromkeys(r["method"] for r in scored))
    samples = len({r["sample"] for r in scored})
    overall = Table(f"Relit-image error against the ground truth's render ({samples} test "
                    "subjects, face pixels)", ["method", "PSNR", "SSIM", "renders"])  # fmt: skip
    for m in methods:
        n = sum(r["method"] == m for r in scored)
        overall.add(m, mean_of(scored, "psnr", method=m), mean_of(scored, "ssim", method=m), n)
    front = [r for r in scored if r["view"] == "yaw 0°"]
    families = list(dict.fromkeys(r["family"] for r in front))
    by_family = Table("PSNR (dB) per lighting family, yaw-0 view", ["method", *families])
    for m in methods:
        by_family.add(m, *[mean_of(front, "psnr", method=m, family=f) for f in families])
    views = list(dict.fromkeys(r["view"] for r in scored))
    by_view = Table("PSNR / SSIM per view (the second view under each sample's own map)",
                    ["method", *[f"{v} {s}" for v in views for s in ("PSNR", "SSIM")]])  # fmt: skip
    for m in methods:
        by_view.add(m, *[mean_of(scored, k, method=m, view=v) for v in views
                         for k in ("psnr", "ssim")])  # fmt: skip
    return [overall, by_family, by_view]


def _read_rows(path: Path) -> list[dict]:
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r["psnr"], r["ssim"] = float(r["psnr"]), float(r["ssim"])
    return rows


def _summary(path: Path, rows: list[dict]) -> None:
    """Bar chart: mean relit PSNR per method and column (map or second view)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scored = [r for r in rows if r["method"] != TRUTH]
    methods = list(dict.fromkeys(r["method"] for r in scored))
    cols = list(dict.fromkeys((r["family"], r["view"]) for r in scored))
    fig, ax = plt.subplots(figsize=(7.5, 3.2))
    width = 0.8 / max(len(methods), 1)
    for i, m in enumerate(methods):
        means = [mean_of(scored, "psnr", method=m, family=f, view=v) for f, v in cols]
        ax.bar(np.arange(len(cols)) + i * width, means, width, label=m)
    ax.set_xticks(np.arange(len(cols)) + 0.4 - width / 2)
    ax.set_xticklabels([f if v == "yaw 0°" else f"{f}\n{v}" for f, v in cols], fontsize=8)
    ax.set_ylabel("relit PSNR (dB), face pixels")
    ax.legend(fontsize=7)
    subjects = len({r["sample"] for r in scored})
    ax.set_title(f"Relit-image PSNR against the truth's render ({subjects} subjects)", fontsize=9)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=100, format="png", metadata={"Software": None})
    plt.close(fig)


# ----------------------------------------------------------------------------- photos


def _fitted_camera(record: dict, size: int):
    """The fitted camera of a fit.json, scaled so that its longer side is ``size`` pixels."""
    from datagen.camera import Camera

    cam = record["fit"]["camera"]
    w, h = int(cam["width"]), int(cam["height"])
    s = min(1.0, size / max(w, h))
    K = np.diag([s, s, 1.0]) @ np.asarray(cam["K"], np.float64)
    return Camera(K, np.asarray(cam["R"]), np.asarray(cam["t"]), max(1, round(w * s)),
                  max(1, round(h * s))), s  # fmt: skip


def _resized(image: np.ndarray, width: int, height: int) -> np.ndarray:
    from PIL import Image

    data = (np.clip(image, 0, 1) * 255 + 0.5).astype(np.uint8)
    small = Image.fromarray(data).resize((width, height), Image.Resampling.LANCZOS)
    return np.asarray(small, np.float32) / 255.0


def _reconstructions(cfg: RelitConfig, out: Path) -> int:
    from datagen.mesh import load_mesh
    from evaluation.identity import find_reconstructions, photo_of, read_rgb
    from relightify.reconstruct.renders import draw_points
    from uvmaps.figures import image_grid
    from uvmaps.image_io import read_png

    folders = find_reconstructions(cfg.reconstructions)
    maps_names = [_envmap_stem(n) for n in (cfg.envmaps or _PHOTO_ENVMAPS)]
    if cfg.quick and not cfg.envmaps:
        maps_names = maps_names[:2]
    renders = RenderCache(cfg.cache / "relit")
    rows, labels = [], []
    for folder in folders:
        record = json.loads((folder / "fit.json").read_text())
        camera, scale = _fitted_camera(record, cfg.render_size)
        photo = _resized(read_rgb(photo_of(folder)).astype(np.float32) / 255.0,
                         camera.width, camera.height)  # fmt: skip
        overlay = photo.copy()
        for key, colour in (("detected_landmarks", (0.1, 1.0, 0.1)),
                            ("fitted_landmarks", (1.0, 0.2, 0.2))):  # fmt: skip
            draw_points(overlay, np.asarray(record["fit"][key]) * scale, colour, 1 / 200)
        row = {"input": photo, "fit (green: detected, red: fitted)": overlay}
        if (folder / "render_input_view.png").is_file():
            view = read_png(folder / "render_input_view.png")[..., :3]
            row["textured, fitted camera"] = _resized(view, camera.width, camera.height)
        mesh = load_mesh(folder / "mesh.obj")
        maps = {name: read_png(folder / f"{name}.png") for name in REFLECTANCE}
        maps["specular_albedo"] = maps["specular_albedo"][..., :1]
        for name in maps_names:
            image = renders.render(mesh, maps, camera, name, cfg.spp)
            covered = np.any(np.abs(image - BACKGROUND) > 1e-6, axis=-1, keepdims=True)
            row[f"relit: {name}"] = np.where(covered, image, photo)
        rows.append(row)
        labels.append(folder.name)
    image_grid(out / "reconstructions.png", rows, row_labels=labels, panel_size=(1.7, 1.9),
               fontsize=6.5, title="Reconstructions relit from the fitted camera")  # fmt: skip
    return len(rows)


_PHOTO_ENVMAPS = ("interior_warm_01", "overcast_03", "studio_rembrandt", "sunsky_elev70_az160_t2")
"""The columns of --reconstructions by default: one map of each family (data/compact's test
split, held out from the shipped checkpoint's training)."""


# ----------------------------------------------------------------------------- the command


def run(cfg: RelitConfig) -> Path:
    """Write the grids, CSV and tables of the module notes into ``cfg.out``; returns it."""
    import torch

    torch.set_num_threads(max(1, cfg.threads))
    cfg = cfg.effective()
    out = cfg.out or Path("results/relit")
    problem = output_folder_problem(out)
    if problem:
        raise ValueError(problem)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    if cfg.reconstructions is not None:
        _reconstructions(cfg, out)
        md = "# Relit reconstructions\n\n![](reconstructions.png)\n"
    else:
        rows = _synthetic(cfg, out)
        write_rows(rows, out / "relit_metrics.csv")
        saved = _read_rows(out / "relit_metrics.csv")
        _summary(out / "summary.png", saved)
        md = "".join(t.markdown() + "\n" for t in make_tables(saved))
    with atomic_path(out / "table.md") as tmp:
        tmp.write_text(md)
    write_config(out / "config.json", cfg, seconds=round(time.perf_counter() - start, 1))
    return out


def main(argv: list[str] | None = None) -> int:
    from uvmaps.cli import table_main

    return table_main("evaluation.relit", RelitConfig, run, (ValueError, OSError), argv,
                      __doc__.splitlines()[0])  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
