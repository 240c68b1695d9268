"""The training log: a CSV of losses every few steps, a PNG plot of it, a CSV of validation
figures per checkpoint. Only the main process writes."""

from __future__ import annotations

import csv
from pathlib import Path

from uvmaps.image_io import atomic_path

__all__ = ["CsvLog", "plot_losses"]


class CsvLog:
    """Rows of numbers keyed by column; a restarted run keeps only rows with ``step`` at or
    before the step it resumes from (the rest were after its last checkpoint)."""

    def __init__(self, path: Path, keep_until_step: int) -> None:
        self.path = path
        self.rows: list[dict[str, float]] = []
        if path.is_file() and keep_until_step > 0:
            with open(path, newline="") as f:
                rows = [{k: float(v) for k, v in r.items() if v != ""} for r in csv.DictReader(f)]
            self.rows = [r for r in rows if r["step"] <= keep_until_step]

    def append(self, row: dict[str, float]) -> None:
        self.rows.append(row)

    def write(self) -> None:
        columns: list[str] = []
        for row in self.rows:
            columns += [k for k in row if k not in columns]
        with atomic_path(self.path) as tmp, open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=columns)
            writer.writeheader()
            for row in self.rows:
                writer.writerow({k: _fmt(v) for k, v in row.items()})


def _fmt(v: float) -> str:
    return str(int(v)) if float(v).is_integer() and abs(v) < 1e15 else f"{v:.6g}"


def plot_losses(rows: list[dict[str, float]], columns: list[str], path: Path, title: str) -> None:
    """Each column against ``step``, log scale, to a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4), dpi=100)
    steps = [r["step"] for r in rows]
    for c in columns:
        pts = [(s, r[c]) for s, r in zip(steps, rows, strict=True) if c in r and r[c] > 0]
        if pts:
            ax.plot(*zip(*pts, strict=True), label=c, lw=1.2)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.set_ylabel("loss")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
