"""``stribeck sweep-plot``: a heat map of a result over two swept parameters and a line plot
of it against the first, one line per value of the second, from a results dataset."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from stribeck.core.errors import DataError
from stribeck.core.sweep.store import read_dataset

MAX_LEVELS = 40
"""beyond this many distinct values an axis is not a grid: the heat map becomes a scatter"""


def _column(t, name: str) -> np.ndarray:
    if name not in t.column_names:
        cols = [c for c in t.column_names if c not in ("cycle_rms_rps", "versions", "worker")]
        raise DataError(f"no column {name!r} in the dataset; it has {', '.join(cols)}")
    v = t.column(name).to_pylist()
    if v and isinstance(next((x for x in v if x is not None), 0.0), list | str):
        raise DataError(f"column {name!r} is not numeric")
    return np.array([math.nan if x is None else float(x) for x in v])


def sweep_plot(dataset: str, x: str, y: str | None, value: str, out: str | Path) -> dict:
    """Write the figure to ``out`` (PNG); returns what it shows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    xs, ys, vs = _rows(read_dataset(dataset), dataset, x, y, value)
    fig, axes = plt.subplots(1, 2 if y else 1, figsize=(12 if y else 6.5, 4.8), squeeze=False)
    doc = {"out": str(out), "rows": len(xs), "x": x, "y": y, "value": value}
    if y:
        doc["heatmap"] = _heatmap(fig, axes[0, 0], xs, ys, vs, x, y, value)
    _lines(axes[0, -1], xs, ys, vs, x, y, value)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return doc


def _rows(t, dataset: str, x: str, y: str | None, value: str):
    """The x, y (zeros without ``y``) and value columns of the rows without an error."""
    xs, vs = _column(t, x), _column(t, value)
    ys = _column(t, y) if y else np.zeros_like(xs)
    ok = np.isfinite(xs) & np.isfinite(ys)
    if "error" in t.column_names:
        ok &= np.array([e is None for e in t.column("error").to_pylist()])
    if not ok.any():
        raise DataError(f"{dataset}: no row without an error to plot")
    return xs[ok], ys[ok], vs[ok]


def _heatmap(fig, ax, xs, ys, vs, x: str, y: str, value: str):
    """The mean value over each (x, y) pair, or a scatter where an axis has too many levels;
    returns what the JSON says of it."""
    ux, uy = np.unique(xs), np.unique(ys)
    if len(ux) <= MAX_LEVELS and len(uy) <= MAX_LEVELS:
        grid = np.full((len(uy), len(ux)), np.nan)
        for i, yv in enumerate(uy):
            for j, xv in enumerate(ux):
                sel = (xs == xv) & (ys == yv) & np.isfinite(vs)
                if sel.any():  # the mean over the parameters not on the axes
                    grid[i, j] = vs[sel].mean()
        im = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(ux)), [f"{v:g}" for v in ux], rotation=45)
        ax.set_yticks(range(len(uy)), [f"{v:g}" for v in uy])
        for i in range(len(uy)):
            for j in range(len(ux)):
                if np.isfinite(grid[i, j]) and len(ux) * len(uy) <= 100:
                    ax.text(j, i, f"{grid[i, j]:.3g}", ha="center", va="center", fontsize=7, color="w")
        shown = {"x": ux.tolist(), "y": uy.tolist(), "value": grid.tolist()}
    else:
        im = ax.scatter(xs, ys, c=vs, cmap="viridis", s=12)
        shown = "scatter"
    fig.colorbar(im, ax=ax, label=value)
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    ax.set_title(value)
    return shown


def _lines(ax, xs, ys, vs, x: str, y: str | None, value: str) -> None:
    """The value against x, one line per level of y (at most 12; else 6 quantiles)."""
    ux, uy = np.unique(xs), np.unique(ys)
    levels = uy if len(uy) <= 12 else np.quantile(uy, np.linspace(0, 1, 6))
    for yv in levels:
        sel = (ys == yv) if len(uy) <= 12 else np.abs(ys - yv) == np.abs(ys - yv).min()
        order = np.argsort(xs[sel])
        ax.plot(xs[sel][order], vs[sel][order], marker="o", label=f"{y} {yv:g}" if y else None)
    if xs.min() > 0 and xs.max() / xs.min() >= 10:  # a geometric grid reads better on a log axis
        ax.set_xscale("log")
        if len(ux) <= 12:
            ax.set_xticks(ux, [f"{v:g}" for v in ux])
            ax.minorticks_off()
    ax.set_xlabel(x)
    ax.set_ylabel(value)
    if y:
        ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    ax.set_title(f"{value}, one line per {y}" if y else value, fontsize=10)
