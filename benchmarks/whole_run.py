#!/usr/bin/env python3
"""Whole-run benchmark of a real impact: throughput and time split per window of simulated time.

    python3 benchmarks/whole_run.py                                  # paper target (phi 0.267, 93 R, 51,272
                                                                     # bodies), 30 m/s, to its end rule, 2 threads
    python3 benchmarks/whole_run.py --t-max 20 --save-at 0.2,5,15 --json whole.json
    python3 benchmarks/whole_run.py short                            # restart each phase file, 5 x 2000 steps
    python3 benchmarks/whole_run.py short --phases DIR_OR_FILES... --ledger both --json short.json
    python3 benchmarks/whole_run.py --side 16 --t-max 0.3 --window 0.05 --save-at 0.1   # a small try

Mode ``run`` (the default) builds the paper target (``granmech.target.build_target``:
``--phi``, side ``--side`` R, height ``--height`` R (default the side), seed ``--seed`` = 1,
the seed of ``granmech.bench.bench_state``, so that the first state is the peer benchmark's),
shoots the radius-3R projectile into it at ``--v`` m/s through ``setup_impact`` /
``ImpactRun.run`` (ImpactConfig defaults otherwise: energy ledger, frames every 5 µs,
checkpoints at their cadence, the end rule or ``--t-max`` µs) on ``--threads`` threads, and
reports per window of ``--window`` µs of simulated time: grain-steps/s (bodies x steps / wall
seconds of the window), listed pairs per body (at the window's end and the mean of the samples
after every chunk), steps per list build, and the split of the window's wall time into

    forces          the force loop      } the compiled stepping (Simulation.seconds["stepping"])
    kick_ledger     the kick pass       } split as the two kernels timed alone at the window's end
                    (with the ledger's work booking)   (granmech.bench.kernel_times, as run_bench)
    lists           the list builds (Simulation.seconds["lists"])
    io              frame copies and run-file writes (checkpoints, the final write)
    ledger_samples  the energy ledger's samples (check_energy, every ledger_every steps)
    python          the rest (samples, stop checks, Python between compiled calls)

The I/O is timed by wrapping the run's ``write``, ``_frame`` and ``_sample_ledger`` on the
instance (the library is not changed).  Then the whole run: bodies x steps / total wall, with
and without ``io``; the end reason, t_end, steps and the ledger's closure |total - first total| /
initial projectile energy.  The kernel timings restore the state (the run goes on bit for bit)
and, like the ``--save-at`` copies, are kept out of the windows' wall time.

The machine's speed drifts over a 20-minute run, by more than the phases differ, so every
window is also set against the early phase at the same moment: the phase file of the first
``--save-at`` time is restored once, and after every window (outside it) ``--reference-steps``
more of its steps are timed (``reference`` in each window; the probe moves on by that many steps
each time, so it stays in the early phase).  ``against_reference`` is the wall time the early
phase would have needed for the run's grain-steps, window by window at the rate just measured,
over the run's wall time: the whole run against the early phase with the drift taken out.

``--save-at T1,T2,...`` [µs]: at the first sample at or after each time the run file is written
with its checkpoint (an extra write, not timed) and copied to ``<outdir>/phase_<T>us.h5``: the
same states at the same times for ``short`` mode and for the LAMMPS peer benchmark (the JSON's
``phases`` lists the paths).  ``<outdir>/run.h5`` is the run file itself.

Mode ``short`` restores each phase file's checkpoint (read only: the file is not modified) and
times ``--steps`` steps of plain ``Simulation.run`` (no I/O) in ``--rounds`` rounds, each from
the same checkpoint, ledger on (``--ledger both``: also off, ``Simulation.restore(...,
ledger=False)``, alternating with on): median grain-steps/s with its quartiles, listed pairs per
body, steps per list build and the time split as above.

Every result records the git revision (HEAD, dirty flag and status), numba version, threads,
cpu count, date and command line, and per round (the run: before and after it; short mode:
before each timed stretch) the machine's busy fraction measured as ``peer_benchmark.py`` does
(``busy_fraction``, flagged above ``--max-busy``); every window and stretch also records the
share of the cores used by other processes meanwhile (``others_busy``).
"""

from __future__ import annotations

import argparse
import datetime
import math
import os
import shlex
import shutil
import sys
import time
from pathlib import Path

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
# this checkout's granmech, not an installed copy (as ab_interleaved.py); provenance() records which ran
sys.path.insert(0, os.path.dirname(HERE))
sys.path.insert(0, HERE)
import peer_benchmark  # noqa: E402  (busy_fraction, code_under_test)

from granmech.bench import kernel_times  # noqa: E402
from granmech.config import ImpactConfig  # noqa: E402
from granmech.engine import Simulation  # noqa: E402
from granmech.impact import ImpactRun, setup_impact  # noqa: E402
from granmech.io import read_run  # noqa: E402
from granmech.material import Material  # noqa: E402
from granmech.runloop import RunLoop  # noqa: E402

US = 1e-6
DEFAULT_OUTDIR = os.path.join(HERE, "_whole_run")
#: the run's I/O, timed on the instance: accumulator key -> method of the run
IO_METHODS = {"writes_s": "write", "frames_s": "_frame", "ledger_samples_s": "_sample_ledger"}
NO_IO = dict.fromkeys(IO_METHODS, 0.0)
#: the parts of a stretch's wall time (shares sum to 1)
PARTS = ("forces", "kick_ledger", "lists", "io", "ledger_samples", "python")
#: untimed steps of the reference state once restored (its first list build)
REFERENCE_WARMUP = 20


# ------------------------------------------------------------------ provenance
def provenance(argv: list[str]) -> dict:
    """Which code ran where (``peer_benchmark.code_under_test``: granmech's path, its checkout's
    revision and dirty flag, numba and numpy versions), threads, cores, date and the command line."""
    import numba

    return {**peer_benchmark.code_under_test(), "threads": numba.get_num_threads(), "cpu_count": os.cpu_count(),
            "date": datetime.datetime.now().astimezone().isoformat(timespec="seconds"),
            "command": shlex.join(["python3", "benchmarks/whole_run.py", *argv])}


def set_threads(threads: int) -> None:
    import numba

    if not 1 <= threads <= numba.config.NUMBA_NUM_THREADS:
        raise SystemExit(f"--threads must lie in [1, {numba.config.NUMBA_NUM_THREADS}], got {threads}")
    numba.set_num_threads(threads)


def busy_check(seconds: float, max_busy: float) -> dict:
    """The machine's busy fraction over ``seconds`` (peer_benchmark.busy_fraction) and its flag."""
    b = peer_benchmark.busy_fraction(seconds)
    return {"busy_fraction": b, "machine_busy": bool(b > max_busy)}


# ------------------------------------------------------------ counters, splits
def counters(sim: Simulation, io: dict = NO_IO) -> dict:
    """The running totals a stretch of the run is the difference of."""
    stats = sim.nlist.stats
    return {"wall_s": time.perf_counter(), "cpu_s": time.process_time(), "jiffies": peer_benchmark._cpu_times(),
            "t_s": sim.state.time, "steps": sim.state.step, "stepping_s": sim.seconds["stepping"],
            "lists_s": sim.seconds["lists"], "builds": stats.builds, "large_builds": stats.large_builds, **io}


def others_busy(a: dict, b: dict) -> float | None:
    """Share of all cores that other processes used between two counters: the busy share of
    /proc/stat less this process' CPU time (None when too short to tell)."""
    total = b["jiffies"][0] - a["jiffies"][0]
    if total <= 0:
        return None
    busy = 1.0 - (b["jiffies"][1] - a["jiffies"][1]) / total
    own = (b["cpu_s"] - a["cpu_s"]) * os.sysconf("SC_CLK_TCK") / total
    return max(0.0, busy - own)


def time_split(wall: float, stepping: float, lists: float, kernel: dict, io: float = 0.0,
               ledger_samples: float = 0.0) -> tuple[dict, dict]:
    """(seconds, shares) of :data:`PARTS`: the compiled stepping split between force loop and
    kick pass as their times alone (``kernel``: granmech.bench.kernel_times); ``python`` is the
    rest.  The shares lie in [0, 1] and sum to 1 (of the wall time, or of the parts' sum where
    that is larger by clock granularity)."""
    f = kernel["forces"] / (kernel["forces"] + kernel["kick"])
    sec = {"forces": f * stepping, "kick_ledger": (1.0 - f) * stepping, "lists": lists, "io": io,
           "ledger_samples": ledger_samples}
    total = max(wall, sum(sec.values()))
    sec["python"] = total - sum(sec.values())
    return sec, {k: (v / total if total > 0 else 0.0) for k, v in sec.items()}


def stretch(a: dict, b: dict, excluded_s: float, pairs: list, kernel: dict, n: int) -> dict:
    """The report of the stretch between counters ``a`` and ``b`` of an ``n``-body run, less
    ``excluded_s`` of benchmark work inside it; ``pairs``: listed pairs sampled in it."""
    wall = b["wall_s"] - a["wall_s"] - excluded_s
    steps = b["steps"] - a["steps"]
    builds = b["builds"] - a["builds"]
    io = sum(b[k] - a[k] for k in ("writes_s", "frames_s"))
    sec, shares = time_split(wall, b["stepping_s"] - a["stepping_s"], b["lists_s"] - a["lists_s"], kernel,
                             io=io, ledger_samples=b["ledger_samples_s"] - a["ledger_samples_s"])
    return {"t_start_us": a["t_s"] / US, "t_end_us": b["t_s"] / US, "steps": steps, "wall_s": wall,
            "grain_steps_per_s": n * steps / wall if wall > 0 and steps else None,
            "pairs_per_body": pairs[-1] / n, "pairs_per_body_mean": float(np.mean(pairs)) / n,
            "list_builds": builds, "large_list_builds": b["large_builds"] - a["large_builds"],
            "steps_per_build": steps / builds if builds else None,
            "seconds": sec, "time_split": shares, "kernel_seconds": kernel, "others_busy": others_busy(a, b)}


# ------------------------------------------------------------------- run mode
def build_paper_target(phi: float, side_R: float, height_R: float | None, seed: int):
    """(the target, its build seconds): granmech.target.build_target with the default material."""
    from granmech.target import build_target

    t0 = time.perf_counter()
    target = build_target(Material(), phi, side_R=side_R, height_R=height_R, seed=seed)
    return target, time.perf_counter() - t0


def impact_config(v: float, t_max_us: float | None, dt: float) -> ImpactConfig:
    """ImpactConfig defaults, the speed, and the time cap [µs] and time step [s] where given."""
    over = {} if t_max_us is None else {"t_max": t_max_us * US}
    return ImpactConfig(v=v, dt=dt, **over)


def warm_up(target, config: ImpactConfig, outdir: Path) -> None:
    """Load (or compile) every kernel of a run on a throwaway copy, so that the first window
    does not pay for it (nothing is written)."""
    warm = setup_impact(target, config, outdir / "warm_up.h5", overwrite=True)
    warm.start()
    warm.sim.run(2 * config.sample_every)
    kernel_times(warm.sim, reps=2, groups=1)


def instrument(run: RunLoop) -> dict:
    """Time the run's I/O (:data:`IO_METHODS`) by wrapping those methods on the instance; the
    returned accumulators [s] grow as the run calls them."""
    spent = dict(NO_IO)

    def timed(fn, key):
        def wrapper(*args, **kwargs):
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[key] += time.perf_counter() - t0
        return wrapper

    for key, name in IO_METHODS.items():
        setattr(run, name, timed(getattr(run, name), key))
    return spent


class WindowRecorder:
    """The progress callback of the timed run: closes a window at the first sample at or past
    each multiple of ``window_us`` [µs] (the last one when the run ends) and writes the phase
    files of ``save_at_us`` [µs].  With ``reference_steps`` > 0, the phase file of the first
    save-at time becomes the reference: its state is restored once and, after every window,
    timed over ``reference_steps`` more steps (:func:`reference_probe`).  The kernel timings,
    the probes and the phase copies are kept out of the windows."""

    def __init__(self, run: ImpactRun, io: dict, window_us: float, save_at_us, outdir: Path,
                 reference_steps: int = 0):
        self.run, self.io, self.window_s, self.outdir = run, io, window_us * US, Path(outdir)
        self.pending = sorted(save_at_us)
        self.next_end = self.window_s
        self.windows, self.phases = [], []
        self.reference_steps = int(reference_steps)
        self.reference = None
        self._open()

    def _open(self) -> None:
        self.start = counters(self.run.sim, self.io)
        self.excluded, self.pairs = 0.0, []

    def __call__(self, run: ImpactRun) -> None:
        sim = run.sim
        t, half = sim.state.time, 0.5 * sim.dt
        self.pairs.append(sim.nlist.stats.pairs)
        while self.pending and t >= self.pending[0] * US - half:
            self._save_phase(self.pending.pop(0))
        # _done() is the loop's own end test, pure: the window of the last steps is closed by close()
        if t >= self.next_end - half and run._done() is None:
            self.close()
            self.next_end = (math.floor((t + half) / self.window_s) + 1) * self.window_s

    def close(self) -> None:
        """End the current window (its kernel timing outside it) and open the next."""
        sim = self.run.sim
        end = counters(sim, self.io)
        kernel = kernel_times(sim)
        pairs = self.pairs or [sim.nlist.stats.pairs]
        window = stretch(self.start, end, self.excluded, pairs, kernel, sim.state.n)
        if self.reference is not None:
            window["reference"] = reference_probe(self.reference, self.reference_steps)
        self.windows.append(window)
        self._open()

    def _save_phase(self, t_us: float) -> None:
        t0 = time.perf_counter()
        type(self.run).write(self.run, final=False)     # the class's write: not the timed wrapper
        path = self.outdir / f"phase_{t_us:g}us.h5"
        shutil.copyfile(self.run.out, path)
        st = self.run.state
        self.phases.append({"save_at_us": t_us, "t_us": st.time / US, "step": st.step, "path": str(path.resolve())})
        if self.reference_steps > 0 and self.reference is None:
            self.reference = restore_simulation(path)
            self.reference.run(REFERENCE_WARMUP)
        self.excluded += time.perf_counter() - t0


def reference_probe(sim: Simulation, steps: int) -> dict:
    """``steps`` more steps of the reference state ``sim`` timed: the early-phase engine's
    grain-steps/s at this moment of the machine's day, next to a window measured just before.
    It starts at its phase time and moves on by ``steps`` per probe, so it stays in the early
    phase (11 probes of 300 steps: 0.4 µs)."""
    a = counters(sim)
    sim.run(steps)
    b = counters(sim)
    wall = b["wall_s"] - a["wall_s"]
    return {"t_us": b["t_s"] / US, "steps": steps, "wall_s": wall, "grain_steps_per_s": sim.state.n * steps / wall,
            "others_busy": others_busy(a, b)}


def drift_corrected(windows: list[dict], n: int) -> dict | None:
    """The whole run against the early-phase engine at the same moments: the wall time the
    reference would have needed for each window's grain-steps, summed, over the run's wall time
    (the windows with a reference probe).  A machine that slows down slows both alike, so the
    ratio keeps only what the run's phases cost; None without probes."""
    probed = [w for w in windows if w.get("reference") and w["steps"]]
    if not probed:
        return None
    need = sum(n * w["steps"] / w["reference"]["grain_steps_per_s"] for w in probed)
    took = sum(w["wall_s"] for w in probed)
    return {"ratio": need / took, "windows": len(probed), "of_windows": len(windows),
            "grain_steps_per_s": n * sum(w["steps"] for w in probed) / took,
            "reference_grain_steps_per_s": n * sum(w["steps"] for w in probed) / need}


def ledger_closure(ledger: dict, e_projectile0: float) -> dict:
    """|total - first total| / initial projectile energy, at the end and its largest value."""
    total = np.asarray(ledger["total"])
    dev = np.abs(total - total[0]) / e_projectile0
    return {"final": float(dev[-1]), "max": float(dev.max()), "samples": len(total)}


def timed_run(run: ImpactRun, window_us: float, save_at_us, outdir: Path, reference_steps: int = 0) -> dict:
    """Run the impact to its end with windows of ``window_us`` and the phase files of
    ``save_at_us`` [µs] in ``outdir`` (and the reference probes: :class:`WindowRecorder`);
    the run's report."""
    io = instrument(run)
    rec = WindowRecorder(run, io, window_us, save_at_us, outdir, reference_steps)
    t0 = time.perf_counter()
    res = run.run(progress=rec)
    rec.close()
    raw_wall = time.perf_counter() - t0
    n, steps = run.state.n, res["steps"]
    wall = sum(w["wall_s"] for w in rec.windows)
    io_s = sum(w["seconds"]["io"] for w in rec.windows)
    return {"bodies": n, "steps": steps, "dt_s": run.sim.dt, "end_reason": res["end_reason"],
            "t_end_us": res["t_end"] / US, "stopped": res["stopped"], "stop_criterion": res["stop_criterion"],
            "t_stop_us": None if res["t_stop"] is None else res["t_stop"] / US,
            "wall_s": wall, "io_s": io_s, "wall_with_benchmark_extras_s": raw_wall, "run_wall_s": res["wall_s"],
            "grain_steps_per_s": n * steps / wall, "grain_steps_per_s_without_io": n * steps / (wall - io_s),
            "seconds": {k: sum(w["seconds"][k] for w in rec.windows) for k in PARTS},
            "ledger_closure": ledger_closure(run.ledger, run.e_projectile0),
            "against_reference": drift_corrected(rec.windows, n),
            "list_builds": run.sim.nlist.stats.builds, "windows": rec.windows, "phases": rec.phases,
            "phases_not_reached_us": list(rec.pending), "run_file": str(Path(run.out).resolve())}


def run_mode(a, argv) -> dict:
    outdir = Path(a.outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    target, t_build = build_paper_target(a.phi, a.side, a.height, a.seed)
    config = impact_config(a.v, a.t_max, a.dt)
    warm_up(target, config, outdir)
    run = setup_impact(target, config, outdir / "run.h5", overwrite=True)
    out = {"mode": "run", **provenance(argv), "phi": a.phi, "side_R": a.side, "height_R": a.height or a.side,
           "seed": a.seed, "v_m_per_s": a.v, "window_us": a.window, "config": config.to_dict(),
           "n_grains": len(target.positions),
           "target_build_s": t_build}
    out["busy_before"] = busy_check(a.busy_seconds, a.max_busy)
    out.update(timed_run(run, a.window, a.save_at, outdir, a.reference_steps))
    out["busy_after"] = busy_check(a.busy_seconds, a.max_busy)
    out["machine_busy"] = out["busy_before"]["machine_busy"] or out["busy_after"]["machine_busy"]
    return out


# ------------------------------------------------------------------ short mode
def restore_simulation(path: str | Path, ledger: bool = True) -> Simulation:
    """The engine at a run file's checkpoint, with or without the energy ledger
    (``peer_benchmark.restore_simulation``); the file is only read."""
    return peer_benchmark.restore_simulation(peer_benchmark.load_run_file(str(path)), ledger=ledger)


def timed_steps(sim: Simulation, steps: int) -> dict:
    """``steps`` steps of plain ``sim.run`` timed (no I/O), the split from the kernels after
    (``pairs_per_body_mean``: of the start and the end)."""
    pairs0 = sim.nlist.stats.pairs
    a = counters(sim)
    sim.run(steps)
    b = counters(sim)
    return stretch(a, b, 0.0, [pairs0, sim.nlist.stats.pairs], kernel_times(sim), sim.state.n)


def phase_files(items: list[str]) -> list[Path]:
    """The phase files named, or in the directories named (phase_*us.h5), in order of time."""
    files = []
    for item in map(Path, items):
        files += sorted(item.glob("phase_*us.h5")) if item.is_dir() else [item]
    if not files:
        raise SystemExit(f"no phase files (phase_*us.h5) in {', '.join(items)}: run this script first")
    return sorted(files, key=lambda p: read_run(p).checkpoint.state.time)


def summarise_rounds(rounds: list[dict], max_busy: float) -> dict:
    """Median and quartiles of the rate over the rounds, medians of pairs per body and steps per
    build, the time split of the round with the median rate; how many rounds were flagged busy
    before (busy_fraction) and how many had other processes above ``max_busy`` meanwhile."""
    def med(key):
        vals = [r[key] for r in rounds if r[key] is not None]
        return float(np.median(vals)) if vals else None

    rates = [r["grain_steps_per_s"] for r in rounds]
    mid = int(np.argsort(rates)[len(rates) // 2])
    return {"grain_steps_per_s": peer_benchmark.median_iqr(rates), "pairs_per_body": med("pairs_per_body"),
            "steps_per_build": med("steps_per_build"), "median_round": mid,
            "time_split": rounds[mid]["time_split"],
            "rounds_flagged_busy": sum(r["machine_busy"] for r in rounds),
            "rounds_others_busy": sum((r["others_busy"] or 0.0) > max_busy for r in rounds)}


def short_phase(path: Path, modes: list[bool], steps: int, rounds: int, busy_s: float, max_busy: float,
                warmup: int) -> dict:
    """One phase file: ``rounds`` rounds, each mode (ledger on/off) restored afresh from the
    checkpoint each round, the order of the modes flipped every round."""
    for ledger in modes:            # load the kernels, first list build of this size
        restore_simulation(path, ledger).run(warmup)
    by_mode = {ledger: [] for ledger in modes}
    for k in range(rounds):
        for ledger in (modes if k % 2 == 0 else modes[::-1]):
            sim = restore_simulation(path, ledger)
            busy = busy_check(busy_s, max_busy)
            by_mode[ledger].append({**timed_steps(sim, steps), **busy, "round": k})
    st = read_run(path).checkpoint.state
    return {"path": str(path.resolve()), "t_us": st.time / US, "step": st.step, "bodies": st.n, "steps": steps,
            "modes": {("ledger on" if led else "ledger off"): {**summarise_rounds(rs, max_busy), "rounds": rs}
                      for led, rs in by_mode.items()}}


def short_mode(a, argv) -> dict:
    modes = {"on": [True], "off": [False], "both": [True, False]}[a.ledger]
    out = {"mode": "short", **provenance(argv), "steps": a.steps, "rounds": a.rounds, "ledger": a.ledger,
           "ledger_off_restore": "Simulation.restore(..., ledger=False) from the same checkpoint"}
    out["phases"] = [short_phase(p, modes, a.steps, a.rounds, a.busy_seconds, a.max_busy, a.warmup)
                     for p in phase_files(a.phases or [a.outdir])]
    out["machine_busy"] = any(m["rounds_flagged_busy"] for ph in out["phases"] for m in ph["modes"].values())
    return out


# ---------------------------------------------------------------------- tables
def _pct(shares: dict) -> str:
    return " ".join(f"{100 * shares[k]:5.1f}" for k in PARTS)


def _num(x, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


SPLIT_HEAD = "forces  kick lists    io ledgr  pyth [%]"


def _code_line(out: dict) -> str:
    return (f"granmech {out['granmech_path']} (git {out['git_revision']}), numba {out['numba_version']}, "
            f"{out['threads']} threads")


def print_run(out: dict) -> None:
    print(f"{_code_line(out)}, {out['bodies']} bodies, dt = {out['dt_s']:.4g} s")
    print(f"{'t [us]':>15} {'steps':>7} {'grain-steps/s':>13} {'pairs/body':>10} {'(mean)':>6} "
          f"{'steps/build':>11}  {SPLIT_HEAD}  others  {'reference':>9} {'ratio':>5}")
    for w in out["windows"]:
        ref = w.get("reference")
        rel = (w["grain_steps_per_s"] / ref["grain_steps_per_s"]) if ref and w["grain_steps_per_s"] else None
        print(f"{w['t_start_us']:7.3f}-{w['t_end_us']:<7.3f} {w['steps']:7d} {_num(w['grain_steps_per_s'], '13.3e')} "
              f"{w['pairs_per_body']:10.3f} {w['pairs_per_body_mean']:6.3f} {_num(w['steps_per_build'], '11.1f')}  "
              f"{_pct(w['time_split'])}  {_num(w['others_busy'], '6.2f')}  "
              f"{_num(ref and ref['grain_steps_per_s'], '9.3e')} {_num(rel, '5.3f')}")
    sec = out["seconds"]
    print(f"whole run: {out['steps']} steps to t = {out['t_end_us']:.3f} us ({out['end_reason']}), wall "
          f"{out['wall_s']:.2f} s: {out['grain_steps_per_s']:.3e} grain-steps/s; without I/O "
          f"({sec['io']:.2f} s) {out['grain_steps_per_s_without_io']:.3e}")
    ref = out.get("against_reference")
    if ref:
        print(f"against the early phase ({out['phases'][0]['save_at_us']:g} us) timed after each window: "
              f"{ref['ratio']:.3f} ({ref['windows']} of {ref['of_windows']} windows; run "
              f"{ref['grain_steps_per_s']:.3e}, reference {ref['reference_grain_steps_per_s']:.3e} grain-steps/s)")
    lc = out["ledger_closure"]
    print(f"energy ledger closure |total - first| / E_projectile: final {lc['final']:.2e}, max {lc['max']:.2e}")
    for ph in out["phases"]:
        print(f"phase {ph['save_at_us']:g} us: t = {ph['t_us']:.4f} us, step {ph['step']} -> {ph['path']}")
    if out["phases_not_reached_us"]:
        print(f"not reached: {out['phases_not_reached_us']} us")
    print(f"machine busy before {out['busy_before']['busy_fraction']:.2f}, after "
          f"{out['busy_after']['busy_fraction']:.2f}" + ("  (FLAGGED)" if out["machine_busy"] else ""))


def print_short(out: dict) -> None:
    print(f"{_code_line(out)}; {out['rounds']} rounds x {out['steps']} steps per phase")
    print(f"{'t [us]':>8} {'ledger':>10} {'grain-steps/s (quartiles)':>33} {'pairs/body':>10} "
          f"{'steps/build':>11}  {SPLIT_HEAD}  busy before/during")
    for ph in out["phases"]:
        for mode, m in ph["modes"].items():
            g = m["grain_steps_per_s"]
            print(f"{ph['t_us']:8.3f} {mode:>10} {g['median']:11.3e} ({g['q1']:.3e}-{g['q3']:.3e}) "
                  f"{m['pairs_per_body']:10.3f} {_num(m['steps_per_build'], '11.1f')}  {_pct(m['time_split'])}  "
                  f"{m['rounds_flagged_busy']}/{len(m['rounds'])} {m['rounds_others_busy']}/{len(m['rounds'])}")


# ------------------------------------------------------------------------ main
def _times(text: str) -> list[float]:
    try:
        times = [float(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected times in us separated by commas, got {text!r}") from None
    if any(not (t >= 0 and math.isfinite(t)) for t in times):
        raise argparse.ArgumentTypeError(f"times must be finite and >= 0 us, got {text!r}")
    return times


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("mode", nargs="?", choices=("run", "short"), default="run",
                    help="run: the whole impact (default); short: restart the phase files")
    ap.add_argument("--threads", type=int, default=2, help="numba threads")
    ap.add_argument("--outdir", default=DEFAULT_OUTDIR,
                    help="run file, phase files (run mode); where short mode looks for them by default")
    ap.add_argument("--json", help="write the result here")
    ap.add_argument("--max-busy", type=float, default=0.15, help="busy fraction above which a round is flagged")
    ap.add_argument("--busy-seconds", type=float, default=2.0, help="length of each busy-fraction sample [s]")
    g = ap.add_argument_group("run mode")
    g.add_argument("--phi", type=float, default=0.267, help="filling factor")
    g.add_argument("--side", type=float, default=93.0, help="target side [R] (the paper's box: 93)")
    g.add_argument("--height", type=float, default=None, help="target height [R] (default: the side)")
    g.add_argument("--seed", type=int, default=1, help="target seed (1: granmech.bench's)")
    g.add_argument("--v", type=float, default=30.0, help="impact speed [m/s]")
    g.add_argument("--dt", type=float, default=0.0, help="time step [s] (0: ImpactConfig's default)")
    g.add_argument("--t-max", type=float, default=None, help="cap of simulated time [us] (default: ImpactConfig's)")
    g.add_argument("--window", type=float, default=2.0, help="window of simulated time [us]")
    g.add_argument("--save-at", type=_times, default=[0.2, 5.0, 15.0], help="phase files at these times [us]")
    g.add_argument("--reference-steps", type=int, default=300,
                   help="steps of the first phase file's state timed after every window (0: none)")
    g = ap.add_argument_group("short mode")
    g.add_argument("--phases", nargs="+", help="phase files or directories of them (default: --outdir)")
    g.add_argument("--steps", type=int, default=2000, help="timed steps per round")
    g.add_argument("--rounds", type=int, default=5)
    g.add_argument("--ledger", choices=("on", "off", "both"), default="on")
    g.add_argument("--warmup", type=int, default=20, help="untimed steps per phase and mode first")
    return ap


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    ap = parser()
    a = ap.parse_args(argv)
    if not a.window > 0:
        ap.error("--window must be > 0 us")
    if a.steps < 1 or a.rounds < 1 or a.warmup < 0:
        ap.error("--steps and --rounds must be >= 1, --warmup >= 0")
    if not a.busy_seconds > 0:
        ap.error("--busy-seconds must be > 0")
    set_threads(a.threads)
    out = run_mode(a, argv) if a.mode == "run" else short_mode(a, argv)
    (print_run if a.mode == "run" else print_short)(out)
    if a.json:
        peer_benchmark.write_json(a.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
