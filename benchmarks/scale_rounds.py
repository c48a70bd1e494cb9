#!/usr/bin/env python3
"""Throughput per body at several sizes, in interleaved rounds: does a large target run as fast
per body as a small one?

    python3 benchmarks/scale_rounds.py                                   # 50k and 1M grains, 6 x 300 steps
    python3 benchmarks/scale_rounds.py --n 50000 200000 1000000 --rounds 8 --json scale.json

Every size is the ``granmech bench`` workload (``granmech.bench.bench_state``: the
phi = 0.267 target with the radius-3R projectile at 30 m/s, side from the grain count), run with
the energy ledger on, all in one process.  After a warm-up the sizes take turns, ``--rounds``
rounds of ``--steps`` steps each, the order reversed every round, so that the machine's drift
over minutes falls on every size alike (separate ``granmech bench`` invocations a few minutes
apart differ by 10-20 % on this machine).  Printed per size: the median grain-steps/s with its
quartiles, and the median and quartiles of the per-round ratio to the first size; then the
force loop, the kick pass and a list build timed alone (``granmech.bench.kernel_times``) [ns
per body] at the end.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)
import peer_benchmark  # noqa: E402  (median_iqr, write_json)
import whole_run  # noqa: E402  (provenance, busy_check, set_threads)

from granmech.bench import bench_state, kernel_times  # noqa: E402
from granmech.engine import Simulation  # noqa: E402
from granmech.material import Material  # noqa: E402


def simulations(sizes: list[int], phi: float, warmup: int) -> dict:
    """One warmed-up Simulation (ledger on) of the bench workload per grain count."""
    out = {}
    for n in sizes:
        t0 = time.perf_counter()
        state, _ = bench_state(Material(), phi, n=n)
        sim = Simulation(state, Material())
        sim.run(warmup)
        print(f"{n:>9,d} grains: {state.n:,d} bodies, built and warmed up in {time.perf_counter() - t0:.0f} s",
              flush=True)
        out[n] = sim
    return out


def rounds(sims: dict, steps: int, count: int, busy_s: float, max_busy: float) -> tuple[dict, list]:
    """grain-steps/s per size and round (sizes in turn, order reversed every round), and the
    per-round busy checks."""
    rate = {n: [] for n in sims}
    busy = []
    order = list(sims)
    for r in range(count):
        busy.append(whole_run.busy_check(busy_s, max_busy))
        for n in (order if r % 2 == 0 else order[::-1]):
            sim = sims[n]
            t0 = time.perf_counter()
            sim.run(steps)
            rate[n].append(sim.state.n * steps / (time.perf_counter() - t0))
    return rate, busy


def report(sims: dict, rate: dict) -> dict:
    """Per size: median and quartiles of the rate and of its per-round ratio to the first size,
    and the kernels alone [ns per body]."""
    first = np.asarray(rate[next(iter(rate))])
    out = {}
    for n, sim in sims.items():
        r = np.asarray(rate[n])
        k = kernel_times(sim)
        out[str(n)] = {"bodies": sim.state.n, "grain_steps_per_s": peer_benchmark.median_iqr(r),
                       "ratio_to_first": peer_benchmark.median_iqr(r / first), "rounds": r.tolist(),
                       "kernel_ns_per_body": {key: v * 1e9 / sim.state.n for key, v in k.items()},
                       "verlet_pairs_per_body": sim.nlist.stats.pairs / sim.state.n}
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, nargs="+", default=[50_000, 1_000_000], help="grain counts (first: the reference)")
    ap.add_argument("--phi", type=float, default=0.267)
    ap.add_argument("--steps", type=int, default=300, help="steps per round and size")
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--warmup", type=int, default=100)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-busy", type=float, default=0.15)
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    whole_run.set_threads(a.threads)
    sims = simulations(a.n, a.phi, a.warmup)
    rate, busy = rounds(sims, a.steps, a.rounds, 2.0, a.max_busy)
    prov = whole_run.provenance(argv)
    prov["command"] = " ".join(["python3", "benchmarks/scale_rounds.py", *argv])
    out = {**prov, "phi": a.phi, "steps": a.steps, "rounds": a.rounds, "busy": busy,
           "machine_busy_rounds": sum(b["machine_busy"] for b in busy), "sizes": report(sims, rate)}
    print(f"{'grains':>9} {'bodies':>9}  grain-steps/s (quartiles)        ratio to {a.n[0]:,d} (quartiles)"
          f"   force loop, kick, list build alone [ns/body]")
    for n, s in out["sizes"].items():
        g, q, k = s["grain_steps_per_s"], s["ratio_to_first"], s["kernel_ns_per_body"]
        print(f"{int(n):>9,d} {s['bodies']:>9,d}  {g['median']:.3e} ({g['q1']:.3e}-{g['q3']:.3e})  "
              f"{q['median']:.3f} ({q['q1']:.3f}-{q['q3']:.3f})   "
              f"{k['forces']:.0f}, {k['kick']:.0f}, {k['list_build']:.0f}")
    print(f"rounds flagged busy before they ran: {out['machine_busy_rounds']} of {a.rounds}")
    if a.json:
        peer_benchmark.write_json(a.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
