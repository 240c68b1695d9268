"""Dataset throughput of ``datagen.render_uv`` at 128 and 256 texels square.

For each size, the command runs in a fresh subprocess on a fresh folder (default faces, the
shipped maps, the command's default spp and depth) and reports samples per second and the
subprocess's peak RSS (VmHWM). As a baseline in the same subprocess, one bare bake of the
same size (``UVBaker.bake`` after warm-up) is timed: the ratio per-sample time / bake time
shows what the pipeline (face generation, skin tone, EXR writing, packing) adds.

    python benchmarks/bench_render_uv.py                 # 12 subjects x 4 maps per size
    python benchmarks/bench_render_uv.py --subjects 30
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import json, sys, time
sys.path.insert(0, {root!r})
import numpy as np
from datagen.render_uv import RenderUVConfig, run
from datagen.default_faces import FaceGenerator, skin_maps
from datagen.uv_bake import BakeSettings, UVBaker
from envmaps.io import list_envmaps, read_envmap

from pathlib import Path
cfg = RenderUVConfig(out=Path({out!r}), num_subjects={subjects}, per_subject={per}, res={res},
                     generated_envmaps=0)
t0 = time.perf_counter()
summary = run(cfg, progress=False)
total = time.perf_counter() - t0
face = FaceGenerator({res}).generate(np.random.default_rng(0))
env = read_envmap(list_envmaps({envmaps!r})[0])
baker = UVBaker(face.subject.mesh, skin_maps(face.subject), env, max_depth=cfg.max_depth)
settings = BakeSettings(spp=cfg.spp, max_depth=cfg.max_depth)
baker.bake(settings)
best = 1e9
for _ in range(3):
    t = time.perf_counter(); baker.bake(settings); best = min(best, time.perf_counter() - t)
hwm = [l for l in open('/proc/self/status') if l.startswith('VmHWM')][0]
print(json.dumps(dict(samples=summary['written'], seconds=total, bake=best,
                      spp=cfg.spp, max_depth=cfg.max_depth,
                      peak_mb=int(hwm.split()[1]) / 1024)))
"""


def measure(res: int, subjects: int, per: int) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        code = CHILD.format(root=str(ROOT), out=str(Path(tmp) / "ds"), subjects=subjects,
                            per=per, res=res, envmaps=str(ROOT / "envmaps"))  # fmt: skip
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                              check=True)  # fmt: skip
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--subjects", type=int, default=12)
    parser.add_argument("--per-subject", type=int, default=4)
    parser.add_argument("--sizes", type=int, nargs="+", default=[128, 256])
    args = parser.parse_args()
    print(f"{'res':>5} {'samples':>8} {'seconds':>8} {'samples/s':>10} {'bake s':>8} "
          f"{'per-sample/bake':>16} {'peak MB':>8}")  # fmt: skip
    for res in args.sizes:
        r = measure(res, args.subjects, args.per_subject)
        per_sample = r["seconds"] / r["samples"]
        rate = r["samples"] / r["seconds"]
        print(f"{res:>5} {r['samples']:>8} {r['seconds']:>8.1f} {rate:>10.2f} "
              f"{r['bake']:>8.3f} {per_sample / r['bake']:>16.2f} {r['peak_mb']:>8.0f}"
              f"   (spp {r['spp']}, depth {r['max_depth']})")  # fmt: skip


if __name__ == "__main__":
    main()
