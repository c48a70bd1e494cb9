"""Figure helpers: one consistent style, headless (Agg), no pyplot state.

Figures are made with :class:`matplotlib.figure.Figure` and the Agg canvas, so
nothing here touches the global pyplot backend and nothing opens a window.
Every figure function in :mod:`granmech.analysis` returns the Figure; write it
with :func:`save`.

Conventions: lengths in units of the grain radius R, times in µs, speeds in
m/s, energies in J; every axis is labelled with its unit.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib as mpl
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import LinearSegmentedColormap
from matplotlib.figure import Figure

STYLE = {
    "font.size": 9,
    "axes.labelsize": 9,
    "axes.titlesize": 9,
    "legend.fontsize": 7.5,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.3,
    "lines.markersize": 3.5,
    "savefig.bbox": "tight",
}

#: Diverging map for relative local compaction: blue (-) -> green (0) -> red (+) (docs/model.md §5.3).
COMPACTION_CMAP = LinearSegmentedColormap.from_list(
    "granmech_compaction", ["#1f3fff", "#1fa83f", "#ff2a1f"]).with_extremes(bad="0.7")  # grey: no initial match

#: Colours for the channels of the energy budget and other series.
COLORS = {
    "data": "#333333", "fit": "#d62728", "fit2": "#1f77b4", "window": "#ffbf00",
    "stop": "#2ca02c", "onset": "#9467bd", "projectile": "black",
}

US = 1e6  # s -> µs


def new_figure(nrows: int = 1, ncols: int = 1, width: float = 6.0, height: float = 4.0,
               squeeze: bool = True, **subplot_kw):
    """A Figure with an Agg canvas and its axes (``squeeze`` as in pyplot.subplots)."""
    with mpl.rc_context(STYLE):
        fig = Figure(figsize=(width, height))
        FigureCanvasAgg(fig)
        axes = fig.subplots(nrows, ncols, squeeze=squeeze, **subplot_kw)
    return fig, axes


def save(fig: Figure, path: str | os.PathLike, dpi: int = 150) -> str:
    """Write a figure (format from the suffix, PNG by default); create folders; return the path."""
    p = Path(path)
    if not p.suffix:
        p = p.with_suffix(".png")
    p.parent.mkdir(parents=True, exist_ok=True)
    with mpl.rc_context(STYLE):
        fig.savefig(p, dpi=dpi)
    return str(p)


def log_ticks_at(ax, values, axis: str = "x") -> None:
    """A log axis ticked at ``values`` only, in plain numbers (no minor ticks), with a margin."""
    from matplotlib.ticker import NullFormatter, NullLocator

    vs = sorted({float(v) for v in values})
    getattr(ax, f"set_{axis}scale")("log")
    a = getattr(ax, f"{axis}axis")
    a.set_minor_locator(NullLocator())
    a.set_minor_formatter(NullFormatter())
    getattr(ax, f"set_{axis}ticks")(vs, [f"{v:g}" for v in vs])
    getattr(ax, f"set_{axis}lim")(vs[0] / 1.35, vs[-1] * 1.35)


def note(ax, text: str) -> None:
    """Write a message in the middle of an empty axes (e.g. 'no ejecta')."""
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", fontsize=9, color="0.4")
