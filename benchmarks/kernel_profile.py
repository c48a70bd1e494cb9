#!/usr/bin/env python3
"""Per-kernel timings of the engine on the benchmark workload (for optimising).

    python3 benchmarks/kernel_profile.py --n 50000 --repeat 7
    python3 benchmarks/kernel_profile.py --n 50000 --steps 2000 --list-parts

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
    ap.add_argument("--list-parts", action="store_true",
                    help="instead: time each part of the list rebuilds inside one run of --steps steps")
    a = ap.parse_args(argv)

    import numba
    from granmech.bench import bench_state, kernel_times
    from granmech.engine import Simulation
    from granmech.material import Material

    if a.threads:
        numba.set_num_threads(a.threads)
    mat = Material()
    state, _ = bench_state(mat, phi=a.phi, n=a.n)
    sim = Simulation(state, mat)
    sim.run(a.warmup)
    if a.list_parts:
        return _list_parts(sim, a.steps)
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


def _list_parts(sim, steps: int) -> int:
    """Wall time of each piece of the list rebuilds within one run, as a share of it.

    The pieces are Python-level calls, wrapped with a clock for this run only
    (a compiled function called from compiled code would not be seen; these
    are all called from Python)."""
    import granmech.engine.neighbors as gn

    spent: dict[str, float] = {}

    def clocked(owner, name, label):
        fn = getattr(owner, name)

        def timed(*args, **kw):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kw)
            finally:
                spent[label] = spent.get(label, 0.0) + time.perf_counter() - t0
        setattr(owner, name, timed)

    nl = sim.nlist
    for name in ("_bin_cells", "_verlet_rows", "_flatten_pairs", "_large_candidates", "_morton_keys"):
        clocked(gn, name, name)
    for name in ("_grid", "_build_large", "build", "spatial_order"):
        clocked(nl, name, f"NeighborList.{name}")
    for name in ("_permute", "rebuild", "_rebuild_large"):
        clocked(sim, name, f"Simulation.{name}")
    b0 = nl.stats.builds
    t0 = time.perf_counter()
    sim.run(steps)
    wall = time.perf_counter() - t0
    n = sim.state.n
    print(f"{n} bodies, {steps} steps, {nl.stats.builds - b0} list builds: "
          f"{n * steps / wall:.3e} grain-steps/s, {wall:.2f} s")
    for label, sec in sorted(spent.items(), key=lambda kv: -kv[1]):
        print(f"  {label:<28} {1e3 * sec:9.1f} ms  {100 * sec / wall:5.1f} % of the run")
    return 0


if __name__ == "__main__":
    sys.exit(main())
