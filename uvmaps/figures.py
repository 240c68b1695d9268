"""Labelled image grids (contact sheets), the one figure helper of every command that draws one.

:func:`image_grid` lays out images in [0, 1] as a grid of panels with axes off, optional
column titles, per-panel titles, row labels and a figure title, and writes a PNG atomically
(:func:`uvmaps.image_io.atomic_path`). It uses matplotlib's Agg backend and closes its figure.
The PNG is ``panel_size * (columns, rows) * dpi`` pixels; it carries no matplotlib version, so
the same images and matplotlib give the same bytes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from uvmaps.image_io import atomic_path

__all__ = ["image_grid"]

Panels = Mapping[str, np.ndarray] | Sequence[np.ndarray | None]


def _panels(rows: Sequence[Panels]) -> list[list[tuple[str | None, np.ndarray | None]]]:
    """Rows of (title, image) with every image as (H, W) or (H, W, 3) float in [0, 1]."""
    if isinstance(rows, Mapping) or not len(rows):
        raise ValueError("image_grid: rows must be a non-empty list of dicts or of lists")
    grid = []
    for r, row in enumerate(rows):
        items = list(row.items()) if isinstance(row, Mapping) else [(None, im) for im in row]
        cells = []
        for c, (title, image) in enumerate(items):
            if image is None:
                cells.append((title, None))
                continue
            data = np.asarray(image)
            if data.ndim == 3 and data.shape[2] == 1:
                data = data[..., 0]
            if not (data.ndim == 2 or (data.ndim == 3 and data.shape[2] == 3)) or 0 in data.shape:
                name = f"{title!r} " if title is not None else ""
                raise ValueError(
                    f"image_grid: panel {name}(row {r}, column {c}) has shape "
                    f"{np.shape(image)}; expected (H, W), (H, W, 1) or (H, W, 3)"
                )
            cells.append((title, np.clip(data.astype(np.float32), 0.0, 1.0)))
        grid.append(cells)
    return grid


def _columns(grid: list, col_titles: Sequence[str] | None, row_labels: Sequence[str] | None) -> int:
    """The number of columns of ``image_grid``'s grid, after checking that it has some and
    that its titles and labels fit it (``ValueError`` otherwise)."""
    n_cols = max(len(row) for row in grid)
    if n_cols == 0:
        raise ValueError("image_grid: every row is empty")
    if col_titles is not None:
        if any(t is not None for row in grid for t, _ in row):
            raise ValueError("image_grid: col_titles go with rows of lists, not of dicts")
        if len(col_titles) > n_cols:
            raise ValueError(f"image_grid: {len(col_titles)} col_titles for {n_cols} columns")
    if row_labels is not None and len(row_labels) != len(grid):
        raise ValueError(f"image_grid: {len(row_labels)} row_labels for {len(grid)} rows")
    return n_cols


def image_grid(
    path: str | Path,
    rows: Sequence[Panels],
    *,
    col_titles: Sequence[str] | None = None,
    row_labels: Sequence[str] | None = None,
    panel_size: tuple[float, float] = (2.5, 2.5),
    cmap: str = "gray",
    title: str | None = None,
    dpi: float = 100,
    fontsize: float = 9,
    label_fontsize: float = 8,
    interpolation: str | None = None,
) -> Path:
    """Draw a grid of images and write it to ``path`` as PNG; returns ``path``.

    ``rows``: one entry per row, either a dict ``{panel title: image}`` (every panel titled) or a
    list of images (``None`` leaves a cell empty); rows may be shorter than the widest one.
    Images are (H, W), (H, W, 1) (drawn with ``cmap``, grey by default) or (H, W, 3), values in
    [0, 1] (clipped). ``col_titles`` title the first row's panels (lists only), ``row_labels``
    label each row at its left, ``title`` the figure. ``panel_size`` is (width, height) in
    inches of one cell, so the PNG is ``round(width * columns * dpi)`` by
    ``round(height * rows * dpi)`` pixels. A panel of another shape raises ``ValueError`` naming
    it, before anything is drawn or written.
    """
    grid = _panels(rows)
    n_cols = _columns(grid, col_titles, row_labels)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    width, height = panel_size
    fig, axes = plt.subplots(
        len(grid), n_cols, figsize=(width * n_cols, height * len(grid)), squeeze=False
    )
    try:
        for r, row in enumerate(grid):
            for c in range(n_cols):
                ax = axes[r, c]
                # Axes off, but kept so that a row label (the y label) can still be drawn.
                ax.set_xticks([])
                ax.set_yticks([])
                for spine in ax.spines.values():
                    spine.set_visible(False)
                if c >= len(row) or row[c][1] is None:
                    ax.set_facecolor("none")
                    continue
                panel_title, image = row[c]
                ax.imshow(
                    image, cmap=cmap if image.ndim == 2 else None, vmin=0.0, vmax=1.0,
                    interpolation=interpolation,
                )  # fmt: skip
                if panel_title is None and r == 0 and col_titles is not None:
                    panel_title = col_titles[c] if c < len(col_titles) else None
                if panel_title is not None:
                    ax.set_title(panel_title, fontsize=fontsize)
            if row_labels is not None:
                axes[r, 0].set_ylabel(row_labels[r], fontsize=label_fontsize)
        if title is not None:
            fig.suptitle(title, fontsize=fontsize + 1)
        fig.tight_layout()
        path = Path(path)
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=dpi, format="png", metadata={"Software": None})
    finally:
        plt.close(fig)
    return path
