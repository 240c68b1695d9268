"""Cost of one completion per inpainting algorithm, and of one MCG step over one DDIM step.

On one model (``--checkpoint``, else the compact default checkpoint if trained, else an
untrained model of ``--preset``: the weights do not change the cost), with the same start
noise and the same problem (a synthetic partial texture, the left 60 % of the UV layout
known), each algorithm completes one texture at the paper's sampler settings (T = 1000
levels; MCG+DDIM N = 200; RePaint jump_length 10, jump_n_sample 10). Reported: wall time,
model calls (counted by the harness) and seconds per call.

The step ratio times the same UNet in MCG+DDIM steps (forward plus the gradient with respect
to z_t) and in plain DDIM steps (forward only), ``--ratio-steps`` of each, alternated over
``--repeats`` rounds; the median of the per-round ratios is reported (the machine may be
shared). The paper's Table 3 implies MCG / Score-SDE = 60 s / 17 s = 3.5 on an RTX 2080 Ti.

With a CUDA GPU, the paper preset (512 px, 64 x 64 x 12 latents) is timed too: MCG+DDIM with
200 steps (the paper: 12 s on an RTX 2080 Ti), with the card's name.

    python benchmarks/bench_samplers.py                  # compact preset, this CPU
    python benchmarks/bench_samplers.py --quick          # a tenth of the steps, to try it
"""

from __future__ import annotations

import argparse
import json
import statistics
from pathlib import Path

import torch

from relightify.complete import complete, sample_prior
from relightify.inpaint import INPAINTING, algorithm
from relightify.model import DEFAULT_CHECKPOINT, LatentModel


def paper_params(quick: bool) -> dict:
    """The paper's sampler settings (a tenth of the steps with quick)."""
    scale = 10 if quick else 1
    return {
        "score_sde": algorithm("score_sde").Params(num_steps=1000 // scale),
        "repaint": algorithm("repaint").Params(num_steps=1000 // scale),
        "mcg": algorithm("mcg").Params(num_steps=1000 // scale),
        "mcg_ddim": algorithm("mcg_ddim").Params(num_steps=200 // scale),
    }


def load(preset: str, checkpoint: Path | None, device: torch.device) -> tuple[LatentModel, str]:
    path = checkpoint or (DEFAULT_CHECKPOINT if preset == "compact" else None)
    if path is not None and Path(path).exists():
        return LatentModel.from_checkpoint(path).to(device), str(path)
    return LatentModel.random(preset).to(device), f"untrained {preset} model"


def make_problem(model: LatentModel, device: torch.device):
    """A partial texture with the left 60 % of the layout known: (maps, observed)."""
    g = torch.Generator().manual_seed(0)
    res = model.res
    maps = torch.rand(1, 10, res, res, generator=g) * 2 - 1
    known = torch.zeros(1, 1, res, res)
    known[..., : int(0.6 * res)] = 1.0
    return maps.to(device), {"texture": known.to(device)}


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize()


def time_run(
    model, name: str, params, problem, device, seed: int = 0, step_times: list | None = None
) -> tuple[float, int]:
    """(seconds, model calls) of one completion's sampling loop (of the prior when
    ``problem`` is None); ``step_times`` collects each
    step's seconds (the callback synchronises the device after every step)."""

    def callback(_info: dict) -> None:
        sync(device)

    if problem is None:  # the prior (DDIM steps for the ratio)
        result = sample_prior(model, 1, algorithm=name, params=params, seed=seed, callback=callback)
    else:
        maps, observed = problem
        result = complete(model, maps, observed, algorithm=name, params=params, seed=seed,
                          paste_known=False, callback=callback)  # fmt: skip
    if step_times is not None:
        step_times.extend(result.step_seconds)
    return result.seconds, result.model_calls


def step_ratio(model, problem, device, steps: int, repeats: int) -> dict:
    """One MCG+DDIM step over one DDIM step of the same UNet: the median of every timed MCG
    step over the median of every timed DDIM step (``repeats`` runs of ``steps`` steps each,
    the two alternating, which goes first alternating between rounds). Medians of single
    steps shrug off the slow spells of a shared machine; the per-round ratios of total times
    are reported too."""
    mcg = algorithm("mcg_ddim").Params(num_steps=steps)
    ddim = algorithm("ddim").Params(num_steps=steps)
    time_run(model, "mcg_ddim", algorithm("mcg_ddim").Params(num_steps=2), problem, device)
    time_run(model, "ddim", algorithm("ddim").Params(num_steps=2), None, device)
    per_step: dict[str, list[float]] = {"mcg_ddim": [], "ddim": []}
    rounds = []
    for r in range(repeats):
        runs = {}
        for name in ("mcg_ddim", "ddim") if r % 2 == 0 else ("ddim", "mcg_ddim"):
            params, c = (mcg, problem) if name == "mcg_ddim" else (ddim, None)
            runs[name] = time_run(model, name, params, c, device, r, per_step[name])[0]
        rounds.append(runs["mcg_ddim"] / runs["ddim"])
    mcg_s, ddim_s = (statistics.median(per_step[k]) for k in ("mcg_ddim", "ddim"))
    return {"mcg_step_s": mcg_s, "ddim_step_s": ddim_s, "ratio": mcg_s / ddim_s,
            "ratios": rounds}  # fmt: skip


def layout_speedup(model, problem, device, steps: int, repeats: int) -> dict:
    """Step times with the UNet in NCHW (contiguous) over NHWC (channels_last, the model's
    default), rounds alternating between the two layouts; > 1 means NHWC is faster."""
    figures: dict[str, list[tuple[float, float]]] = {"nchw": [], "nhwc": []}
    formats = {"nchw": torch.contiguous_format, "nhwc": torch.channels_last}
    try:
        for r in range(repeats):
            for name in ("nchw", "nhwc") if r % 2 == 0 else ("nhwc", "nchw"):
                model.set_memory_format(formats[name])
                x = step_ratio(model, problem, device, steps, 1)
                figures[name].append((x["mcg_step_s"], x["ddim_step_s"]))
    finally:
        model.set_memory_format(torch.channels_last)
    med = {k: [statistics.median(col) for col in zip(*v, strict=True)] for k, v in figures.items()}
    return {
        "mcg_step_s": {k: v[0] for k, v in med.items()},
        "ddim_step_s": {k: v[1] for k, v in med.items()},
        "mcg_speedup": med["nchw"][0] / med["nhwc"][0],
        "ddim_speedup": med["nchw"][1] / med["nhwc"][1],
    }


def gpu_paper_preset() -> dict | None:
    if not torch.cuda.is_available():
        return None
    device = torch.device("cuda")
    model = LatentModel.random("paper").to(device)
    problem = make_problem(model, device)
    params = algorithm("mcg_ddim").Params(num_steps=200)
    time_run(model, "mcg_ddim", algorithm("mcg_ddim").Params(num_steps=3), problem, device)
    seconds, calls = time_run(model, "mcg_ddim", params, problem, device)
    return {"card": torch.cuda.get_device_name(0), "mcg_ddim_200_s": seconds, "calls": calls}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--preset", default="compact", choices=["tiny", "compact", "paper"])
    ap.add_argument("--checkpoint", type=Path, default=None)
    ap.add_argument("--threads", type=int, default=1, help="torch CPU threads (default 1)")
    ap.add_argument("--ratio-steps", type=int, default=50, help="steps per timed run")
    ap.add_argument("--repeats", type=int, default=15, help="rounds of the step ratio")
    ap.add_argument("--ratio-only", action="store_true", help="only the MCG / DDIM step ratio")
    ap.add_argument("--quick", action="store_true", help="a tenth of the sampler steps")
    ap.add_argument("--json", type=Path, default=None, help="also write the figures here")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    device = torch.device("cpu")
    model, source = load(args.preset, args.checkpoint, device)
    problem = make_problem(model, device)
    print(f"# {source}: maps {model.res} px, latents {model.latent_shape}, T ="
          f" {model.schedule.num_steps}; CPU, {args.threads} thread(s)\n")  # fmt: skip
    time_run(model, "mcg_ddim", algorithm("mcg_ddim").Params(num_steps=2), problem, device)
    rows = {}
    if not args.ratio_only:
        print("| algorithm | settings | wall time (s) | model calls | s per call |")
        print("|---|---|---|---|---|")
    for name, params in () if args.ratio_only else paper_params(args.quick).items():
        seconds, calls = time_run(model, name, params, problem, device)
        rows[name] = {"seconds": seconds, "calls": calls, "params": vars(params)}
        settings = ", ".join(f"{k}={v}" for k, v in vars(params).items())
        print(f"| {name} | {settings} | {seconds:.1f} | {calls} | {seconds / calls:.4f} |")
    ratio = step_ratio(model, problem, device, args.ratio_steps, args.repeats)
    print(
        f"\nMCG step / DDIM step (same UNet, {args.ratio_steps} steps x {args.repeats} rounds):"
        f" {ratio['ratio']:.2f} (median step over median step; per-round totals"
        f" {', '.join(f'{r:.2f}' for r in ratio['ratios'])});"
        f" MCG step {ratio['mcg_step_s'] * 1e3:.1f} ms, DDIM step {ratio['ddim_step_s'] * 1e3:.1f}"
        " ms. Goal: at most 2.0."
    )
    layout = layout_speedup(model, problem, device, args.ratio_steps, max(3, args.repeats // 3))
    ms = {k: {f: v * 1e3 for f, v in layout[f"{k}_step_s"].items()} for k in ("ddim", "mcg")}
    print(
        f"UNet layout NHWC (default) vs NCHW: DDIM step {ms['ddim']['nhwc']:.1f} vs"
        f" {ms['ddim']['nchw']:.1f} ms ({layout['ddim_speedup']:.2f}x), MCG step"
        f" {ms['mcg']['nhwc']:.1f} vs {ms['mcg']['nchw']:.1f} ms ({layout['mcg_speedup']:.2f}x)."
    )
    per_call = {k: v["seconds"] / v["calls"] for k, v in rows.items()}
    if rows:
        print(
            f"MCG / Score-SDE per completion:"
            f" {rows['mcg']['seconds'] / rows['score_sde']['seconds']:.2f} (per call"
            f" {per_call['mcg'] / per_call['score_sde']:.2f}); paper Table 3: 60 / 17 = 3.5."
        )
    gpu = gpu_paper_preset()
    if gpu is None:
        print("No CUDA GPU here: the paper preset (MCG+DDIM, 200 steps; paper: 12 s on an RTX"
              " 2080 Ti) was not timed.")  # fmt: skip
    else:
        print(f"Paper preset on {gpu['card']}: MCG+DDIM, 200 steps, {gpu['mcg_ddim_200_s']:.1f} s.")
    if args.json:
        record = {"model": source, "threads": args.threads, "algorithms": rows, "step_ratio": ratio,
                  "layout": layout, "gpu": gpu, "inpainting": list(INPAINTING)}  # fmt: skip
        args.json.write_text(json.dumps(record, indent=2))


if __name__ == "__main__":
    main()
