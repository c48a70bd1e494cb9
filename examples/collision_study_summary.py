#!/usr/bin/env python3
"""Tables of a collision sweep (docs/collisions.md, "A small study"): per recipe, b and v the
classes of the repeats, the largest fragment's share, its filling factor and the end times.

    python3 examples/collision_study_summary.py SWEEP_DIR        # reads SWEEP_DIR/results.parquet
"""
import sys
from pathlib import Path

import pandas as pd

from granmech.study import outcome_table

df = pd.read_parquet(Path(sys.argv[1]) / "results.parquet")
t = outcome_table(df, by=["phi", "b", "v"])
short = {"fusion": "fus", "sliding": "sl", "fragmentation": "frag"}
print("| phi | b | v [m/s] | runs | classes | largest / total | phi_c of largest | t_end [us] | end |")
print("|---|---|---|---|---|---|---|---|---|")
for _, r in t.iterrows():
    runs = df[(df.phi == r.phi) & (df.b == r.b) & (df.v == r.v)]
    classes = " ".join(short.get(c, str(c)) for c in runs.sort_values("seed")["collision_class"])
    ends = ", ".join(f"{e}" for e in sorted(set(runs["end_reason"])))
    print(f"| {r.phi:g} | {r.b:g} | {r.v:g} | {r.n} | {classes} | {r.largest_fraction_mean:.3f} ± "
          f"{r.largest_fraction_sem:.3f} | {r.largest_phi_c_mean:.3f} ± {r.largest_phi_c_sem:.3f} | "
          f"{1e6 * r.t_end_mean:.1f} | {ends} |")
init = df.groupby("phi")[["collision_phi_initial_0", "collision_phi_initial_1", "collision_n_grains_0"]].first()
print()
print(init.to_string())
