"""Cost of the seamless paste against the plain paste and the decoder, in one process.

On the shipped checkpoint (the weights do not change the cost), a batch of ``--batch`` maps
(default 7: one protocol sample's yaws) with the left 40-60 % of the layout's face region
observed (a different mask per map, so nothing is reused across the batch): the median over
``--repeats`` of the wall time of ``paste_observed``, of ``seamless_paste`` and of
``model.decode`` on the same batch, and the ratios seamless / plain and seamless / decode.

    python benchmarks/bench_seamless_paste.py
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch

from datagen.face_model import FaceModel
from relightify.inpaint.latent_constraint import paste_observed, seamless_paste
from relightify.model import DEFAULT_CHECKPOINT, LatentModel


def _median_seconds(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, default=7)
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = LatentModel.from_checkpoint(DEFAULT_CHECKPOINT)
    res = model.res
    layout = torch.from_numpy(FaceModel.default().face_mask_texture(res).astype("float32"))
    layout = layout[None, None]
    g = torch.Generator().manual_seed(0)
    maps = torch.rand(args.batch, 10, res, res, generator=g) * 2 - 1
    partial = torch.rand(args.batch, 10, res, res, generator=g) * 2 - 1
    cols = torch.arange(res).reshape(1, 1, 1, res)
    split = torch.linspace(0.4, 0.6, args.batch).reshape(-1, 1, 1, 1) * res
    observed = {"texture": (cols < split).float() * layout}
    z = torch.randn(args.batch, *model.latent_shape, generator=g)
    channels = model.map_channels
    plain = _median_seconds(lambda: paste_observed(maps, partial, observed, channels), args.repeats)
    seamless = _median_seconds(
        lambda: seamless_paste(maps, partial, observed, channels, layout), args.repeats
    )
    with torch.no_grad():
        decode = _median_seconds(lambda: model.decode(z), args.repeats)
    print(f"batch {args.batch} x {res}x{res}, {args.threads} thread(s), median of {args.repeats}")
    print(f"plain paste    {plain * 1e3:8.2f} ms")
    print(f"seamless paste {seamless * 1e3:8.2f} ms ({seamless / args.batch * 1e3:.2f} ms a map)")
    print(f"decode         {decode * 1e3:8.2f} ms")
    print(f"seamless / plain {seamless / plain:.1f}, seamless / decode {seamless / decode:.2f}")


if __name__ == "__main__":
    main()
