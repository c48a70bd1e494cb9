#!/usr/bin/env python3
"""Per-kernel timings of the engine on the benchmark workload (for optimising).

    python3 benchmarks/kernel_profile.py --n 50000 --repeat 7

Builds the ``granmech bench`` workload (φ = 0.267 target, projectile at
30 m/s), runs a warm-up, then ``--repeat`` times: a timed stretch of
``--steps`` steps and each kernel timed alone (:func:`granmech.bench.kernel_times`:
force loop, kick pass, one list build).  Prints min and median of each, per
body: on a machine whose speed drifts, compare changes by the medians of
repeated runs (or interleave two versions in one process), never by one run.
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import numpy as np


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=50_000, help="grains")
    ap.add_argument("--phi", type=float, default=0.267)
    ap.add_argument("--steps", type=int, default=400, help="steps per timed stretch")
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--warmup", type=int, default=300)
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--json")
    a = ap.parse_args(argv)

    import numba
    from granmech.bench import bench_state, kernel_times
    from granmech.integrator import Simulation
    from granmech.material import Material

    if a.threads:
        numba.set_num_threads(a.threads)
    mat = Material()
    state, _ = bench_state(mat, phi=a.phi, n=a.n)
    sim = Simulation(state, mat)
    sim.run(a.warmup)
    rows = {"grain_steps_per_s": [], "forces": [], "kick": [], "list_build": []}
    for _ in range(a.repeat):
        t0 = time.perf_counter()
        sim.run(a.steps)
        rows["grain_steps_per_s"].append(state.n * a.steps / (time.perf_counter() - t0))
        for k, v in kernel_times(sim, reps=10, groups=3).items():
            rows[k].append(v * 1e9 / state.n)
    out = {"bodies": state.n, "threads": numba.get_num_threads(), "steps": a.steps,
           "repeat": a.repeat, "rows": rows}
    print(f"{state.n} bodies, {out['threads']} threads, {a.repeat} x {a.steps} steps")
    gs = np.array(rows["grain_steps_per_s"])
    print(f"  run            grain-steps/s  max {gs.max():.3e}  median {np.median(gs):.3e}")
    for k, label in (("forces", "force loop"), ("kick", "kick pass"), ("list_build", "one list build")):
        x = np.array(rows[k])
        print(f"  {label:<14} ns per body     min {x.min():9.1f}  median {np.median(x):9.1f}")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump(out, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
