"""Throughput benchmark: grain-steps per second of the full contact model.

The workload is the paper's: a porous target built by :mod:`granmech.target`
(filling factor ``phi``, side chosen from ``n`` or given) with the radius-3R
projectile placed just above its surface, moving down at ``v`` (30 m/s).
The run is timed after a warm-up (JIT compilation and the first list build are
excluded).  The time split is measured by timing the force kernel and the list
build separately on the same state; "integration" is the remainder.
"""

from __future__ import annotations

import math
import os
import resource
import time

import numba
import numpy as np

from .material import Material
from .engine import Simulation


def side_for_n(material: Material, n: int, phi: float) -> float:
    """Side [R] of the cubic target that holds about n grains at filling factor phi."""
    return (n * material.grain_volume / phi) ** (1.0 / 3.0) / material.radius


def bench_state(material: Material, phi: float = 0.267, side_R: float | None = None,
                n: int | None = None, v: float = 30.0, seed: int = 1, progress=None):
    """The benchmark workload: (state with projectile, target build seconds)."""
    from .target import build_target
    from .impact import add_projectile

    if side_R is None:
        side_R = side_for_n(material, 50_000 if n is None else int(n), phi)
    t0 = time.perf_counter()
    target = build_target(material, phi, side_R=side_R, seed=seed, progress=progress)
    t_build = time.perf_counter() - t0
    state = add_projectile(target.to_state(), material, v=v)
    return state, t_build


def kernel_times(sim: Simulation, reps: int = 20, groups: int = 5) -> dict:
    """Median seconds per call of the three per-step kernels on the current state:
    ``forces`` (the force loop, without the second half kick its ranges make
    in a run), ``kick`` (that kick-kick-drift over all bodies as a pass of its
    own, run with dt = 0 so that nothing moves) and ``list_build`` (one
    Verlet-list build).
    The forces, the ledger and the lists are restored afterwards (the lists
    rebuilt from their reference positions, as on a resume), so the run goes on
    as if it had not been timed."""
    from .engine.bundles import SecondKick
    from .engine.forces import compute_forces
    from .engine.kick import kick

    s, nl, ws = sim.state, sim.nlist, sim.workspace
    kept = (sim.A, sim.D, sim.S, ws.work, ws.acc, ws.dmax, ws.bad)
    saved = [a.copy() for a in kept]
    x_ref = nl.x_ref.copy()
    half_skin = nl.half_skin.copy()
    x_large = None if nl.x_large_build is None else nl.x_large_build.copy()
    builds, large_builds = nl.stats.builds, nl.stats.large_builds

    def med(fn, k):
        fn()
        out = []
        for _ in range(groups):
            t0 = time.perf_counter()
            for _ in range(k):
                fn()
            out.append((time.perf_counter() - t0) / k)
        return float(np.median(out))

    bodies, step, large = sim.bundles()
    lists = nl.kernel_lists()
    apart = SecondKick(False, False, nl.x_ref, nl.lim2)
    t_force = med(lambda: compute_forces(bodies, step, sim.params, lists, large, ws, False, apart), reps)
    still = step._replace(dt=0.0, gz=0.0)
    t_kick = med(lambda: kick(bodies, still, SecondKick(True, True, nl.x_ref, nl.lim2), ws), reps)
    t_build = med(lambda: nl.build(s.x, s.radius, half_skin), max(1, reps // 10))
    for a, v in zip(kept, saved):
        a[...] = v
    nl.replay(x_ref, x_large, s.radius, builds, large_builds, half_skin)
    return {"forces": t_force, "kick": t_kick, "list_build": t_build}


def run_bench(material: Material | None = None, phi: float = 0.267, side_R: float | None = None,
              n: int | None = None, steps: int = 2000, warmup: int = 50, threads: int | None = None,
              dt: float | None = None, v: float = 30.0, seed: int = 1, ledger: bool = True) -> dict:
    """Time ``steps`` steps of the impact workload; return throughput and time split.

    ``ledger=False`` runs without the energy ledger (see :class:`Simulation`)."""
    material = material or Material()
    if threads is not None:
        if not (1 <= threads <= numba.config.NUMBA_NUM_THREADS):
            raise ValueError(f"threads must lie in [1, {numba.config.NUMBA_NUM_THREADS}], got {threads}")
        numba.set_num_threads(threads)
    state, t_build = bench_state(material, phi, side_R, n, v, seed)
    sim = Simulation(state, material, dt=dt, ledger=ledger)
    sim.run(warmup)
    b0, l0 = sim.nlist.stats.builds, sim.nlist.stats.large_builds
    sec0 = dict(sim.seconds)
    t0 = time.perf_counter()
    sim.run(steps)
    wall = time.perf_counter() - t0
    builds = sim.nlist.stats.builds - b0
    large_builds = sim.nlist.stats.large_builds - l0
    t_step = sim.seconds["stepping"] - sec0["stepping"]
    t_lists = sim.seconds["lists"] - sec0["lists"]

    times = kernel_times(sim, reps=max(5, min(50, steps // 40)))
    # the list builds and the compiled stepping are timed in the run itself; the
    # stepping is split between force loop and kick pass as their times alone
    f_force = times["forces"] / (times["forces"] + times["kick"])
    shares = {"forces": f_force * t_step / wall,
              "neighbours": t_lists / wall,
              "integration": (1.0 - f_force) * t_step / wall}
    shares["other"] = max(0.0, 1.0 - sum(shares.values()))
    # how well the kernels timed alone account for the stepping time (1: fully)
    covered = (times["forces"] + times["kick"]) * steps / t_step if t_step > 0 else math.nan
    s, nl = sim.state, sim.nlist
    n_bodies = state.n
    arrays = [getattr(s, f) for f in ("x", "v", "omega", "radius", "mass", "inertia", "ids", "types", "image")]
    arrays += [sim.A, sim.inv_m, sim.inv_I, nl.index, nl.count, nl.x_ref, nl.small,
               nl.half_skin, nl.lim2]
    arrays += list(nl.kernel_lists())
    bytes_total = sum(a.nbytes for a in arrays) + (nl.x_large_build.nbytes if nl.x_large_build is not None else 0)
    return {
        "n_grains": int(np.sum(state.types == 1)),
        "n_bodies": n_bodies,
        "phi": phi,
        "side_R": side_R if side_R is not None else side_for_n(material, 50_000 if n is None else n, phi),
        "steps": steps,
        "dt": sim.dt,
        "threads": numba.get_num_threads(),
        "ledger": bool(ledger),
        "wall_s": wall,
        "grain_steps_per_s": n_bodies * steps / wall,
        # shares of the timed wall time: list builds and compiled stepping as
        # measured in the run, the stepping split between forces and integration
        # (kick pass) as the two kernels timed alone on the final state (medians);
        # "other" = Python between compiled calls.  split_coverage = kernels
        # alone x steps / stepping time: > 1 where they ran slower alone
        "time_split": shares,
        "split_coverage": covered,
        "stepping_s": t_step,
        "lists_s": t_lists,
        "kernel_seconds": times,
        "list_builds": builds,
        "large_list_builds": large_builds,
        "steps_per_build": steps / builds if builds else math.inf,
        "verlet_pairs_per_body": nl.stats.pairs / n_bodies,
        "cross_chunk_pair_fraction": nl.stats.cross / max(nl.stats.pairs, 1),
        "target_build_s": t_build,
        "bytes_per_body": bytes_total / n_bodies,
        # peak resident set of the whole process (Python, numba, the target builder included)
        "peak_rss_bytes_per_body": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / n_bodies,
        "cpu_count": os.cpu_count(),
    }
