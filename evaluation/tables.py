"""Tables (Markdown, CSV, LaTeX) and the PSNR-by-yaw figure, made from metrics rows alone."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Callable, Sequence
from pathlib import Path

from uvmaps.image_io import atomic_path

__all__ = ["Table", "fit_note", "fit_table", "mean_of", "plot_by_yaw", "write_tables"]


def mean_of(rows: Sequence[dict], value: str, **where) -> float:
    """Mean of ``value`` over the rows matching ``where`` (a callable or a value per key),
    NaNs skipped; NaN when none."""
    picked = []
    for r in rows:
        if all(w(r[k]) if callable(w) else r[k] == w for k, w in where.items()):
            v = float(r.get(value, math.nan))  # a column an older metrics.csv lacks: NaN
            if not math.isnan(v):
                picked.append(v)
    return sum(picked) / len(picked) if picked else float("nan")


def _abs_yaws(fits: Sequence[dict]) -> list[int]:
    return sorted({abs(r["yaw"]) for r in fits})


def _fitted_count(fits: Sequence[dict], a: int) -> str:
    at = [r for r in fits if abs(r["yaw"]) == a]
    return f"{sum(r['fitted'] for r in at)} of {len(at)}"


def fit_note(fits: Sequence[dict]) -> str:
    """One line for a table fitted by ``relightify.reconstruct``: photos fitted per yaw."""
    counts = ", ".join(f"{'±' if a else ''}{a}°: {_fitted_count(fits, a)}" for a in _abs_yaws(fits))
    return (
        f"Fitted geometry (--fitted): each yaw averages only its fitted photos ({counts} "
        "photos fitted); a photo without a detected face has no row."
    )


def fit_table(fits: Sequence[dict]) -> Table:
    """Per |yaw| (fits.csv rows, ``evaluation.runner.fit_rows``): photos fitted of photos
    taken, and means over the fitted ones of the landmark error, the pose and the agreement
    with the true-geometry unwrap of the same photos."""
    yaws = _abs_yaws(fits)
    t = Table("Fitted geometry: photos fitted and fit quality by yaw (fitted photos only)",
              ["", *[f"±{a}°" if a else "0°" for a in yaws]])  # fmt: skip
    t.add("photos fitted (face detected)", *[_fitted_count(fits, a) for a in yaws])

    def fitted(a: int) -> list[dict]:
        return [r for r in fits if abs(r["yaw"]) == a and r["fitted"]]

    t.add("landmark error (px, fit vs detected)",
          *[mean_of(fitted(a), "landmark_error_px") for a in yaws])  # fmt: skip
    t.add("landmark error (outer-eye distances)",
          *[mean_of(fitted(a), "landmark_error_iod") for a in yaws])  # fmt: skip
    for r in fits:
        r.setdefault("yaw_error_deg", abs(r["yaw_deg"] - r["yaw"]) if r["fitted"] else math.nan)
    t.add("fitted yaw error (degrees, against the camera)",
          *[mean_of(fitted(a), "yaw_error_deg") for a in yaws])  # fmt: skip
    t.add("IoU of known masks, fitted vs true geometry",
          *[mean_of(fitted(a), "known_iou_vs_true") for a in yaws])  # fmt: skip
    t.add("PSNR of shared texels, fitted vs true geometry",
          *[mean_of(fitted(a), "psnr_shared_vs_true") for a in yaws])  # fmt: skip
    return t


class Table:
    """A titled table: header cells and rows of cells (numbers formatted by ``fmt``)."""

    def __init__(self, title: str, header: list[str], note: str = "") -> None:
        self.title, self.header, self.note = title, header, note
        self.rows: list[list] = []

    def add(self, *cells) -> None:
        self.rows.append(list(cells))

    @staticmethod
    def _fmt(cell) -> str:
        if isinstance(cell, float):
            if math.isnan(cell):
                return "-"
            return f"{cell:.3f}" if abs(cell) < 1.5 else f"{cell:.2f}"
        return str(cell)

    def markdown(self) -> str:
        lines = [f"### {self.title}", ""]
        lines.append("| " + " | ".join(self.header) + " |")
        lines.append("|" + "---|" * len(self.header))
        lines += ["| " + " | ".join(self._fmt(c) for c in row) + " |" for row in self.rows]
        if self.note:
            lines += ["", self.note]
        return "\n".join(lines) + "\n"

    def latex(self) -> str:
        def esc(s: str) -> str:
            return s.replace("_", r"\_").replace("%", r"\%").replace("±", r"$\pm$")

        cols = "l" + "c" * (len(self.header) - 1)
        body = [" & ".join(esc(self._fmt(c)) for c in row) + r" \\" for row in self.rows]
        return "\n".join([
            r"% " + self.title, r"\begin{tabular}{" + cols + "}", r"\hline",
            " & ".join(esc(h) for h in self.header) + r" \\", r"\hline", *body, r"\hline",
            r"\end{tabular}", "",
        ])  # fmt: skip

    def csv_rows(self) -> list[list]:
        return [[self.title], self.header, *[[self._fmt(c) for c in r] for r in self.rows], []]


def write_tables(out: Path, tables: Sequence[Table], preamble: str = "") -> None:
    """``table.md``, ``table.csv`` and ``table.tex`` in ``out``, every table in each."""
    md = (preamble + "\n" if preamble else "") + "\n".join(t.markdown() for t in tables)
    with atomic_path(out / "table.md") as tmp:
        tmp.write_text(md)
    buf = io.StringIO()
    writer = csv.writer(buf)
    for t in tables:
        writer.writerows(t.csv_rows())
    with atomic_path(out / "table.csv") as tmp:
        tmp.write_text(buf.getvalue())
    with atomic_path(out / "table.tex") as tmp:
        tmp.write_text("\n".join(t.latex() for t in tables))


def plot_by_yaw(
    path: Path,
    rows: Sequence[dict],
    methods: Sequence[str],
    yaws: Sequence[int],
    panels: Sequence[tuple[str, str]],
    absolute: Callable[[int], int] = abs,
) -> None:
    """One panel per (metric column, title), PSNR against |yaw|, one line per method."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs = sorted({absolute(y) for y in yaws})
    fig, axes = plt.subplots(1, len(panels), figsize=(5.2 * len(panels), 3.8), squeeze=False)
    for ax, (column, title) in zip(axes[0], panels, strict=True):
        for method in methods:
            ys = [mean_of(rows, column, method=method, yaw=lambda y, x=x: absolute(y) == x)
                  for x in xs]  # fmt: skip
            ax.plot(xs, ys, marker="o", label=method)
        ax.set_xticks(xs)
        ax.set_xlabel("yaw (degrees, both signs averaged)")
        ax.set_ylabel("PSNR (dB)")
        ax.set_title(title, fontsize=10)
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8)
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
