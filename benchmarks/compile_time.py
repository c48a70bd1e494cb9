#!/usr/bin/env python3
"""Cold and cached start-up of the engine: what the first run of an installation pays.

    python3 benchmarks/compile_time.py            # 2,000 grains, 50 steps, ledger on
    python3 benchmarks/compile_time.py --events   # and the compile time per kernel

Runs, in a fresh interpreter with an empty numba cache (``NUMBA_CACHE_DIR``
set to a new temporary directory): import granmech, build the ``granmech
bench`` state, 50 steps (every stepping kernel and the list build compiled).
Then the same again with the cache just written.  The difference is the
compile time.  With ``--events`` the cold run also prints the seconds spent
compiling each kernel (numba's "numba:compile" events; a kernel's time
includes the kernels it calls that were compiled for it) and any kernel
compiled for more than one type signature.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

CHILD = r"""
import collections, json, sys, time
t0 = time.perf_counter()
events = collections.defaultdict(float)
if {events}:
    from numba.core import event

    class _Timer(event.Listener):
        def __init__(self):
            self.t = {{}}
        def on_start(self, e):
            self.t[id(e.data["dispatcher"])] = time.perf_counter()
        def on_end(self, e):
            d = e.data["dispatcher"]
            name = d.py_func.__module__ + "." + d.py_func.__qualname__
            events[name] += time.perf_counter() - self.t.pop(id(d), time.perf_counter())

    event.register("numba:compile", _Timer())
from granmech.bench import bench_state
from granmech.engine import Simulation
from granmech.material import Material
state, _ = bench_state(Material(), phi=0.267, n={n})
sim = Simulation(state, Material(), ledger={ledger})
sim.run({steps})
multi = {{}}
if {events}:
    import granmech.engine.energy as E, granmech.engine.forces as F, granmech.engine.kick as K
    import granmech.engine.neighbors as N
    from numba.core.registry import CPUDispatcher
    for mod in (E, F, K, N):
        for k, v in vars(mod).items():
            if isinstance(v, CPUDispatcher) and len(v.overloads) > 1:
                multi[mod.__name__ + "." + k] = len(v.overloads)
print(json.dumps({{"wall_s": time.perf_counter() - t0, "events": dict(events), "overloads": multi}}))
"""


def _child(cache_dir: str, a, events: bool) -> dict:
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir}
    code = CHILD.format(n=a.n, steps=a.steps, ledger=not a.no_ledger, events=events)
    t0 = time.perf_counter()
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"the timed interpreter failed (exit {out.returncode}):\n{out.stderr}")
    d = json.loads(out.stdout.strip().splitlines()[-1])
    d["process_s"] = time.perf_counter() - t0
    return d


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--n", type=int, default=2000, help="grains")
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--no-ledger", action="store_true", help="the engine without the energy ledger")
    ap.add_argument("--events", action="store_true", help="compile seconds per kernel (cold run)")
    ap.add_argument("--json", help="write the results to this file")
    a = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="granmech-numba-cache-") as cache:
        cold = _child(cache, a, a.events)
        warm = _child(cache, a, False)
    print(f"cold (empty numba cache): {cold['process_s']:.1f} s")
    print(f"cached:                   {warm['process_s']:.1f} s")
    print(f"compile time:             {cold['process_s'] - warm['process_s']:.1f} s")
    if a.events:
        print("compiling, per kernel [s] (includes the kernels compiled for it):")
        for k, t in sorted(cold["events"].items(), key=lambda kv: -kv[1])[:15]:
            print(f"  {t:7.2f}  {k}")
        for k, m in cold["overloads"].items():
            print(f"  compiled for {m} type signatures: {k}")
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"cold_s": cold["process_s"], "cached_s": warm["process_s"],
                       "events": cold["events"], "overloads": cold["overloads"],
                       "n": a.n, "steps": a.steps, "ledger": not a.no_ledger}, f, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
