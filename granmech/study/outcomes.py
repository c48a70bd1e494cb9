"""Outcome maps of a collision sweep: class fractions with binomial intervals, and their figures.

Everything here reads the results table of a collision sweep (:func:`run_sweep`'s
DataFrame or ``results.parquet``): the configuration columns ``v`` [m/s] and ``b``
[(r_0 + r_1)], the aggregate columns, and the outcome keys of
:class:`~granmech.analysis.collision.CollisionOutcome`.  docs/study.md, "Collision sweeps".
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np

from .params import AGGREGATE_PARAMS

#: The outcome classes, in the order of the tables and figures.
CLASSES = ("fusion", "sliding", "fragmentation")
#: Their colours in the figures.
CLASS_COLORS = {"fusion": "#1f77b4", "sliding": "#2ca02c", "fragmentation": "#d62728"}


def wilson_interval(k: int, n: int, z: float = 1.0) -> tuple[float, float]:
    """The Wilson score interval (Wilson 1927, J. Am. Stat. Assoc. 22, 209) of a binomial
    fraction k / n; ``z`` = 1 gives the 68 % interval.  (nan, nan) for n = 0."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return max(0.0, centre - half), min(1.0, centre + half)


def group_columns(df) -> list[str]:
    """The aggregate parameters that vary over the table (the panels of the figures)."""
    return [c for c in AGGREGATE_PARAMS if c in df and df[c].nunique(dropna=True) > 1]


def _mean_sem(values) -> tuple[float, float]:
    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if len(x) == 0:
        return math.nan, math.nan
    return float(x.mean()), float(x.std(ddof=1) / math.sqrt(len(x))) if len(x) > 1 else math.nan


def outcome_table(df, by: list[str] | None = None, z: float = 1.0):
    """One row per (group, b, v): the number of classified runs, the count and fraction of each
    class with its Wilson interval (``z`` = 1: 68 %), and mean ± standard error of the largest
    fragment's mass fraction, its filling factor phi_c and the end time.

    ``by``: the grouping columns (default: :func:`group_columns`, then ``b`` and ``v``).
    Failed runs and runs without a class are left out (``n_unclassified`` counts them).
    """
    import pandas as pd

    by = list(by) if by is not None else group_columns(df) + ["b", "v"]
    rows = []
    for key, g in df.groupby(by, sort=True, dropna=False):
        key = key if isinstance(key, tuple) else (key,)
        ok = g[g["collision_class"].isin(CLASSES)] if "collision_class" in g else g.iloc[:0]
        n = len(ok)
        row = dict(zip(by, key))
        row["n"], row["n_unclassified"] = n, len(g) - n
        for c in CLASSES:
            k = int((ok["collision_class"] == c).sum()) if n else 0
            lo, hi = wilson_interval(k, n, z)
            row[f"n_{c}"], row[f"f_{c}"], row[f"f_{c}_lo"], row[f"f_{c}_hi"] = k, k / n if n else math.nan, lo, hi
        for name, col in (("largest_fraction", "collision_largest_fraction"),
                          ("largest_phi_c", "collision_largest_phi_c"), ("t_end", "t_end")):
            row[f"{name}_mean"], row[f"{name}_sem"] = _mean_sem(ok[col]) if col in ok else (math.nan, math.nan)
        rows.append(row)
    return pd.DataFrame(rows)


def _speed_axis(ax, speeds) -> None:
    from ..analysis.figures import log_ticks_at

    log_ticks_at(ax, speeds)
    ax.set_xlabel("relative speed v [m/s]")


def _panels(df) -> list[tuple[str, object]]:
    """(title, sub-table) per combination of the varying aggregate parameters."""
    cols = group_columns(df)
    if not cols:
        return [("", df)]
    out = []
    for key, g in df.groupby(cols, sort=True):
        key = key if isinstance(key, tuple) else (key,)
        out.append((", ".join(f"{c} = {v:g}" if isinstance(v, float) else f"{c} = {v}" for c, v in zip(cols, key)), g))
    return out


def outcome_map_figure(df):
    """Every run at (v, b), coloured by its class (repeats side by side), one panel per aggregate kind."""
    from ..analysis.figures import new_figure

    panels = _panels(df)
    fig, axes = new_figure(1, len(panels), width=3.6 * len(panels), height=3.2, squeeze=False)
    for ax, (title, g) in zip(axes[0], panels):
        for (b, v), cell in g.groupby(["b", "v"], sort=True):
            cls = list(cell["collision_class"])
            m = len(cls)
            for i, c in enumerate(cls):
                dx = (i - (m - 1) / 2) * 0.06
                if c in CLASSES:
                    ax.scatter(v * 10 ** dx, b, s=28, color=CLASS_COLORS[c], edgecolor="k", linewidth=0.4)
                else:
                    ax.scatter(v * 10 ** dx, b, s=28, color="0.5", marker="x", linewidth=0.8)
        _speed_axis(ax, g["v"])
        ax.set_yticks(sorted({float(b) for b in g["b"]}))
        ax.set_ylim(-0.1, 1.2)
        ax.set_title(title)
    axes[0][0].set_ylabel("impact parameter b / (r_0 + r_1)")
    for c in CLASSES:
        axes[0][0].scatter([], [], s=28, color=CLASS_COLORS[c], edgecolor="k", linewidth=0.4, label=c)
    axes[0][0].legend(loc="upper center", ncol=3, fontsize=7, handletextpad=0.2, columnspacing=0.8)
    return fig


def outcome_fraction_figure(df, z: float = 1.0):
    """The fraction of each class against v, one panel per (aggregate kind, b), with Wilson
    intervals (``z`` = 1: 68 %)."""
    from ..analysis.figures import new_figure

    panels = _panels(df)
    bs = sorted(df["b"].unique())
    fig, axes = new_figure(len(panels), len(bs), width=3.9 * len(bs), height=2.8 * len(panels), squeeze=False)
    for r, (title, g) in enumerate(panels):
        t = outcome_table(g, by=["b", "v"], z=z)
        for col, b in enumerate(bs):
            ax, tb = axes[r][col], t[t["b"] == b]
            for j, c in enumerate(CLASSES):
                x = tb["v"].to_numpy() * 10 ** ((j - 1) * 0.02)
                f = tb[f"f_{c}"].to_numpy()
                err = np.vstack([f - tb[f"f_{c}_lo"].to_numpy(), tb[f"f_{c}_hi"].to_numpy() - f])
                ax.errorbar(x, f, yerr=err, marker="o", color=CLASS_COLORS[c], capsize=2, label=c)
            _speed_axis(ax, g["v"])
            ax.set_ylim(-0.05, 1.05)
            ax.set_title(f"{title}{', ' if title else ''}b = {b:g}")
        axes[r][0].set_ylabel("fraction of runs (68 % interval)")
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def _per_b_figure(df, column: str, ylabel: str, reference: str | None = None):
    from ..analysis.figures import new_figure

    panels = _panels(df)
    fig, axes = new_figure(1, len(panels), width=3.6 * len(panels), height=3.0, squeeze=False)
    for ax, (title, g) in zip(axes[0], panels):
        for b, gb in g.groupby("b", sort=True):
            stats = [(v, *_mean_sem(cell[column])) for v, cell in gb.groupby("v", sort=True)]
            v, m, e = (np.array(s, dtype=float) for s in zip(*stats))
            line = ax.errorbar(v, m, yerr=np.nan_to_num(e), marker="o", capsize=2, label=f"b = {b:g}")
            ax.scatter(gb["v"], gb[column].astype(float), s=8, color=line[0].get_color(), alpha=0.5)
        if reference is not None and reference in g:
            ref = float(np.nanmean(g[reference].astype(float)))
            ax.axhline(ref, color="0.4", ls="--", lw=0.8, label="initial aggregate")
        _speed_axis(ax, g["v"])
        ax.set_title(title)
        ax.legend(fontsize=7)
    axes[0][0].set_ylabel(ylabel)
    fig.tight_layout()
    return fig


def largest_fraction_figure(df):
    """The largest fragment's share of all grains against v, per b (mean ± standard error, runs as dots)."""
    return _per_b_figure(df, "collision_largest_fraction", "largest fragment / total mass")


def final_phi_figure(df):
    """The filling factor phi_c of the largest fragment against v, per b; dashed: the initial aggregates'."""
    return _per_b_figure(df, "collision_largest_phi_c", "phi_c of the largest fragment", "collision_phi_initial_0")


def outcome_figures(df, out_dir: str | os.PathLike) -> list[str]:
    """Write ``outcomes.csv`` (:func:`outcome_table`) and the four figures into ``out_dir``;
    returns the figure paths."""
    from ..analysis.figures import save
    from ..io import atomic_output

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_output(out / "outcomes.csv", overwrite=True) as tmp:
        outcome_table(df).to_csv(tmp, index=False)
    figs = {"outcome_map": outcome_map_figure, "outcome_fractions": outcome_fraction_figure,
            "largest_fraction": largest_fraction_figure, "final_phi": final_phi_figure}
    return [save(f(df), out / f"{name}.png") for name, f in figs.items()]
