"""``python -m datagen.variety DATA``: how much a dataset's faces differ from their average.

Each figure compares every sample of one split (``--split``, test) with the train split's mean
maps, over the sample's face region (``packed/<split>_face_mask.npy``), in model space
(``uvmaps.conventions``: T and Ad sRGB-encoded, As linear, N as (n + 1) / 2; data range 1).
Each sample is scored alone and the figures are the means over the split's samples (never
pooled over texels of several samples). The train mean maps are the per-texel means of all the
train split's packed maps (the evaluation's "train mean maps" baseline), summed in float64.

- ``Ad with gain``: PSNR (dB) of the mean diffuse albedo after one least-squares gain per
  channel, fitted per sample over its face region on linear values (the mean's linear albedo
  times the gain onto the sample's, then sRGB-encoded, clipped to [0, 1]): what a face's albedo
  holds beyond the average face in another tint or exposure. ``Ad``: the same without the gain.
- ``N``: PSNR of the mean normal map, both in the (n + 1) / 2 encoding.
- ``N from mean``, ``N from blur``, ``N from flat``: RMS angle (degrees, over the face region) of
  the sample's normals (decoded, renormalised) from the mean map's normals (decoded,
  renormalised), from their own Gaussian blur, and from the flat normal (0, 0, 1). The blur
  (``blur_normals``) is a normalised convolution within the face region: the unit normals times
  the face mask and the face mask itself are each filtered with a Gaussian of ``--blur-sigma``
  texels (1.5; ``scipy.ndimage.gaussian_filter``, truncated at 4 sigma, zero outside the map),
  the first divided by the second on face texels, then renormalised; texels outside the face
  region take no part. The angle from the blur is the fine detail a smooth shape does not hold.
- ``As``, ``T``: PSNR of the mean specular albedo and of the mean texture.

Prints a table (``--compare OTHER`` adds a column of the same figures for another dataset) and
writes ``DATA/variety.json`` (or ``--out``): the figures, the per-sample values, the dataset's
counts and the command that made it; an infinite PSNR (a sample equal to its reference) is
written as null.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from uvmaps.cli import cli_main, invocation
from uvmaps.conventions import MAP_CHANNELS, linear_to_srgb, srgb_to_linear
from uvmaps.image_io import atomic_path
from uvmaps.packed import (
    DataError,
    check_packed_shapes,
    load_packed_array,
    packed_split_files,
    read_manifest,
)

__all__ = [
    "FIGURES",
    "VarietyConfig",
    "VarietyError",
    "angle_deg",
    "blur_normals",
    "figures",
    "main",
    "mean_maps",
    "measure",
    "run",
    "table",
]

FIGURES: dict[str, str] = {
    "ad_psnr_gain": "Ad PSNR, train mean x least-squares gain per channel (dB)",
    "ad_psnr": "Ad PSNR, train mean (dB)",
    "n_psnr": "N PSNR, train mean, (n + 1) / 2 (dB)",
    "n_deg_from_mean": "N RMS angle from the train mean (degrees)",
    "n_deg_from_blur": "N RMS angle from its own Gaussian blur (degrees)",
    "n_deg_from_flat": "N RMS angle from flat (0, 0, 1) (degrees)",
    "as_psnr": "As PSNR, train mean (dB)",
    "t_psnr": "T PSNR, train mean (dB)",
}
"""Each figure's key in the JSON and its row in the table, in the table's order."""

REFERENCE_SPLIT = "train"
_CHUNK_BYTES = 64 << 20  # float64 working set per chunk


class VarietyError(ValueError):
    """A dataset folder that cannot be measured; the message names the file or option."""


@dataclass
class VarietyConfig:
    data: tyro.conf.Positional[Path]
    """Dataset folder (holds manifest.json and packed/)."""
    split: str = "test"
    """The split whose samples are scored against the train split's mean maps."""
    out: Path | None = None
    """Output JSON (default DATA/variety.json)."""
    compare: Path | None = None
    """Another dataset folder whose figures are printed beside DATA's (a reference column)."""
    blur_sigma: float = 1.5
    """Sigma (texels) of the Gaussian blur of the normals."""


def _split_arrays(data: Path, split: str) -> tuple[np.ndarray, np.ndarray, list[str], Path, Path]:
    """(maps (N, H, W, 10), face masks (N, H, W), ids, their two files) of one packed split,
    memory-mapped (read and checked by :mod:`uvmaps.packed`)."""
    if not data.is_dir():
        raise VarietyError(f"{data}: no such dataset folder")
    try:
        ids, data_path, mask_path = packed_split_files(data, read_manifest(data), split)
        maps = load_packed_array(data_path, ndim=4)
        masks = load_packed_array(mask_path, ndim=3)
        check_packed_shapes(maps, masks, ids, data_path)
    except DataError as err:
        raise VarietyError(str(err)) from None
    if not ids:
        raise VarietyError(f"{data_path}: the {split} split holds no samples")
    if not np.issubdtype(maps.dtype, np.floating):
        raise VarietyError(f"{data_path}: dtype {maps.dtype}, expected floating point")
    return maps, masks, ids, data_path, mask_path


def _chunks(n: int, sample_bytes: int):
    rows = max(1, _CHUNK_BYTES // max(1, sample_bytes))
    for start in range(0, n, rows):
        yield slice(start, min(n, start + rows))


def _finite_chunk(maps: np.ndarray, rows: slice, path: str) -> np.ndarray:
    x = np.asarray(maps[rows], np.float64)
    if not np.isfinite(x).all():
        raise VarietyError(f"{path}: NaN or infinite values in samples {rows.start}-{rows.stop}")
    return x


def mean_maps(maps: np.ndarray, path: str = "packed maps") -> np.ndarray:
    """Per-texel mean (H, W, C) float64 of ``maps`` (N, H, W, C), summed in float64 chunks."""
    total = np.zeros(maps.shape[1:], np.float64)
    for rows in _chunks(len(maps), int(np.prod(maps.shape[1:])) * 8):
        total += _finite_chunk(maps, rows, path).sum(0)
    return total / len(maps)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-12)


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angle (degrees) between the vectors of a and b (..., 3), each renormalised; atan2 of
    the cross and dot products (accurate near 0)."""
    a, b = _unit(a), _unit(b)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, -1)))


def blur_normals(normals: np.ndarray, face: np.ndarray, sigma: float) -> np.ndarray:
    """Unit normals (B, H, W, 3) blurred within the face region (B, H, W) bool: a Gaussian of
    ``sigma`` texels over normals x mask divided by the same Gaussian over the mask (a
    normalised convolution; zero outside the map), then renormalised. Texels outside the face
    region are returned as they are."""
    from scipy.ndimage import gaussian_filter

    m = face.astype(np.float64)
    s = (0.0, sigma, sigma)
    den = gaussian_filter(m, s, mode="constant", cval=0.0)
    num = np.stack(
        [gaussian_filter(normals[..., k] * m, s, mode="constant", cval=0.0) for k in range(3)],
        -1,
    )
    blurred = _unit(num / np.maximum(den, 1e-300)[..., None])
    return np.where(face[..., None], blurred, normals)


def _psnr(mse: np.ndarray) -> np.ndarray:
    with np.errstate(divide="ignore"):
        return np.where(mse > 0, -10.0 * np.log10(np.maximum(mse, 1e-300)), np.inf)


def _masked_mse(x: np.ndarray, ref: np.ndarray, face: np.ndarray) -> np.ndarray:
    """(B,) mean squared error over each sample's face texels and channels."""
    err = (x - ref) ** 2 * face[..., None]
    return err.sum((1, 2, 3)) / (face.sum((1, 2)) * x.shape[-1])


def _rms(values: np.ndarray, face: np.ndarray) -> np.ndarray:
    return np.sqrt((values**2 * face).sum((1, 2)) / face.sum((1, 2)))


def figures(x: np.ndarray, face: np.ndarray, mean: np.ndarray, sigma: float = 1.5) -> dict:
    """The per-sample figures (each (B,), ``FIGURES``' keys) of maps x (B, H, W, 10) float64
    against a reference ``mean``: (H, W, 10) for every sample, or (B, H, W, 10) one each
    (e.g. a regression's predictions); face (B, H, W) bool."""
    sl = {name: slice(*MAP_CHANNELS[name]) for name in MAP_CHANNELS}
    ad, mean_ad = x[..., sl["diffuse_albedo"]], mean[..., sl["diffuse_albedo"]]
    lin_mean = srgb_to_linear(mean_ad).astype(np.float64)
    lin = srgb_to_linear(ad).astype(np.float64)
    f = face[..., None]
    den = (lin_mean**2 * f).sum((1, 2))  # (B, 3)
    gain = np.where(den > 0, (lin_mean * lin * f).sum((1, 2)) / np.maximum(den, 1e-300), 1.0)
    gained = linear_to_srgb(lin_mean * gain[:, None, None, :]).astype(np.float64)
    n, mean_n = 2.0 * x[..., sl["normals"]] - 1.0, 2.0 * mean[..., sl["normals"]] - 1.0
    n = _unit(n)
    flat = np.array([0.0, 0.0, 1.0])
    mean_as = mean[..., sl["specular_albedo"]]
    return {
        "ad_psnr_gain": _psnr(_masked_mse(ad, gained, face)),
        "ad_psnr": _psnr(_masked_mse(ad, mean_ad, face)),
        "n_psnr": _psnr(_masked_mse(x[..., sl["normals"]], mean[..., sl["normals"]], face)),
        "n_deg_from_mean": _rms(angle_deg(n, np.broadcast_to(mean_n, n.shape)), face),
        "n_deg_from_blur": _rms(angle_deg(n, blur_normals(n, face, sigma)), face),
        "n_deg_from_flat": _rms(angle_deg(n, np.broadcast_to(flat, n.shape)), face),
        "as_psnr": _psnr(_masked_mse(x[..., sl["specular_albedo"]], mean_as, face)),
        "t_psnr": _psnr(_masked_mse(x[..., sl["texture"]], mean[..., sl["texture"]], face)),
    }


def _json_number(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def measure(data: Path, split: str = "test", blur_sigma: float = 1.5) -> dict:
    """The variety figures of dataset ``data``'s ``split`` against its train mean maps: a dict
    with ``figures`` (key -> mean over samples, ``FIGURES``' keys), ``per_sample`` (key -> list
    in the order of ``ids``), ``ids`` and the counts. Raises ``VarietyError``."""
    if not blur_sigma > 0:
        raise VarietyError(f"--blur-sigma must be positive, got {blur_sigma}")
    data = Path(data)
    train, _, train_ids, train_path, _ = _split_arrays(data, REFERENCE_SPLIT)
    maps, masks, ids, maps_path, mask_path = _split_arrays(data, split)
    if maps.shape[1:] != train.shape[1:]:
        raise VarietyError(
            f"{data}: the {split} split's maps are {maps.shape[1:3]}, the train split's "
            f"{train.shape[1:3]}"
        )
    texels = np.asarray(masks).reshape(len(masks), -1).astype(bool).sum(1)
    if not texels.any():
        raise VarietyError(f"{mask_path}: no face texels in the {split} split")
    if not texels.all():
        i = int(np.argmin(texels))
        raise VarietyError(f"{mask_path}: sample {i} ({ids[i]}) has no face texels")
    mean = mean_maps(train, str(train_path))
    per: dict[str, list[float]] = {key: [] for key in FIGURES}
    h, w, c = maps.shape[1:]
    # the chunk's float64 maps and their normal-map temporaries: ~4x the maps' size
    for rows in _chunks(len(maps), h * w * c * 8 * 4):
        x = _finite_chunk(maps, rows, str(maps_path))
        face = np.asarray(masks[rows]) > 0
        for key, values in figures(x, face, mean, blur_sigma).items():
            per[key] += [float(v) for v in values]
    return {
        "dataset": str(data),
        "split": split,
        "reference": f"the {REFERENCE_SPLIT} split's per-texel mean maps",
        "samples": len(ids),
        "reference_samples": len(train_ids),
        "uv_size": [int(h), int(w)],
        "face_texels_per_sample": float(texels.mean()),
        "blur_sigma_texels": blur_sigma,
        "figures": {k: float(np.mean(v)) for k, v in per.items()},
        "per_sample": per,
        "ids": ids,
    }


def _fmt(v: float) -> str:
    return "inf" if v == math.inf else f"{v:.2f}"


def table(results: list[dict]) -> str:
    """A Markdown table: one row per figure, one column per measured dataset."""
    head = ["figure", *(r["dataset"] for r in results)]
    rows = [[label, *(_fmt(r["figures"][key]) for r in results)] for key, label in
            FIGURES.items()]  # fmt: skip
    rows.append(["samples (split vs train)",
                 *(f"{r['samples']} vs {r['reference_samples']}" for r in results)])  # fmt: skip
    widths = [max(len(row[i]) for row in [head, *rows]) for i in range(len(head))]

    def line(cells: list[str]) -> str:
        return "| " + " | ".join(c.ljust(wd) for c, wd in zip(cells, widths, strict=True)) + " |"

    split = results[0]["split"]
    sep = "|" + "|".join("-" * (wd + 2) for wd in widths) + "|"
    title = (
        f"Variety of the {split} split against the train mean maps (face region, model "
        f"space, per-sample means; blur sigma {results[0]['blur_sigma_texels']} texels)"
    )
    return "\n".join([title, "", line(head), sep, *(line(r) for r in rows)])  # fmt: skip


def _record(result: dict) -> dict:
    out = dict(result)
    out["figures"] = {k: _json_number(v) for k, v in result["figures"].items()}
    out["per_sample"] = {k: [_json_number(v) for v in vs] for k, vs in result["per_sample"].items()}
    return out


def run(cfg: VarietyConfig) -> tuple[Path, list[dict]]:
    """Measure ``cfg.data`` (and ``cfg.compare``), print the table, write the JSON; returns
    (the JSON's path, the results)."""
    out = cfg.out or Path(cfg.data) / "variety.json"
    if out.is_dir():
        raise VarietyError(f"--out {out}: is a folder; give a .json file name")
    results = [measure(cfg.data, cfg.split, cfg.blur_sigma)]
    if cfg.compare is not None:
        results.append(measure(cfg.compare, cfg.split, cfg.blur_sigma))
    print(table(results))
    record = _record(results[0])
    if len(results) > 1:
        other = _record(results[1])
        record["compare"] = {k: v for k, v in other.items() if k not in ("per_sample", "ids")}
    record.update(invocation())
    with atomic_path(out) as tmp:
        tmp.write_text(json.dumps(record, indent=1, allow_nan=False) + "\n")
    return out, results


def main(argv: list[str] | None = None) -> int:
    return cli_main(
        "datagen.variety", VarietyConfig, run,
        lambda cfg, res: f"{res[1][0]['samples']} {cfg.split} samples -> {res[0]}",
        (VarietyError, OSError), argv, __doc__.splitlines()[0],
    )  # fmt: skip


if __name__ == "__main__":
    raise SystemExit(main())
