"""MCG's step size on the trained model: completion quality against the step, on the val split.

On held-out subjects of the default dataset (val split: subjects and environment maps never
seen in training), the texture is observed only on part of the face (``--mask``: ``side``, the
texels with u < 0.6, about what a three-quarter view sees of this mirror-symmetric layout;
``centre``, an ellipse over the eyes, nose and mouth), encoded as ``relightify.sample`` does
(holes filled inside the face layout), and completed by MCG+DDIM (or MCG, ``--algorithm``) for
each step setting with the same start noise. Reported per setting, the mean over the samples
of: PSNR of the texture on the face texels that were hidden, and PSNR of the diffuse albedo,
specular albedo and normals on the whole face (maps in [0, 1], as the checkpoint's validation),
after the observed texels are pasted back. ``step 0`` is the replacement method with DDIM steps
(no gradient), the baseline the gradient has to beat. The settings cover both conventions of
``relightify.inpaint.mcg``: ``l2`` (the official MCG/DPS code) and ``squared`` (Eq. 9).

    python benchmarks/tune_mcg_step.py                 # 8 val samples, N = 200, both masks
    python benchmarks/tune_mcg_step.py --samples 4 --num-steps 50 --plot out/mcg_step.png
    python benchmarks/tune_mcg_step.py --algorithm mcg --mask side --l2-steps 0.1 0.25 0.5 1
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch

from relightify.complete import complete, sample_prior
from relightify.data import PackedSplit, to_unit
from relightify.image_metrics import psnr
from relightify.inpaint import algorithm
from relightify.model import DEFAULT_CHECKPOINT, LatentModel

L2_STEPS = (0.0, 0.25, 0.5, 1.0, 2.0, 4.0, 8.0)
SQUARED_ALPHAS = (0.002, 0.005, 0.01, 0.02)
MAPS = ("texture", "diffuse_albedo", "specular_albedo", "normals")


def known_mask(kind: str, face: torch.Tensor) -> torch.Tensor:
    """The observed texels (B, 1, H, W) in {0, 1}: part of the face mask."""
    h, w = face.shape[-2:]
    v, u = torch.meshgrid((torch.arange(h) + 0.5) / h, (torch.arange(w) + 0.5) / w, indexing="ij")
    if kind == "side":
        region = u < 0.6
    elif kind == "centre":
        region = ((u - 0.5) / 0.28) ** 2 + ((v - 0.5) / 0.34) ** 2 <= 1.0
    else:
        raise ValueError(f"unknown mask {kind!r}")
    return face * region.to(face)


def complete_batch(model, name: str, maps, face, known, params, seed: int) -> torch.Tensor:
    """Decoded completion (B, 10, H, W) in [-1, 1], observed texels pasted back."""
    result = complete(
        model, maps, {"texture": known}, layout_mask=face, algorithm=name, params=params, seed=seed
    )
    return result.maps


def scores(model, out, maps, face, known) -> dict[str, float]:
    """Mean PSNR (dB) per map: hidden face texels for the texture, the face for the rest."""
    x, y = to_unit(out), to_unit(maps)
    figures = {}
    for name in MAPS:
        a, b = model.map_channels[name]
        region = face * (1.0 - known) if name == "texture" else face
        figures[name] = float(psnr(x[:, a:b], y[:, a:b], region).mean())
    return figures


def references(model, maps, face, known) -> dict[str, dict[str, float]]:
    """Two yardsticks for the texture column: every hidden texel given the mean colour of the
    observed ones, and the autoencoders' reconstruction of the complete maps."""
    a, b = model.map_channels["texture"]
    mean = (maps[:, a:b] * known).sum((2, 3), keepdim=True) / known.sum((2, 3), keepdim=True)
    flat = maps.clone()
    flat[:, a:b] = known * maps[:, a:b] + (1.0 - known) * mean
    with torch.no_grad():
        rec = model.decode(model.encode(maps))
    flat_texture = {"texture": scores(model, flat, maps, face, known)["texture"]}
    return {"mean observed colour": flat_texture,
            "autoencoders, complete maps": scores(model, rec, maps, face, known)}  # fmt: skip


def prior_spread(model, data: Path, samples: int = 16, seed: int = 0) -> tuple[list, list]:
    """Standard deviation of the face's mean texture colour (RGB, [0, 1]) over ``samples``
    unconditional DDIM-50 samples, and over the training split's maps."""
    train = PackedSplit(data, "train", model.res)
    maps, face = train.batch(range(0, len(train), max(1, len(train) // 32)))
    params = algorithm("ddim").Params(num_steps=50)
    drawn = sample_prior(model, samples, algorithm="ddim", params=params, seed=seed).maps
    a, b = model.map_channels["texture"]

    def spread(x: torch.Tensor, m: torch.Tensor) -> list[float]:
        colour = (to_unit(x[:, a:b]) * m).sum((2, 3)) / m.sum((2, 3))
        return [round(float(v), 3) for v in colour.std(0)]

    return spread(drawn, face[:1]), spread(maps, face)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/default"))
    ap.add_argument("--checkpoint", type=Path, default=DEFAULT_CHECKPOINT)
    ap.add_argument("--samples", type=int, default=8, help="val samples, one per subject")
    ap.add_argument("--algorithm", default="mcg_ddim", choices=["mcg_ddim", "mcg"])
    ap.add_argument("--num-steps", type=int, default=None, help="steps N (default: 200, mcg 1000)")
    ap.add_argument("--l2-steps", type=float, nargs="*", default=list(L2_STEPS))
    ap.add_argument("--squared-alphas", type=float, nargs="*", default=list(SQUARED_ALPHAS))
    ap.add_argument("--mask", nargs="+", default=["side", "centre"], choices=["side", "centre"])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    ap.add_argument("--plot", type=Path, default=None, help="PSNR against step size, PNG")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    model = LatentModel.from_checkpoint(args.checkpoint)
    split = PackedSplit(args.data, "val", model.res)
    if split.manifest_sha256 != model.meta.get("manifest_sha256"):
        print(f"# note: {args.data} is not the dataset the checkpoint was trained on")
    subjects = {sid.rsplit("_", 1)[0]: i for i, sid in reversed(list(enumerate(split.ids)))}
    picks = sorted(subjects.values())[: args.samples]
    maps, face = split.batch(picks)
    num_steps = args.num_steps or (200 if args.algorithm == "mcg_ddim" else 1000)
    settings = [("l2", s) for s in args.l2_steps] + [("squared", a) for a in args.squared_alphas]
    names = ", ".join(split.ids[i] for i in picks)
    print(f"# {args.checkpoint}; {len(picks)} val samples ({names}); {args.algorithm}, N ="
          f" {num_steps}\n")  # fmt: skip
    results: dict[str, list[dict]] = {}
    for kind in args.mask:
        known = known_mask(kind, face)
        share = float(known.sum() / face.sum())
        print(f"## mask {kind}: {share:.0%} of the face texels observed\n")
        print("| norm | step | texture (hidden) | diffuse albedo | specular albedo | normals | s |")
        print("|---|---|---|---|---|---|---|")
        rows = results.setdefault(kind, [])
        for name, fig in references(model, maps, face, known).items():
            rows.append({"reference": name, **fig})
            cells = [f"{fig[n]:.2f}" if n in fig else "" for n in MAPS]
            print(f"| ({name}) | | " + " | ".join(cells) + " | |")
        for norm, step in settings:
            params = algorithm(args.algorithm).Params(
                num_steps=num_steps, step_size=step, norm=norm
            )
            t0 = time.perf_counter()
            out = complete_batch(model, args.algorithm, maps, face, known, params, args.seed)
            seconds = time.perf_counter() - t0
            fig = scores(model, out, maps, face, known)
            rows.append({"norm": norm, "step_size": step, "seconds": seconds, **fig})
            print(f"| {norm} | {step:g} | " + " | ".join(f"{fig[n]:.2f}" for n in MAPS)
                  + f" | {seconds:.0f} |")  # fmt: skip
        print()
    drawn, data = prior_spread(model, args.data)
    print(f"Spread of the face's mean texture colour (RGB std): 16 prior samples (DDIM, 50"
          f" steps) {drawn}, training maps {data}.")  # fmt: skip
    if args.json:
        record = {"samples": picks, "results": results, "prior_spread": drawn, "data_spread": data}
        args.json.write_text(json.dumps(record, indent=2))
    if args.plot:
        plot(results, args.plot)


def plot(results: dict[str, list[dict]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(results), figsize=(5.5 * len(results), 4), squeeze=False)
    for ax, (kind, rows) in zip(axes[0], results.items(), strict=True):
        l2 = [r for r in rows if r.get("norm") == "l2"]
        if not l2 or l2[0]["step_size"] != 0:
            raise ValueError("the plot needs an l2 sweep that starts at step 0")
        base = l2[0]  # step 0: no gradient
        steps = [max(r["step_size"], 0.1) for r in l2]
        for name in MAPS:
            ax.plot(steps, [r[name] - base[name] for r in l2], marker="o", label=name)
        ax.axhline(0.0, color="grey", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("l2 step size (0 plotted at 0.1)")
        ax.set_ylabel("PSNR gain over step 0 (dB)")
        ax.set_title(f"mask {kind}")
        ax.legend(fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    main()
