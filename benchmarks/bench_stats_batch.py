"""The training stages' ``stats_batch`` (the batch of their encoding, validation and latent
statistics, none of which touches the weights): seconds at each batch size against the
baseline batch of 32, run in the same process, and whether the outputs are bit-identical.

    .venv/bin/python benchmarks/bench_stats_batch.py --threads 2
    .venv/bin/python benchmarks/bench_stats_batch.py --autoencoders out/compact_ae_v3 --n 512

Times (best of ``--repeats``) of, on the first ``--n`` training samples of ``--data``:

- ``encode``: the diffusion stage's ``encode_split`` (scaled posterior means), run at start-up
  on the whole training split, its mirror images and the val split;
- ``validate``: the autoencoder stage's ``validate_autoencoders`` (encode, decode, PSNR, SSIM),
  at every checkpoint on the val split;
- ``latent stats``: its ``latent_statistics``, at every checkpoint on the training split.

``identical`` compares each batch size's encoding and latent statistics with the baseline's
bit for bit (the validation figures are sums of per-batch sums, so they move in the sixth
significant digit with the batch; that column shows the largest difference)."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch


class _Head:
    """The first ``n`` samples of a :class:`relightify.data.PackedSplit`."""

    def __init__(self, split, n: int) -> None:
        self.split, self.n = split, min(n, len(split))

    def __len__(self) -> int:
        return self.n

    def batch(self, idx, mirror=None):
        return self.split.batch(idx, mirror=mirror)


def _best(fn, repeats: int):
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def main() -> None:
    from relightify.data import PackedSplit
    from relightify.model import DEFAULT_CHECKPOINT, Autoencoders, LatentModel
    from relightify.training.autoencoders import latent_statistics, validate_autoencoders
    from relightify.training.diffusion import encode_split

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("data/compact"))
    ap.add_argument("--autoencoders", type=Path, default=None,
                    help="a run folder or autoencoders.safetensors (default: the shipped "
                    "checkpoint's autoencoders)")  # fmt: skip
    ap.add_argument("--n", type=int, default=256, help="samples per measurement")
    ap.add_argument("--batches", type=int, nargs="+", default=[32, 16, 8])
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--threads", type=int, default=2)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    if args.autoencoders is None:
        aes = LatentModel.from_checkpoint(DEFAULT_CHECKPOINT).autoencoders
    else:
        path = args.autoencoders
        aes, _ = Autoencoders.from_checkpoint(path / "autoencoders.safetensors"
                                              if path.is_dir() else path)  # fmt: skip
    aes = aes.eval().requires_grad_(False)
    res = aes.res
    train = _Head(PackedSplit(args.data, "train", res), args.n)
    val = _Head(PackedSplit(args.data, "val", res), args.n)
    base = args.batches[0]
    rows, ref = [], None
    for b in args.batches:
        t_enc, z = _best(lambda b=b: encode_split(aes, train, b, "cpu"), args.repeats)
        t_val, v = _best(lambda b=b: validate_autoencoders(aes, val, b, "cpu"), args.repeats)
        t_st, s = _best(lambda b=b: latent_statistics(aes, train, b, "cpu"), args.repeats)
        if ref is None:
            ref = (z, v, s)
        same = torch.equal(z, ref[0]) and s == ref[2]
        dv = max(abs(v[k] - ref[1][k]) for k in v)
        rows.append((b, t_enc, t_val, t_st, same, dv))
    print(f"stats_batch on {train.n} train / {val.n} val samples at {res} px, {args.threads} "
          f"threads, best of {args.repeats}; ratios against batch {base}")  # fmt: skip
    print(
        "| batch | encode s | validate s | latent stats s | all three / baseline | "
        "encoding and stats identical | largest val figure change |"
    )
    print("|---|---|---|---|---|---|---|")
    total0 = sum(rows[0][1:4])
    for b, te, tv, ts, same, dv in rows:
        print(f"| {b} | {te:.2f} | {tv:.2f} | {ts:.2f} | {(te + tv + ts) / total0:.3f} | "
              f"{'yes' if same else 'NO'} | {dv:.2g} |")  # fmt: skip


if __name__ == "__main__":
    main()
