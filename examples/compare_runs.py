#!/usr/bin/env python3
"""Several impact runs side by side: one markdown table of their main results.

    python3 examples/compare_runs.py RUN_A.h5 RUN_B.h5 [...]
    python3 examples/compare_runs.py A.analysis.json B.analysis.json   # from `granmech analyze --json`

Each argument is a run file (analysed here, as `granmech analyze` does) or the
JSON that `granmech analyze RUN.h5 --json` printed.  Rows: depth, stop, the
drag law, the adhesion and creep stages, crater, compaction, ejecta, the
dissipation split (% of the dissipated work) and the run's end and wall time.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from friction_summary import add_dissipation_shares     # examples/friction_summary.py, beside this file
import granmech as gm

#: (row label, analysis key or keys joined by " / ", scale to the label's unit; None: text)
KEYS = [
    ("D centre [R]", "penetration_depth_R", 1), ("D tip [R]", "penetration_depth_tip_R", 1),
    ("stop", "stop_criterion", None), ("t_stop [µs]", "t_stop", 1e6),
    ("α ± err", ("poncelet_alpha", "poncelet_alpha_err"), 1), ("m_p/f [R]", "m_over_f_R", 1),
    ("ballistic window end [µs], rule", ("window_t_end", "window_end_rule"), 1e6),
    ("adhesion onset v [m/s]", "adhesion_onset_v", 1), ("adhesion onset t [µs]", "adhesion_onset_t", 1e6),
    ("adhesion onset D [R]", "adhesion_onset_depth_R", 1),
    ("creep onset v [m/s]", "creep_onset_v", 1), ("creep onset t [µs]", "creep_onset_t", 1e6),
    ("creep onset D [R]", "creep_onset_depth_R", 1), ("creep depth gain [R]", "creep_depth_gain_R", 1),
    ("creep mean speed [m/s]", "creep_mean_speed", 1),
    ("creep e-folding before / after [µs]", ("creep_efold_before", "creep_efold_after"), 1e6),
    ("crater diameter [R]", "crater_diameter_R", 1), ("crater top layer [R]", "crater_diameter_top_layer_R", 1),
    ("crater depth [R]", "crater_depth_R", 1), ("crater aspect", "crater_aspect_ratio", 1),
    ("δφ_max", "compaction_max", 1), ("w_mod [R]", "compaction_width_R", 1),
    ("ejecta yield", "ejecta_yield", 1),
    ("Thompson U ± err [1e-16 J]", ("ejecta_thompson_U", "ejecta_thompson_U_err"), 1e16),
    ("mean speed / v0", "ejecta_mean_speed_over_v0", 1), ("in clusters", "ejecta_cluster_fraction", 1),
    ("largest cluster [grains]", "ejecta_largest_cluster", 1),
    ("normal [%]", "share_normal", 1), ("sliding [%]", "share_slide", 1), ("rolling [%]", "share_roll", 1),
    ("twisting [%]", "share_twist", 1), ("ledger residual", "energy_balance_residual", 1),
    ("end", "run_end_reason", None), ("t_end [µs]", "run_t_end", 1e6), ("wall [s]", "run_wall_s", 1),
]


def load(path: str) -> dict:
    p = Path(path)
    return add_dissipation_shares(json.loads(p.read_text()) if p.suffix == ".json" else gm.analyze(p).to_dict())


def fmt(v, scale) -> str:
    if v is None:
        return "–"
    if scale is None or isinstance(v, str):
        return str(v)
    return f"{v * scale:.3g}"


def table(names: list[str], runs: list[dict]) -> str:
    out = ["| | " + " | ".join(names) + " |", "|---|" + "---|" * len(runs)]
    for label, key, scale in KEYS:
        keys = key if isinstance(key, tuple) else (key,)
        cells = [" / ".join(fmt(d.get(k), scale) for k in keys) for d in runs]
        out.append(f"| {label} | " + " | ".join(cells) + " |")
    for n, d in zip(names, runs):
        why = d.get("reasons", {}).get("creep_onset_t")
        if why:
            out.append(f"\n{n}, creep: {why}")
    return "\n".join(out)


def main(argv: list[str]) -> int:
    if not argv:
        print(__doc__)
        return 2
    names = [Path(a).name.removesuffix(".analysis.json").removesuffix(".h5") for a in argv]
    print(table(names, [load(a) for a in argv]))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
