"""Run every command on small inputs and hash what it writes, to show a refactor changes nothing.

    python scripts/compare_outputs.py run --tree . --out /tmp/after
    git worktree add /tmp/base <rev>
    python scripts/compare_outputs.py run --tree /tmp/base --out /tmp/before
    python scripts/compare_outputs.py compare /tmp/before /tmp/after

``run`` executes, with the code of ``--tree`` first on the import path: a small dataset
(``datagen.render_uv``, 6 subjects x 2 maps at 64 px, the shipped maps), its contact sheet
(``datagen.preview``), the demo bake (``datagen.demo``), a faces sheet
(``datagen.preview_faces``), a completion with the committed checkpoint (``relightify.sample``,
MCG+DDIM, 20 steps, on a partial texture of the dataset), two prior samples, a reconstruction
of scikit-image's astronaut photo (``relightify.reconstruct`` at 128 px, 4 spp, 2 turntable
frames) and a quick evaluation run on the small dataset (``evaluation.multipie_table --quick``
with two classical methods, ``mean_sh`` and MCG+DDIM). It writes
``hashes.json``: the sha256 of every file written, with the fields that name the code version,
a path (the trees' own folders differ) or a time removed first from JSON files, CSV columns
and the arrays of ``.npz`` files. ``compare``
lists the files whose bytes differ, separately for data (maps, arrays, JSON) and for figures
(PNG contact sheets drawn by matplotlib, which a change of layout alters on purpose). Exit 1
when any data file differs.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

# JSON fields that legitimately differ between two runs of the same code on other folders/times.
VOLATILE = {"code_version", "commit", "seconds", "bake_seconds", "stage_seconds", "out",
            "checkpoint", "dataset", "partial", "known_mask", "envmap", "envmaps"}  # fmt: skip
FIGURES = {"preview.png", "contact_sheet.png", "faces.png"}


def _strip(value):
    if isinstance(value, dict):
        return {k: _strip(v) for k, v in value.items() if k not in VOLATILE}
    if isinstance(value, list):
        return [_strip(v) for v in value]
    return value


def _digest(path: Path) -> str:
    if path.suffix == ".json":
        data = json.dumps(_strip(json.loads(path.read_text())), sort_keys=True).encode()
    elif path.suffix == ".csv":  # every column but the timings
        rows = list(csv.reader(path.read_text().splitlines()))
        keep = [i for i, name in enumerate(rows[0] if rows else []) if name not in VOLATILE]
        data = json.dumps([[row[i] for i in keep if i < len(row)] for row in rows]).encode()
    elif path.suffix == ".npz":  # every array but the timings, by name and bytes
        with np.load(path) as arrays:
            data = b"".join(name.encode() + arrays[name].tobytes()
                            for name in sorted(arrays.files) if name not in VOLATILE)  # fmt: skip
    else:
        data = path.read_bytes()
    return hashlib.sha256(data).hexdigest()


def _name(path: Path, out: Path) -> str:
    """The path below ``out``, with the evaluation cache's dataset key dropped: it hashes the
    dataset's manifest config, which names the folders the two runs were made in."""
    parts = path.relative_to(out).parts
    return "/".join(re.sub(r"^(protocol-[0-9a-f]+)-[0-9a-f]+$", r"\1", p) for p in parts)


def _partial_inputs(dataset: Path, out: Path, python: str, env: dict) -> None:
    """A partial texture (left 60% of the face) of the dataset's first test sample, as PNGs."""
    code = f"""
import json, numpy as np, OpenEXR, png
from pathlib import Path

import numpy as np
root = Path({str(dataset)!r}); out = Path({str(out)!r}); out.mkdir(parents=True, exist_ok=True)
sid = json.loads((root / "config.json").read_text()) and sorted((root / "samples").iterdir())[0]
with OpenEXR.File(str(sid / "texture.exr"), separate_channels=True) as f:
    ch = f.channels(); t = np.stack([np.asarray(ch[c].pixels) for c in "RGB"], -1)
r = png.Reader(filename=str(sid / "face_mask.png")).asDirect()
face = np.vstack([np.asarray(x) for x in r[2]]) > 127
t = np.clip(t, 0, 1); t = np.where(t <= 0.0031308, 12.92 * t, 1.055 * t ** (1 / 2.4) - 0.055)
h, w = face.shape; known = face & (np.arange(w)[None, :] < 0.6 * w)
rows = np.round(t * known[..., None] * 255).astype(np.uint8).reshape(h, w * 3)
png.Writer(w, h, greyscale=False, bitdepth=8).write(open(out / "partial.png", "wb"), rows)
png.Writer(w, h, greyscale=True, bitdepth=8).write(open(out / "known.png", "wb"),
                                                   (known * 255).astype(np.uint8))
"""
    subprocess.run([python, "-c", code], check=True, env=env)


def _photo(path: Path, python: str, env: dict) -> None:
    """scikit-image's astronaut photo, a real portrait that ships in a package, as a PNG."""
    code = (
        "import skimage.data, skimage.io; "
        f"skimage.io.imsave({str(path)!r}, skimage.data.astronaut(), check_contrast=False)"
    )
    subprocess.run([python, "-c", code], check=True, env=env)


def run(tree: Path, out: Path) -> None:
    tree, out = tree.resolve(), out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, "PYTHONPATH": str(tree)}
    py = sys.executable
    envmaps = str(tree / "envmaps")
    commands = [
        ["datagen.render_uv", "--envmaps", envmaps, "--out", "ds", "--num-subjects", "6",
         "--per-subject", "2", "--res", "64", "--spp", "4", "--max-depth", "2"],
        ["datagen.preview", "ds", "--n", "3", "--out", "preview/preview.png"],
        ["datagen.demo", "--out", "demo", "--res", "64", "--spp", "4"],
        ["datagen.preview_faces", "--out", "faces", "--n", "2", "--res", "64"],
    ]  # fmt: skip
    for args in commands:
        print("compare_outputs:", " ".join(args), flush=True)
        subprocess.run([py, "-m", *args], cwd=out, env=env, check=True)
    _partial_inputs(out / "ds", out / "inputs", py, env)
    for args in (
        ["--partial", "inputs/partial.png", "--known-mask", "inputs/known.png",
         "--algorithm", "mcg_ddim", "--steps", "20", "--out", "sample"],
        ["--unconditional", "2", "--algorithm", "ddim", "--steps", "10", "--out", "prior"],
    ):  # fmt: skip
        print("compare_outputs: relightify.sample", " ".join(args), flush=True)
        subprocess.run([py, "-m", "relightify.sample", *args], cwd=out, env=env, check=True)
    _photo(out / "inputs" / "astronaut.png", py, env)
    print("compare_outputs: relightify.reconstruct inputs/astronaut.png", flush=True)
    subprocess.run([py, "-m", "relightify.reconstruct", "inputs/astronaut.png", "--out", "recon",
                    "--tex-res", "128", "--render-spp", "4", "--turntable-frames", "2",
                    "--threads", "2"], cwd=out, env=env, check=True)  # fmt: skip
    print("compare_outputs: evaluation.multipie_table --quick on ds", flush=True)
    subprocess.run([py, "-m", "evaluation.multipie_table", "--data", "ds", "--quick",
                    "--methods", "mean", "mirror", "mean_sh", "mcg_ddim", "--cache", "cache",
                    "--out", "eval", "--no-progress"], cwd=out, env=env, check=True)  # fmt: skip
    hashes = _hashes(out)
    (out / "hashes.json").write_text(json.dumps(hashes, indent=1))
    print(f"compare_outputs: {len(hashes)} files hashed into {out / 'hashes.json'}")


def _hashes(out: Path) -> dict[str, str]:
    return {
        _name(p, out): _digest(p)
        for p in sorted(out.rglob("*"))
        if p.is_file() and p.name != "hashes.json"
    }


def compare(a: Path, b: Path) -> int:
    ha, hb = _hashes(a), _hashes(b)  # hashed again: VOLATILE may have grown since the runs
    only = sorted(set(ha) ^ set(hb))
    differ = sorted(k for k in set(ha) & set(hb) if ha[k] != hb[k])
    figures = [k for k in differ if Path(k).name in FIGURES]
    data = [k for k in differ if Path(k).name not in FIGURES]
    same = len(set(ha) & set(hb)) - len(differ)
    print(f"{same} files identical, {len(data)} data files differ, {len(figures)} figures differ,"
          f" {len(only)} files in one run only")  # fmt: skip
    for title, rows in (("data differs", data), ("figure differs", figures), ("one side", only)):
        for k in rows:
            print(f"  {title}: {k}")
    return 1 if data or only else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("run")
    p.add_argument("--tree", type=Path, default=Path("."))
    p.add_argument("--out", type=Path, required=True)
    c = sub.add_parser("compare")
    c.add_argument("a", type=Path)
    c.add_argument("b", type=Path)
    args = parser.parse_args()
    if args.cmd == "run":
        run(args.tree, args.out)
        return 0
    return compare(args.a, args.b)


if __name__ == "__main__":
    raise SystemExit(main())
