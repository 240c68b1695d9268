"""The parameter update of a training step (gradient clipping, AdamW, EMA), per-tensor loops
against torch's multi-tensor ("foreach") kernels, in one process.

For the compact preset's networks (the UNet and the four autoencoders), both updates are run on
identical copies with identical synthetic gradients, alternating, ``--reps`` rounds of
``--steps`` updates each; the figure is the median time per update and the ratio loop /
foreach. The final weights and EMA weights of the two copies are compared bit for bit. Then,
for scale, the median wall time of a whole training step of each stage
(``benchmarks/bench_train.py``'s measure) with the current code (the loops), so that the
update's share of a step is visible. The training stages keep the loops (docs/training.md).

    python benchmarks/bench_param_update.py --threads 2
"""

from __future__ import annotations

import argparse
import copy
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _updaters(net, foreach: bool, lr: float = 1e-3):
    import torch
    from diffusers.training_utils import EMAModel

    opt = torch.optim.AdamW(net.parameters(), lr=lr, betas=(0.9, 0.99), weight_decay=0.0,
                            foreach=foreach)  # fmt: skip
    ema = EMAModel(net.parameters(), decay=0.999, use_ema_warmup=True, power=0.75,
                   foreach=foreach)  # fmt: skip

    def update() -> None:
        torch.nn.utils.clip_grad_norm_(net.parameters(), 1.0, foreach=foreach)
        opt.step()
        ema.step(net.parameters())

    return update, ema


def compare(name: str, net, steps: int, reps: int) -> dict:
    """Median ms per update of the loops and of foreach on copies of ``net``, and whether the
    weights and EMA weights end equal."""
    import torch

    nets = {False: net, True: copy.deepcopy(net)}
    gen = torch.Generator().manual_seed(0)
    grads = [[torch.randn(p.shape, generator=gen) * 1e-2 for p in net.parameters()]
             for _ in range(steps)]  # fmt: skip
    ups = {k: _updaters(n, k) for k, n in nets.items()}
    times: dict[bool, list[float]] = {False: [], True: []}
    for _ in range(reps):
        for fe in (False, True):
            update = ups[fe][0]
            for g in grads:
                for p, x in zip(nets[fe].parameters(), g, strict=True):
                    p.grad = x.clone()
                t0 = time.perf_counter()
                update()
                times[fe].append(time.perf_counter() - t0)
    pairs = zip(nets[False].parameters(), nets[True].parameters(), strict=True)
    same = all(torch.equal(a, b) for a, b in pairs)
    shadows = zip(ups[False][1].shadow_params, ups[True][1].shadow_params, strict=True)
    ema_same = all(torch.equal(a, b) for a, b in shadows)
    med = {k: sorted(v)[len(v) // 2] for k, v in times.items()}
    return {"net": name, "parameters": sum(p.numel() for p in net.parameters()),
            "loop_ms": med[False] * 1e3, "foreach_ms": med[True] * 1e3,
            "ratio": med[False] / med[True], "weights_equal": same,
            "ema_equal": ema_same}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--steps", type=int, default=10)
    parser.add_argument("--reps", type=int, default=3)
    parser.add_argument("--data", type=Path, default=ROOT / "data" / "compact",
                        help="for the whole-step timing (skipped if missing)")  # fmt: skip
    args = parser.parse_args()
    import torch

    from relightify.model import Autoencoders
    from relightify.networks import build_unet, unet_kwargs
    from relightify.presets import get_preset

    torch.set_num_threads(args.threads)
    preset = get_preset("compact")
    aes = Autoencoders.build("compact")
    shape = aes.latent_shape
    rows = [compare("unet", build_unet(unet_kwargs(preset.unet, shape[0], shape[1]), seed=0),
                    args.steps, args.reps)]  # fmt: skip
    for name, net in aes.nets.items():
        rows.append(compare(f"autoencoder {name}", net, args.steps, args.reps))
    print(f"threads {args.threads}; median ms per update over {args.steps * args.reps} updates\n")
    print("| network | parameters | loop ms | foreach ms | loop / foreach | weights equal | "
          "EMA equal |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['net']} | {r['parameters']:,} | {r['loop_ms']:.1f} | {r['foreach_ms']:.1f} "
              f"| {r['ratio']:.2f} | {r['weights_equal']} | {r['ema_equal']} |")  # fmt: skip
    ae_loop = sum(r["loop_ms"] for r in rows[1:])
    ae_fe = sum(r["foreach_ms"] for r in rows[1:])
    print(f"\nper autoencoder step (4 updates): loop {ae_loop:.1f} ms, foreach {ae_fe:.1f} ms; "
          f"per diffusion step: loop {rows[0]['loop_ms']:.1f} ms, foreach "
          f"{rows[0]['foreach_ms']:.1f} ms")  # fmt: skip
    if args.data.is_dir():
        from bench_train import measure

        for stage in ("autoencoders", "diffusion"):
            m = measure(stage, args.data, "compact", 8, 2, args.threads)
            print(f"whole {stage} step (current code): {m['median_step_s'] * 1e3:.0f} ms")


if __name__ == "__main__":
    main()
