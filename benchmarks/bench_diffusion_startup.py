"""The diffusion stage's start-up (``DiffusionStage.__init__``: loading the autoencoders,
encoding the splits, building the UNet) with the autoencoder stage's latents file
(``relightify.training.latent_cache``) against the baseline without it, in the same process,
the two alternating; and whether both give the same latents bit for bit.

    .venv/bin/python benchmarks/bench_diffusion_startup.py --autoencoders out/compact_ae_v3

One untimed start-up comes first (imports, the page cache). ``--autoencoders`` is an
autoencoder run folder of ``--data`` (its ``autoencoders.safetensors``
and ``autoencoders_latents.safetensors``, as ``scripts/train_compact.sh`` makes them). The
baseline reads a copy of the autoencoders file alone in a temporary folder, so it encodes;
the run folder is only read. Prints the median seconds of ``--repeats`` of each (the order of
the two swapped at each repeat), every time, and the ratio.
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

import torch


def _cpu_ticks() -> list[int] | None:
    """/proc/stat's summed CPU ticks (user, nice, system, idle, iowait, irq, softirq, steal),
    or None off Linux."""
    try:
        return [int(x) for x in Path("/proc/stat").read_text().split()[1:9]]
    except (OSError, ValueError):
        return None


def main() -> None:
    from relightify.data import dataset_meta, dataset_sha256, manifest_sha256
    from relightify.train import resolve
    from relightify.training.diffusion import DiffusionStage, DiffusionTrainConfig
    from relightify.training.latent_cache import latents_file
    from relightify.training.runtime import Runtime

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/compact"))
    ap.add_argument("--autoencoders", type=Path, required=True, help="autoencoder run folder")
    ap.add_argument("--preset", default="compact")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument(
        "--mirror-augment",
        type=float,
        default=0.5,
        help="as the compact chain (the mirrored split is encoded either way)",
    )
    ap.add_argument("--repeats", type=int, default=2)
    args = ap.parse_args()
    ae_file = args.autoencoders / "autoencoders.safetensors"
    if not latents_file(ae_file).is_file():
        ap.error(f"{latents_file(ae_file)}: missing (the autoencoder stage writes it beside "
                 "its checkpoint; train that stage again)")  # fmt: skip
    rt = Runtime.start("cpu", "auto", args.threads)
    dataset = dataset_meta(manifest_sha256(args.data), dataset_sha256(args.data))
    with tempfile.TemporaryDirectory() as tmp:
        bare = Path(tmp) / "autoencoders.safetensors"
        shutil.copyfile(ae_file, bare)
        runs = {"encoded (baseline)": bare, "latents file": ae_file}
        seconds: dict[str, list[float]] = {k: [] for k in runs}
        latents: dict[str, tuple[torch.Tensor, ...]] = {}

        def start(name: str):
            path = runs[name]
            cfg = resolve(DiffusionTrainConfig(
                data=args.data, autoencoders=path, out=Path(tmp) / "o", preset=args.preset,
                threads=args.threads, mirror_augment=args.mirror_augment))  # fmt: skip
            t0 = time.perf_counter()
            stage = DiffusionStage(cfg, rt, dataset)
            took = time.perf_counter() - t0
            if stage.latents_from != ("encoded" if path == bare else "autoencoder stage"):
                raise SystemExit(f"{name}: the stage's latents came from {stage.latents_from}")
            return took, (stage.z_train, stage.z_val, stage.z_train_mirror)

        start("latents file")  # untimed: imports, the page cache, first allocations
        ticks = _cpu_ticks()
        for r in range(args.repeats):  # alternating, the order swapped each repeat
            for name in list(runs)[:: 1 if r % 2 == 0 else -1]:
                took, latents[name] = start(name)
                seconds[name].append(took)
    after = _cpu_ticks()
    base = statistics.median(seconds["encoded (baseline)"])
    print(f"diffusion stage start-up, median of {args.repeats}, {args.threads} threads")
    if ticks is not None and after is not None:
        d = [b - a for a, b in zip(ticks, after, strict=True)]
        print(f"CPU time stolen by the hypervisor meanwhile: {100 * d[7] / max(1, sum(d)):.0f}%")
    print("| latents | seconds (each) | ratio |\n|---|---|---|")
    for name, s in seconds.items():
        each, med = ", ".join(f"{x:.1f}" for x in s), statistics.median(s)
        print(f"| {name} | {med:.1f} ({each}) | {med / base:.2f} |")
    a, b = latents.values()
    same = all((x is None and y is None) or torch.equal(x, y) for x, y in zip(a, b, strict=True))
    print(f"train, val and mirrored latents bit-identical: {same}")


if __name__ == "__main__":
    main()
