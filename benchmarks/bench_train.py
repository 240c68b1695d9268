"""Training speed and peak memory of each stage of a preset (default: compact) on this machine.

Each stage runs in a fresh subprocess: it builds the stage exactly as ``relightify.train``
does (data, networks, optimizers, EMA), runs ``--warmup`` steps, then times ``--steps`` steps
(wall clock per step, no checkpoints). Peak memory is the process's peak RSS (VmHWM) and, on
CUDA, ``torch.cuda.max_memory_allocated``; "before training" is the peak RSS once the stage is
built. The diffusion stage is given untrained autoencoders (speed does not depend on their
weights).

    python benchmarks/bench_train.py                    # compact preset, data/default
    python benchmarks/bench_train.py --threads 2 --steps 10
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _peak_rss_mb() -> float:
    # VmHWM, not ru_maxrss: Linux carries ru_maxrss over from the forking parent.
    line = next(x for x in open("/proc/self/status") if x.startswith("VmHWM"))
    return int(line.split()[1]) / 1024


def _untrained_autoencoders(data: Path, preset: str, folder: Path) -> Path:
    from relightify.data import manifest_sha256
    from relightify.model import Autoencoders
    from uvmaps.conventions import MAP_NAMES

    path = folder / "autoencoders.safetensors"
    stats = {n: {"mean": 0.0, "std": 1.0, "scale_factor": 1.0} for n in MAP_NAMES}
    Autoencoders.build(preset).save(
        path, {"manifest_sha256": manifest_sha256(data), "latent_stats": stats}
    )
    return path


def measure(stage: str, data: Path, preset: str, steps: int, warmup: int, threads: int | None):
    """Figures of one stage, in this process."""
    import torch

    from relightify.data import manifest_sha256
    from relightify.train import AutoencoderTrainConfig, DiffusionTrainConfig, resolve
    from relightify.training.autoencoders import AutoencoderStage
    from relightify.training.diffusion import DiffusionStage
    from relightify.training.runtime import Runtime

    with tempfile.TemporaryDirectory() as tmp:
        if stage == "autoencoders":
            cfg = resolve(AutoencoderTrainConfig(data=data, out=Path(tmp), preset=preset))
            make = AutoencoderStage
        else:
            aes = _untrained_autoencoders(data, preset, Path(tmp))
            cfg = resolve(DiffusionTrainConfig(data=data, autoencoders=aes, out=Path(tmp),
                                               preset=preset))  # fmt: skip
            make = DiffusionStage
        rt = Runtime.start(cfg.device, cfg.precision, threads)
        built = make(cfg, rt, manifest_sha256(data))
        rss_built = _peak_rss_mb()
        for step in range(warmup):
            built.train_step(step)
        times = []
        for step in range(warmup, warmup + steps):
            t0 = time.perf_counter()
            built.train_step(step)
            if rt.device.type == "cuda":
                torch.cuda.synchronize()
            times.append(time.perf_counter() - t0)
    times.sort()
    median = times[len(times) // 2]
    out = {
        "stage": stage,
        "preset": preset,
        "device": str(rt.device),
        "threads": torch.get_num_threads(),
        "batch_size": cfg.batch_size,
        "steps_timed": steps,
        "median_step_s": median,
        "it_per_s": 1.0 / median,
        "samples_per_s": cfg.batch_size / median,
        "peak_rss_mb": _peak_rss_mb(),
        "rss_before_training_mb": rss_built,
        "preset_steps": cfg.steps,
        "preset_stage_minutes": cfg.steps * median / 60,
    }
    if rt.device.type == "cuda":
        out["cuda_peak_mb"] = torch.cuda.max_memory_allocated() / 2**20
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", type=Path, default=ROOT / "data" / "default")
    parser.add_argument("--preset", default="compact")
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=3)
    parser.add_argument("--threads", type=int, default=1, help="torch CPU threads (0: torch's)")
    parser.add_argument("--stage", choices=["autoencoders", "diffusion", "all"], default="all")
    parser.add_argument("--json", type=Path, help="also write the figures here")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    threads = args.threads or None
    if args.child:
        figures = measure(args.stage, args.data, args.preset, args.steps, args.warmup, threads)
        print(json.dumps(figures))
        return
    if not (args.data / "manifest.json").is_file():
        sys.exit(f"{args.data}: no dataset; run python -m datagen.render_uv --out {args.data}")
    results = []
    for stage in ("autoencoders", "diffusion") if args.stage == "all" else (args.stage,):
        cmd = [sys.executable, __file__, "--child", "--stage", stage, "--data", str(args.data),
               "--preset", args.preset, "--steps", str(args.steps), "--warmup",
               str(args.warmup), "--threads", str(args.threads)]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True, check=True)
        results.append(json.loads(proc.stdout.strip().splitlines()[-1]))
    print(f"{'stage':<13} {'device':<6} {'thr':>3} {'batch':>5} {'it/s':>7} {'samples/s':>9} "
          f"{'peak RSS MB':>11} {'built MB':>8} {'preset steps':>12} {'minutes':>7}")  # fmt: skip
    for r in results:
        print(f"{r['stage']:<13} {r['device']:<6} {r['threads']:>3} {r['batch_size']:>5} "
              f"{r['it_per_s']:>7.3f} {r['samples_per_s']:>9.2f} {r['peak_rss_mb']:>11.0f} "
              f"{r['rss_before_training_mb']:>8.0f} {r['preset_steps']:>12} "
              f"{r['preset_stage_minutes']:>7.1f}")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
