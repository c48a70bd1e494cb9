#!/usr/bin/env python3
"""Tables and figure of the friction-sensitivity sweep (examples/friction_sensitivity.toml).

    granmech sweep examples/friction_sensitivity.toml -o friction
    python3 examples/friction_summary.py friction --figure friction.png

Reads every finished run of the sweep directory (its ``analysis.json``) and
prints, per block and speed, the mean and sample standard deviation over the
repeats as markdown tables; with ``--figure`` the main quantities against the
crossover of the blocks named "v* ...".
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from pathlib import Path

import numpy as np


def add_dissipation_shares(row: dict) -> dict:
    """``share_<channel>``: each channel's part of the dissipated work [%] (NaN if none)."""
    w = [row.get(f"energy_{c}") or 0.0 for c in ("normal", "slide", "roll", "twist")]
    tot = sum(w)
    for c, x in zip(("normal", "slide", "roll", "twist"), w):
        row[f"share_{c}"] = 100.0 * x / tot if tot > 0 else math.nan
    return row


def load(sweep: Path) -> list[dict]:
    rows = []
    for a in sorted((sweep / "runs").glob("*/analysis.json")):
        d = json.loads(a.read_text())
        if "analysis" not in d:
            continue
        row = {**d["columns"], **d["analysis"], "task_cpu_s": d.get("task_cpu_s")}
        add_dissipation_shares(row)
        row["t_stop_us"] = (row.get("t_stop") or math.nan) * 1e6
        row["thompson_U_1e16"] = (row.get("ejecta_thompson_U") or math.nan) * 1e16
        rows.append(row)
    return rows


def stat(vals) -> str:
    v = np.array([x for x in vals if x is not None and np.isfinite(x)], float)
    if len(v) == 0:
        return "–"
    if len(v) == 1:
        return f"{v[0]:.3g}"
    return f"{v.mean():.3g} ± {v.std(ddof=1):.2g}"


TABLES = {
    "penetration and stop": [
        ("D centre [R]", "penetration_depth_R"), ("D tip [R]", "penetration_depth_tip_R"),
        ("α", "poncelet_alpha"), ("m_p/f [R]", "m_over_f_R"),
        ("v at adhesion onset [m/s]", "adhesion_onset_v"), ("t_stop [µs]", "t_stop_us"),
    ],
    "crater, compaction, ejecta": [
        ("crater diameter [R]", "crater_diameter_R"), ("crater depth [R]", "crater_depth_R"),
        ("δφ_max", "compaction_max"), ("yield", "ejecta_yield"),
        ("Thompson U [1e-16 J]", "thompson_U_1e16"), ("mean speed / v0", "ejecta_mean_speed_over_v0"),
        ("in clusters", "ejecta_cluster_fraction"),
    ],
    "dissipation split [% of the dissipated work]": [
        ("normal", "share_normal"), ("sliding", "share_slide"), ("rolling", "share_roll"),
        ("twisting", "share_twist"), ("residual", "energy_balance_residual"),
    ],
}


def tables(rows: list[dict], order: list[str]) -> str:
    out = []
    for title, cols in TABLES.items():
        out.append(f"\n**{title}**\n")
        out.append("| v [m/s] | setting | n | " + " | ".join(c[0] for c in cols) + " |")
        out.append("|---|---|---|" + "---|" * len(cols))
        for v in sorted({r["v"] for r in rows}):
            for b in order:
                sel = [r for r in rows if r["v"] == v and r["block"] == b]
                if not sel:
                    continue
                stops = {r.get("stop_criterion") for r in sel}
                name = b if stops <= {"plateau"} else f"{b} (stops: {', '.join(sorted(map(str, stops)))})"
                out.append(f"| {v:g} | {name} | {len(sel)} | "
                           + " | ".join(stat([r.get(c[1]) for r in sel]) for c in cols) + " |")
    return "\n".join(out)


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scaled = [r for r in rows if r["block"].startswith("v* ")]
    panels = [("penetration_depth_R", "D centre [R]"), ("ejecta_yield", "ejecta yield"),
              ("crater_diameter_R", "crater diameter [R]"), ("share_slide", "sliding share [%]"),
              ("t_stop_us", "t_stop [µs]"), ("share_twist", "twisting share [%]")]
    fig, axes = plt.subplots(2, 3, figsize=(12, 6.5), constrained_layout=True)
    for ax, (col, label) in zip(axes.flat, panels):
        for v, mk in ((10.0, "o"), (30.0, "s")):
            sel = [r for r in scaled if r["v"] == v]
            stars = sorted({float(r["block"].split()[1]) for r in sel})
            m, s = [], []
            for vs in stars:
                x = np.array([r.get(col) for r in sel if float(r["block"].split()[1]) == vs
                              and r.get(col) is not None], float)
                m.append(x.mean() if len(x) else np.nan)
                s.append(x.std(ddof=1) if len(x) > 1 else 0.0)
            ax.errorbar(stars, m, yerr=s, marker=mk, capsize=3, label=f"{v:g} m/s")
        ax.set_xscale("log")
        ax.axvline(6.58, color="0.7", ls="--", lw=1)
        ax.set_xlabel("sliding crossover v* [m/s] (rotation scaled alike)")
        ax.set_ylabel(label)
    axes.flat[0].legend()
    fig.suptitle("Impact results against the width of the friction laws' viscous branch "
                 "(40 R box, φ = 0.267; mean ± sd of 3 impacts; dashed: default)")
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweep", type=Path, help="the sweep's output directory")
    ap.add_argument("--figure", type=Path, help="write the figure here (PNG)")
    ap.add_argument("--order", type=Path, help="a sweep TOML file whose blocks give the row order "
                    "(default: the sweep directory's last spec)")
    a = ap.parse_args(argv)
    if a.order is not None:
        order = [b["name"] for b in tomllib.loads(a.order.read_text())["grid"]]
    else:
        spec = json.loads((a.sweep / "spec.json").read_text())
        order = [b["name"] for b in spec["spec"]["grid"]]
    rows = load(a.sweep)
    print(f"{len(rows)} runs; CPU time {sum(r['task_cpu_s'] or 0 for r in rows):.0f} s")
    print(tables(rows, order))
    if a.figure:
        figure(rows, a.figure)
    return 0


if __name__ == "__main__":
    sys.exit(main())
