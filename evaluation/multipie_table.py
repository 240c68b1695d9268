"""``python -m evaluation.multipie_table``: texture completion by yaw (the paper's Table 1).

On the synthetic yaw protocol (``docs/protocol.md``): test-split faces photographed at
yaw 0, +-30, +-60 and +-90 degrees, unwrapped to UV, completed by every method on the same
inputs and seeds, and scored over the face region of the layout against the multi-view truth
(and the dataset's normal-view texture). Writes ``OUT/metrics.csv`` (one row per sample,
method and yaw), ``table.md``, ``table.csv``, ``table.tex`` and ``psnr_by_yaw.png``, all from
the metrics alone (``--from-metrics`` rebuilds them without computing), and ``config.json``.
With ``--fitted`` each photo is unwrapped through the geometry fitted to it (the whole
single-photo pipeline); ``fits.csv`` and the tables then say how many photos of each yaw were
fitted (a yaw averages its fitted photos only).

    python -m evaluation.multipie_table                 # the default run (see README)
    python -m evaluation.multipie_table --quick --out /tmp/mp   # a 2-subject smoke run
    python -m evaluation.multipie_table --from-metrics  # tables again from metrics.csv
    python -m evaluation.multipie_table --fitted --out results/multipie_table_fitted
"""

from __future__ import annotations

from pathlib import Path

from evaluation.runner import EvalConfig, command_main, metrics_rows, read_fits, samples_noun
from evaluation.tables import Table, fit_note, fit_table, mean_of, plot_by_yaw, write_tables

__all__ = ["PUBLISHED", "main", "make_tables"]

# Relightify's Table 1 (Multi-PIE, UVDB-MP protocol): PSNR and SSIM at 0, +-30, +-60, +-90.
PUBLISHED = {
    "CE": ([23.03, 21.93, 20.27, 19.63], [0.920, 0.892, 0.888, 0.718]),
    "UV-GAN": ([23.36, 22.25, 20.53, 19.83], [0.924, 0.897, 0.892, 0.725]),
    "OSTeC": ([23.95, 22.54, 21.04, 20.44], [0.928, 0.902, 0.898, 0.746]),
    "Relightify": ([26.00, 24.73, 24.65, 20.58], [0.928, 0.916, 0.917, 0.874]),
}


def _by_yaw(rows, method, column, yaws) -> list[float]:
    return [mean_of(rows, column, method=method, yaw=lambda y, a=a: abs(y) == a) for a in yaws]


def make_tables(
    rows: list[dict], fits: list[dict] | None = None, noun: str = "test samples"
) -> list[Table]:
    """The tables of ``table.md`` from metrics rows; ``fits`` (``fits.csv``, a fitted
    geometry): a note on each table and the fit table; ``noun``: what the samples are
    (``runner.samples_noun``)."""
    methods = list(dict.fromkeys(r["method"] for r in rows))
    yaws = sorted({abs(r["yaw"]) for r in rows})
    heads = [f"±{a}°" if a else "0°" for a in yaws]
    samples = len({r["sample"] for r in rows})
    tables = []
    for suffix, what in (("", "the multi-view truth"), ("_dataset_t", "the dataset's T")):
        t = Table(f"Texture completion against {what} (face region, {samples} {noun})",
                  ["method", "metric", *heads])  # fmt: skip
        for m in methods:
            t.add(m, "PSNR", *_by_yaw(rows, m, f"psnr{suffix}", yaws))
            t.add(m, "SSIM", *_by_yaw(rows, m, f"ssim{suffix}", yaws))
        first = methods[0]
        t.add("(observed texels alone: the unwrap's ceiling)", "PSNR",
              *_by_yaw(rows, first, f"psnr_observed{suffix}", yaws))  # fmt: skip
        tables.append(t)
    h = Table("Hidden texels only, PSNR against the multi-view truth", ["method", *heads])
    for m in methods:
        h.add(m, *_by_yaw(rows, m, "psnr_hidden", yaws))
    h.add("(share of face texels observed)", *_by_yaw(rows, methods[0], "observed_share", yaws))
    tables.append(h)
    families = sorted({r["family"] for r in rows})
    f = Table("PSNR (multi-view truth) by lighting family, all yaws", ["method", *families])
    for m in methods:
        f.add(m, *[mean_of(rows, "psnr", method=m, family=fam) for fam in families])
    tables.append(f)
    p = Table("Published figures on other data (Relightify Table 1, Multi-PIE; not ours)",
              ["method", "metric", "0°", "±30°", "±60°", "±90°"])  # fmt: skip
    for name, (psnr, ssim) in PUBLISHED.items():
        p.add(name, "PSNR", *psnr)
        p.add(name, "SSIM", *ssim)
    tables.append(p)
    if fits:
        for t in tables[:-1]:
            t.note = fit_note(fits)
        tables.insert(len(tables) - 1, fit_table(fits))
    return tables


def write_outputs(out: Path, rows: list[dict], noun: str = "test samples") -> None:
    write_tables(out, make_tables(rows, read_fits(out), noun))
    methods = list(dict.fromkeys(r["method"] for r in rows))
    yaws = sorted({r["yaw"] for r in rows})
    plot_by_yaw(out / "psnr_by_yaw.png", rows, methods, yaws,
                [("psnr", "whole face vs multi-view truth"),
                 ("psnr_hidden", "hidden texels vs multi-view truth"),
                 ("psnr_dataset_t", "whole face vs dataset T")])  # fmt: skip


def run(cfg: EvalConfig) -> Path:
    out = cfg.out or Path("results/multipie_table")
    write_outputs(out, metrics_rows(cfg, out), samples_noun(cfg, out))
    return out


def main(argv: list[str] | None = None) -> int:
    return command_main("evaluation.multipie_table", EvalConfig, run, __doc__, argv)


if __name__ == "__main__":
    raise SystemExit(main())
