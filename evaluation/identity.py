"""``python -m evaluation.identity``: is the reconstructed face still the person of the photo?

For each reconstruction folder (``relightify.reconstruct``; its ``fit.json`` names the photo)
the dlib face-recognition descriptor of the photo (:class:`datagen.face_detect.FaceEmbedder`)
is compared (L2) with that of three renders of the reconstruction: ``input_view``
(``render_input_view.png``: the completed texture from the fitted camera over the photo),
``yaw30`` (``render_yaw30.png``: 30 degrees of yaw away, white background) and ``relit``
(``render_relit.png``: the reflectance maps under a shipped environment map from the fitted
camera). Under 0.6 is the same person by dlib's threshold.

Inputs: ``--reconstructions DIR`` (folders that exist) and/or ``--photos DIR`` (reconstructed
first into ``OUT/reconstructions``); ``--quick`` reconstructs ``skimage.data.astronaut()`` and
matplotlib's ``grace_hopper.jpg`` with cheap settings. Writes into ``--out`` (default
``results/identity``): ``identity.csv`` (photo, view, distance, under_0.6; an empty distance
where dlib finds no face in the render), ``identity_hist.png`` (the distances per view and the
0.6 line), ``table.md`` (per view: faces found, mean and median distance, share under 0.6)
and ``config.json``. Only saved files are read: the embeddings come from the PNGs on disk.
"""

from __future__ import annotations

import csv
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from datagen.face_detect import SAME_PERSON_DISTANCE, LandmarkError
from uvmaps.cli import write_config
from uvmaps.image_io import atomic_path, output_folder_problem

__all__ = [
    "VIEWS",
    "IdentityConfig",
    "IdentityRow",
    "find_reconstructions",
    "identity_rows",
    "main",
    "photo_of",
    "read_rgb",
    "run",
    "summary_table",
    "write_csv",
    "write_histogram",
]

VIEWS = {
    "input_view": "render_input_view.png",
    "yaw30": "render_yaw30.png",
    "relit": "render_relit.png",
}
"""View name -> the render of a reconstruction folder it is measured on."""

QUICK_PHOTOS = ("astronaut.png", "grace_hopper.jpg")


@dataclass
class IdentityConfig:
    """Options of ``python -m evaluation.identity``."""

    reconstructions: Path | None = None
    """Folder of reconstruction folders (or one such folder), made by relightify.reconstruct."""
    photos: Path | None = None
    """Folder of photos: reconstructed first into OUT/reconstructions."""
    out: Path = Path("results/identity")
    """Output folder."""
    quick: bool = False
    """Reconstruct the two sample photos (astronaut, Grace Hopper) with cheap settings."""
    checkpoint: Path | None = None
    """Checkpoint of the reconstructions made here (default:
    ``relightify.model.DEFAULT_CHECKPOINT``)."""
    jitter: int = 0
    """dlib's num_jitters per descriptor (0: the plain descriptor)."""
    threads: int = 1
    """torch CPU threads of the reconstructions made here."""


@dataclass
class IdentityRow:
    """One line of identity.csv. distance: NaN when dlib finds no face in the render."""

    photo: str
    view: str
    distance: float

    @property
    def under_threshold(self) -> bool:
        return bool(self.distance < SAME_PERSON_DISTANCE)


class IdentityError(ValueError):
    """Inputs that cannot be measured; the message names the file."""


# ---------------------------------------------------------------------------- reading


def find_reconstructions(folder: Path) -> list[Path]:
    """``folder`` itself when it holds ``fit.json``, else its sub-folders that do (sorted;
    the ``.<name>.partial`` folders of an unfinished run skipped)."""
    folder = Path(folder)
    if not folder.is_dir():
        raise IdentityError(f"--reconstructions {folder}: not a folder")
    if (folder / "fit.json").is_file():
        return [folder]
    found = sorted(
        p for p in folder.iterdir() if not p.name.startswith(".") and (p / "fit.json").is_file()
    )
    if not found:
        raise IdentityError(f"--reconstructions {folder}: no sub-folder holds a fit.json")
    return found


def photo_of(folder: Path) -> Path:
    record_path = folder / "fit.json"
    try:
        record = json.loads(record_path.read_text())
        photo = Path(record["photo"])
    except (OSError, ValueError, KeyError, TypeError) as err:
        raise IdentityError(f"{record_path}: cannot read the photo's path ({err})") from None
    for candidate in (photo, folder / photo):
        if candidate.is_file():
            return candidate
    raise IdentityError(f"{record_path}: its photo {photo} does not exist")


def read_rgb(path: Path) -> np.ndarray:
    from relightify.reconstruct.photo import PhotoError, read_photo

    try:
        return read_photo(path).image
    except PhotoError as err:
        raise IdentityError(str(err)) from None


def identity_rows(folder: Path, embedder) -> list[IdentityRow]:
    """The three rows (one per :data:`VIEWS`) of one reconstruction folder. ``embedder``:
    anything with ``embed(image (H, W, 3) uint8) -> (128,) array | None``."""
    photo_path = photo_of(folder)
    reference = embedder.embed(read_rgb(photo_path))
    if reference is None:
        raise IdentityError(f"{photo_path}: dlib finds no face in the photo itself")
    rows = []
    for view, name in VIEWS.items():
        render = folder / name
        if not render.is_file():
            raise IdentityError(f"{render}: missing (not a relightify.reconstruct folder?)")
        descriptor = embedder.embed(read_rgb(render))
        distance = math.nan
        if descriptor is not None:
            distance = float(np.linalg.norm(descriptor - reference))
        rows.append(IdentityRow(folder.name, view, distance))
    return rows


# ---------------------------------------------------------------------------- writing


def write_csv(rows: list[IdentityRow], path: Path) -> None:
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["photo", "view", "distance", "under_0.6"])
        for r in rows:
            d = "" if math.isnan(r.distance) else f"{r.distance:.4f}"
            w.writerow([r.photo, r.view, d, int(r.under_threshold)])


def write_histogram(rows: list[IdentityRow], path: Path) -> None:
    """Distances per view (stacked bars) and dlib's 0.6 line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=100)
    data = [[r.distance for r in rows if r.view == v and not math.isnan(r.distance)]
            for v in VIEWS]  # fmt: skip
    top = max([SAME_PERSON_DISTANCE * 1.5, *(max(d) + 0.05 for d in data if d)])
    ax.hist(data, bins=np.linspace(0.0, top, 25), stacked=True, label=list(VIEWS))
    ax.axvline(SAME_PERSON_DISTANCE, color="k", linestyle="--",
               label=f"same person < {SAME_PERSON_DISTANCE}")  # fmt: skip
    ax.set_xlabel("L2 distance of dlib face descriptors: photo vs render")
    ax.set_ylabel("renders")
    ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def summary_table(rows: list[IdentityRow]) -> str:
    """Markdown: per view, the renders with a face found, mean and median distance and the
    share under 0.6 (a render without a face counts as not under); then every row."""
    lines = ["| view | renders | face found | mean | median | share under 0.6 |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for view in VIEWS:
        sel = [r for r in rows if r.view == view]
        found = [r.distance for r in sel if not math.isnan(r.distance)]
        mean = f"{np.mean(found):.3f}" if found else "-"
        median = f"{np.median(found):.3f}" if found else "-"
        share = sum(r.under_threshold for r in sel) / max(len(sel), 1)
        lines.append(f"| {view} | {len(sel)} | {len(found)} | {mean} | {median} | {share:.0%} |")
    lines += ["", "| photo | view | distance | under 0.6 |", "|---|---|---|---|"]
    for r in rows:
        d = "no face" if math.isnan(r.distance) else f"{r.distance:.3f}"
        lines.append(f"| {r.photo} | {r.view} | {d} | {'yes' if r.under_threshold else 'no'} |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- the command


def _quick_photos(folder: Path) -> Path:
    import matplotlib.cbook
    import skimage.data
    from PIL import Image

    folder.mkdir(parents=True, exist_ok=True)
    Image.fromarray(skimage.data.astronaut()).save(folder / QUICK_PHOTOS[0])
    hopper = matplotlib.cbook.get_sample_data("grace_hopper.jpg", asfileobj=False)
    Image.open(hopper).convert("RGB").save(folder / QUICK_PHOTOS[1], quality=95)
    return folder


def _reconstruct(photos: Path, out: Path, cfg: IdentityConfig) -> list[Path]:
    from relightify.reconstruct.pipeline import ReconstructConfig, reconstruct

    cheap = dict(tex_res=128, render_spp=4, turntable_frames=0) if cfg.quick else {}
    rcfg = ReconstructConfig(checkpoint=cfg.checkpoint, overwrite=True, threads=cfg.threads,
                             **cheap)  # fmt: skip
    summary = reconstruct([photos], out, rcfg, progress=False)
    for message in summary.failed.values():
        print(f"evaluation.identity: warning: {message}", file=sys.stderr)
    return [r.folder for r in summary.written]


def run(cfg: IdentityConfig) -> Path:
    """Reconstruct what is asked, measure every folder, write the outputs; returns ``out``."""
    if cfg.reconstructions is None and cfg.photos is None and not cfg.quick:
        raise IdentityError("give --reconstructions DIR, --photos DIR or --quick")
    out = Path(cfg.out)
    problem = output_folder_problem(out)
    if problem:
        raise IdentityError(problem)
    if cfg.photos is not None and not Path(cfg.photos).is_dir():
        raise IdentityError(f"--photos {cfg.photos}: not a folder")
    folders = find_reconstructions(cfg.reconstructions) if cfg.reconstructions else []
    if cfg.quick:
        folders += _reconstruct(_quick_photos(out / "photos"), out / "reconstructions", cfg)
    if cfg.photos is not None:
        folders += _reconstruct(Path(cfg.photos), out / "reconstructions", cfg)
    if not folders:
        raise IdentityError("no reconstruction to measure (every photo failed)")

    from datagen.face_detect import FaceEmbedder

    embedder = FaceEmbedder(jitter=cfg.jitter)
    rows = [row for folder in folders for row in identity_rows(folder, embedder)]
    out.mkdir(parents=True, exist_ok=True)
    write_csv(rows, out / "identity.csv")
    write_histogram(rows, out / "identity_hist.png")
    with atomic_path(out / "table.md") as tmp:
        tmp.write_text("# Identity: photo vs renders of its reconstruction (dlib, L2)\n\n"
                       + summary_table(rows))  # fmt: skip
    write_config(out / "config.json", cfg, folders=folders)
    return out


def main(argv: list[str] | None = None) -> int:
    from uvmaps.cli import table_main

    errors = (ValueError, OSError, LandmarkError)
    return table_main("evaluation.identity", IdentityConfig, run, errors, argv,
                      __doc__.splitlines()[0])  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
