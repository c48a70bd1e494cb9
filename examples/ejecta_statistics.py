#!/usr/bin/env python3
"""The ejecta statistics of several runs by every choice of docs/analysis.md §4b, one row per run.

    python3 examples/ejecta_statistics.py RUN.h5 [RUN.h5 ...]

Columns: the time of the analysed (last) frame after the stop, the yield counted as grains
and as bodies (clusters of touching ejecta), the Thompson U [1e-16 J] by maximum
likelihood, by least squares on logarithmic and on linear bins, over bodies, with the
rotational energy included, the rotational share, the KS p-value against the
maximum-likelihood law and the fraction of ejecta in clusters.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import granmech as gm

COLUMNS = [("yield: grains / bodies", ("ejecta_yield", "ejecta_body_yield")), ("U MLE", "ejecta_thompson_U"),
           ("U LSQ log bins", "ejecta_thompson_U_lsq"), ("U LSQ linear bins", "ejecta_thompson_U_lsq_linear"),
           ("U bodies", "ejecta_thompson_U_bodies"), ("U total (rot. incl.)", "ejecta_thompson_U_total"),
           ("rotational share", "ejecta_rotational_share"), ("KS p (Thompson)", "ejecta_thompson_ks_p"),
           ("in clusters", "ejecta_cluster_fraction")]


def cell(a: gm.Analysis, key) -> str:
    if isinstance(key, tuple):
        return " / ".join(cell(a, k) for k in key)
    x = a.get(key)
    if x is None:
        return "–"
    if key.startswith("ejecta_thompson_U"):
        return f"{x * 1e16:.2f}"
    return f"{x:.3g}" if isinstance(x, float) else str(x)


def row(path: str, label: str | None = None) -> str:
    a = gm.analyze(path)
    t, stop = a.get("ejecta_frame_time"), a.get("t_stop")
    when = f"{(t - stop) * 1e6:.1f} µs" if t is not None and stop is not None else "(not stopped)"
    return f"| {label or Path(path).name} | {when} | " + " | ".join(cell(a, k) for _, k in COLUMNS) + " |"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("runs", nargs="+", help="impact run files")
    a = ap.parse_args(argv)
    print("| run | frame at t_stop + | " + " | ".join(name for name, _ in COLUMNS) + " |")
    print("|---|---|" + "---|" * len(COLUMNS))
    for p in a.runs:
        print(row(p))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
