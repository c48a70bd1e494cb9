#!/usr/bin/env python3
"""Two versions of the engine, interleaved in one process: is a change faster?

    python3 benchmarks/ab_interleaved.py --base HEAD            # working tree against HEAD
    python3 benchmarks/ab_interleaved.py --base HEAD~3 --no-ledger --rounds 20
    python3 benchmarks/ab_interleaved.py --base HEAD --from-run /work/runs/whole7/phase_15us.h5

This machine's speed drifts by 30-50 % within minutes (other tenants), so two
invocations of ``granmech bench`` cannot resolve a change below ~5 %.  Here
the package at ``--base`` (a git revision, exported with ``git archive``) is
imported under another name next to the working tree's, both build the same
``granmech bench`` state, and they alternate: ``--rounds`` rounds of
``--steps`` steps, the order flipped every round.  Printed: the median and
quartiles of the per-round ratio new/base of the whole-run rate, the same for
the force loop and the kick pass alone (:func:`granmech.bench.kernel_times`),
the list builds in the timed steps (a change of the physics moves the
whole-run rate through them too), and whether the two trajectories are
bit-identical (positions, velocities, work per channel).
"""

from __future__ import annotations

import argparse
import importlib
import io
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def _export(rev: str, into: Path, name: str) -> None:
    """The granmech package at git revision ``rev`` as package ``name`` in ``into``."""
    tar = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "granmech"], check=True,
                         capture_output=True).stdout
    with tarfile.open(fileobj=io.BytesIO(tar)) as tf:
        tf.extractall(into, filter="data")
    (into / "granmech").rename(into / name)


def _restored(name: str, path: str, ledger: bool):
    """Package ``name``'s Simulation continuing the checkpoint of the run file at ``path``."""
    import json
    runs = importlib.import_module(name + ".io.runs")
    config = importlib.import_module(name + ".config")
    impact = importlib.import_module(name + ".impact")
    rec = runs.read_run(path, finished=True)
    cfg = config.ImpactConfig.from_dict(json.loads(rec.config_json))
    return impact.restore_simulation(rec.checkpoint, rec.material, cfg, float(rec.dt), ledger=ledger)


def _quart(r: np.ndarray) -> str:
    return f"median {np.median(r):.3f} (quartiles {np.percentile(r, 25):.3f}-{np.percentile(r, 75):.3f})"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--base", default="HEAD", help="git revision to compare against")
    ap.add_argument("--n", type=int, default=50_000, help="grains")
    ap.add_argument("--rounds", type=int, default=16)
    ap.add_argument("--steps", type=int, default=300, help="steps per round and version")
    ap.add_argument("--no-ledger", action="store_true", help="both without the energy ledger")
    ap.add_argument("--from-run", metavar="FILE.h5",
                    help="an impact run file: both continue its checkpoint (as peer_benchmark.py "
                         "--from-run) instead of building the bench state")
    a = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    with tempfile.TemporaryDirectory(prefix="granmech-ab-") as tmp:
        _export(a.base, Path(tmp), "granmech_base")
        sys.path.insert(0, tmp)
        sims, kt = {}, {}
        for name in ("granmech_base", "granmech"):
            bench = importlib.import_module(name + ".bench")
            try:                                           # the engine package, or the one module before it
                integ = importlib.import_module(name + ".engine")
            except ImportError:
                integ = importlib.import_module(name + ".integrator")
            if a.from_run:
                sim = _restored(name, a.from_run, not a.no_ledger)
            else:
                mat = importlib.import_module(name + ".material").Material()
                state, _ = bench.bench_state(mat, phi=0.267, n=a.n)
                sim = integ.Simulation(state, mat, ledger=not a.no_ledger)
            sim.run(200)                                   # compile and warm up
            sims[name], kt[name] = sim, bench.kernel_times
        run = {k: [] for k in sims}
        force = {k: [] for k in sims}
        kick = {k: [] for k in sims}
        builds = {k: 0 for k in sims}
        for r in range(a.rounds):
            for k in (list(sims) if r % 2 == 0 else list(sims)[::-1]):
                s = sims[k]
                times = kt[k](s, reps=10, groups=3)
                force[k].append(times["forces"])
                kick[k].append(times["kick"])
                b0 = s.nlist.stats.builds
                t0 = time.perf_counter()
                s.run(a.steps)
                run[k].append(s.state.n * a.steps / (time.perf_counter() - t0))
                builds[k] += s.nlist.stats.builds - b0
        rb, rn = np.array(run["granmech_base"]), np.array(run["granmech"])
        fb, fn = np.array(force["granmech_base"]), np.array(force["granmech"])
        sb, sn = sims["granmech_base"], sims["granmech"]
        print(f"{a.base} against the working tree, {sn.state.n} bodies, ledger "
              f"{'off' if a.no_ledger else 'on'}, {a.rounds} rounds of {a.steps} steps")
        print(f"whole run [grain-steps/s]: base median {np.median(rb):.3e}, new median {np.median(rn):.3e}")
        print(f"  ratio new/base per round: {_quart(rn / rb)}")
        print(f"force loop alone [ns per body]: base {np.median(fb) * 1e9 / sb.state.n:.1f}, "
              f"new {np.median(fn) * 1e9 / sn.state.n:.1f}")
        print(f"  ratio new/base per round: {_quart(fn / fb)} (< 1: new faster)")
        kb, kn = np.array(kick["granmech_base"]), np.array(kick["granmech"])
        print(f"kick pass alone [ns per body]: base {np.median(kb) * 1e9 / sb.state.n:.1f}, "
              f"new {np.median(kn) * 1e9 / sn.state.n:.1f}; ratio {_quart(kn / kb)}")
        print(f"list builds in the timed steps: base {builds['granmech_base']}, new {builds['granmech']}")
        same = (sb.state.x.shape == sn.state.x.shape and np.array_equal(sb.state.x, sn.state.x)
                and np.array_equal(sb.state.v, sn.state.v) and np.array_equal(sb.work, sn.work))
        print(f"bit-identical trajectories (x, v, work): {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
