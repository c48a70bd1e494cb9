#!/usr/bin/env python3
"""Side-by-side peer benchmark: granmech vs LAMMPS on the same states (issue 7).

One command, both codes, the same machine, the same invocation::

    bash benchmarks/lammps_setup.sh                       # once
    python3 benchmarks/peer_benchmark.py                  # phi = 26.7 %, 93 R, 2000 steps, 5 rounds,
                                                          # granmech with and without its ledger
    python3 benchmarks/peer_benchmark.py --n 5000 --steps 1000 --json out.json
    python3 benchmarks/peer_benchmark.py --from-run phase_0us.h5 phase_2us.h5 --steps 2000
    python3 benchmarks/peer_benchmark.py --n 3000 --grids "* * 1,2 1 1,1 2 1,* * *" --neighbor bin,multi

The states.  Without ``--from-run``: the paper target (``granmech.bench.bench_state``:
target builder + the radius-3R projectile at 30 m/s, seed fixed) at t = 0;
granmech is timed by its own benchmark (hook :func:`run_granmech`: ``--steps``
steps after 50 warm-up steps).  With ``--from-run F.h5 ...``: each file is a
granmech impact run with a /checkpoint; granmech is timed on the Simulation
restored from it (bit for bit the interrupted run, :func:`restore_simulation`),
``--steps`` steps from the checkpoint's time, and LAMMPS gets the same bodies:
positions, velocities, angular velocities, radii, masses, types, box, the held
bottom grains (not integrated, as granmech's zero inverse mass), gravity.  Both
codes run ``--steps`` steps at the state's dt.

LAMMPS runs the closest built-in model (``lammps_deck.py``), tuned as an expert
would run it: ``neighbor <skin> multi`` with one collection per radius (the
projectile's large cut-off does not set the grains' bins and stencils),
``processors * * 1`` (the slab is cut in x and y: no rank holds the impact zone
at the top alone), ``mpirun -bind-to core``; every combination of
``--neighbor``, ``--lammps-skin`` and ``--grids`` is run in every round, and
each state is compared with the LAMMPS setting of the highest median.

Rounds interleave the codes (granmech first in even rounds, LAMMPS first in
odd ones).  Reported per state: pooled medians and interquartile ranges over
the rounds of every code and mode (granmech with its energy ledger, as every
impact run, and without it, LAMMPS' work), the ratio granmech / LAMMPS as the
median of the per-round ratios with its IQR, LAMMPS' timer breakdown
(Pair/Neigh/Comm/Modify/Other).  Before every timed run the CPU use of
everything else is sampled from /proc/stat: a run is refused when more than
``--max-busy`` (default 0.15) of the cores are busy, unless ``--force``, and
every round records its own busy flag (and LAMMPS' own CPU use).  The JSON has
the git revision and dirty flag, numba and LAMMPS versions, binding and grids.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import lammps_deck  # noqa: E402

#: granmech's modes: its energy ledger on (every impact run) or off (LAMMPS' work)
LEDGER_MODES = {"ledger on": True, "ledger off": False}
#: LAMMPS reports its CPU use per rank; below this [%] a run was disturbed
LAMMPS_CPU_MIN = 90.0


# ------------------------------------------------------------- idle check
def _cpu_times():
    with open("/proc/stat") as fh:
        vals = [int(x) for x in fh.readline().split()[1:]]
    idle = vals[3] + (vals[4] if len(vals) > 4 else 0)
    return sum(vals), idle


def busy_fraction(seconds: float = 2.0) -> float:
    """Fraction of all cores busy over `seconds` (this process is asleep meanwhile)."""
    t0, i0 = _cpu_times()
    time.sleep(seconds)
    t1, i1 = _cpu_times()
    return 1.0 - (i1 - i0) / max(t1 - t0, 1)


def wait_idle(max_busy: float, force: bool, patience_s: float = 60.0, log=print) -> dict:
    """Wait up to patience_s for the machine to be idle; refuse (SystemExit) unless force."""
    t_end = time.time() + patience_s
    while True:
        b = busy_fraction()
        if b <= max_busy:
            return {"busy_fraction": b, "machine_busy": False}
        if time.time() > t_end:
            msg = (f"machine busy: {100 * b:.0f}% of {os.cpu_count()} cores used by other processes "
                   f"(limit {100 * max_busy:.0f}%)")
            if force:
                log("WARNING " + msg + "; running anyway (--force), results flagged machine_busy")
                return {"busy_fraction": b, "machine_busy": True}
            raise SystemExit(msg + "; rerun on an idle machine or pass --force")
        time.sleep(5.0)


# ----------------------------------------------------------------- hooks
def build_workload(phi: float, side_R: float | None, n: int | None, v: float, seed: int):
    """HOOK: the benchmark state (granmech.bench.bench_state) and its material."""
    from granmech.bench import bench_state
    from granmech.material import Material
    mat = Material()
    state, t_build = bench_state(mat, phi=phi, side_R=side_R, n=n, v=v, seed=seed)
    return mat, state, t_build


def run_granmech(mat, phi: float, side_R: float | None, n: int | None, steps: int, dt: float,
                 threads: int | None, v: float, seed: int, ledger: bool = True) -> dict:
    """HOOK: granmech's own benchmark on the same workload (same builder, same seed).

    Uses ``granmech.bench.run_bench``; it rebuilds the identical target from the seed."""
    from granmech.bench import run_bench
    r = run_bench(mat, phi=phi, side_R=side_R, n=n, steps=steps, threads=threads, dt=dt, v=v,
                  seed=seed, ledger=ledger)
    return r


def state_arrays(state, held=None, gravity: float = 0.0) -> dict:
    """The keyword arguments of ``lammps_deck.write_data``/``write_input`` for a
    granmech State: bodies (SI), box, periodic x/y, held mask, gravity [m/s^2]."""
    b = state.box
    return {"positions": state.x, "radii": state.radius, "masses": state.mass, "types": state.types,
            "velocities": state.v, "omega": state.omega, "lx": b.lx, "ly": b.ly, "zlo": b.zlo,
            "zhi": b.zhi, "periodic": tuple(b.periodic), "held": held, "gravity": float(gravity)}


# ------------------------------------------------------- states from run files
@dataclass
class RunFileState:
    """The checkpoint of a granmech impact run file, as read (never stepped)."""

    path: str
    material: object
    dt: float
    config: object            # granmech.config.ImpactConfig
    checkpoint: object        # granmech.io.runs.Checkpoint

    @property
    def state(self):
        return self.checkpoint.state

    @property
    def held(self) -> np.ndarray | None:
        """Mask of the bodies held fixed (None: none)."""
        h = np.asarray(self.checkpoint.held, dtype=bool)
        return h if h.any() else None


def load_run_file(path: str) -> RunFileState:
    """The checkpoint, material, dt [s] and configuration of an impact run file
    (finished or not: the checkpoint is the state at its last save)."""
    from granmech.config import ImpactConfig
    from granmech.io.runs import read_run
    rec = read_run(path, finished=True)
    return RunFileState(path=str(path), material=rec.material, dt=float(rec.dt),
                        config=ImpactConfig.from_dict(json.loads(rec.config_json)), checkpoint=rec.checkpoint)


def restore_simulation(rs: RunFileState, ledger: bool = True):
    """A Simulation continuing the run of ``rs`` bit for bit, with or without the ledger
    (``granmech.impact.restore_simulation``), on a copy of its state: ``rs`` stays the
    state at the checkpoint."""
    import dataclasses

    from granmech.impact import restore_simulation as restore
    ck = dataclasses.replace(rs.checkpoint, state=rs.checkpoint.state.copy())
    return restore(ck, rs.material, rs.config, rs.dt, ledger=ledger)


def time_restored(rs: RunFileState, steps: int, ledger: bool, threads: int | None = None) -> dict:
    """granmech's throughput on ``steps`` steps from the checkpoint: the restore is
    not timed (as LAMMPS' setup is not in its loop time); shares of the timed wall
    time: compiled stepping (forces + kick pass), list builds, the rest."""
    import numba
    if threads is not None:
        numba.set_num_threads(threads)
    sim = restore_simulation(rs, ledger)
    b0, sec0 = sim.nlist.stats.builds, dict(sim.seconds)
    t0 = time.perf_counter()
    sim.run(steps)
    wall = time.perf_counter() - t0
    stepping = sim.seconds["stepping"] - sec0["stepping"]
    lists = sim.seconds["lists"] - sec0["lists"]
    return {"grain_steps_per_s": sim.state.n * steps / wall, "wall_s": wall, "steps": steps,
            "ledger": bool(ledger), "threads": numba.get_num_threads(),
            "list_builds": sim.nlist.stats.builds - b0, "t_start_s": rs.state.time,
            "t_end_s": sim.state.time,
            "time_split": {"stepping": stepping / wall, "neighbours": lists / wall,
                           "other": max(0.0, 1.0 - (stepping + lists) / wall)}}


# ------------------------------------------------------------------ workloads
@dataclass
class Workload:
    """One state both codes start from.

    label : short name; source : the run file (None: the fresh paper target);
    t_s : its time [s]; bodies : :func:`state_arrays`; dt : time step [s];
    material : granmech Material; granmech : (steps, ledger) -> granmech's timing."""

    label: str
    source: str | None
    t_s: float
    step: int
    bodies: dict
    dt: float
    material: object
    granmech: Callable[[int, bool], dict]
    meta: dict = field(default_factory=dict)

    @property
    def n(self) -> int:
        return len(self.bodies["radii"])


def fresh_workload(a, side: float | None) -> Workload:
    """The paper target at t = 0 (as before --from-run existed)."""
    mat, state, t_build = build_workload(a.phi, side, a.n, a.v, a.seed)
    timer = lambda steps, ledger: run_granmech(mat, a.phi, side, a.n, steps, a.dt, a.threads,  # noqa: E731
                                               a.v, a.seed, ledger=ledger)
    return Workload(label="fresh", source=None, t_s=0.0, step=0, bodies=state_arrays(state), dt=a.dt,
                    material=mat, granmech=timer,
                    meta={"phi": a.phi, "side_R": side, "n": a.n, "v": a.v, "seed": a.seed,
                          "target_build_s": t_build})


def run_file_workload(path: str, threads: int | None) -> Workload:
    """The state in a run file's checkpoint; granmech timed from its restore."""
    rs = load_run_file(path)
    s = rs.state
    return Workload(label=os.path.splitext(os.path.basename(path))[0], source=os.path.abspath(path),
                    t_s=float(s.time), step=int(s.step),
                    bodies=state_arrays(s, held=rs.held, gravity=rs.config.gravity), dt=rs.dt,
                    material=rs.material,
                    granmech=lambda steps, ledger: time_restored(rs, steps, ledger, threads),
                    meta={"held": 0 if rs.held is None else int(rs.held.sum()),
                          "gravity": rs.config.gravity, "v0": rs.config.v})


# ------------------------------------------------------------------ LAMMPS
@dataclass(frozen=True)
class Variant:
    """One LAMMPS setting: neighbour style, skin [R], processors grid."""

    neighbor: str
    skin_R: float
    grid: str

    @property
    def label(self) -> str:
        return f"{self.neighbor} skin {self.skin_R:g} R grid '{self.grid}'"

    @property
    def slug(self) -> str:
        return f"{self.neighbor}_{self.skin_R:g}R_" + self.grid.replace("*", "x").replace(" ", "")


def parse_grids(text: str) -> list[str]:
    """'* * 1,2 1 1' -> ['* * 1', '2 1 1']: comma-separated grids of three entries
    (a count or '*'); '' or 'auto' means LAMMPS' own choice (no processors line)."""
    grids = []
    for g in (t.strip() for t in text.split(",")):
        if g in ("", "auto"):
            grids.append("auto")
            continue
        parts = g.split()
        if len(parts) != 3 or not all(p == "*" or (p.isdigit() and int(p) > 0) for p in parts):
            raise ValueError(f"a processors grid is three counts or '*', e.g. '* * 1'; got {g!r}")
        grids.append(" ".join(parts))
    return grids


def lammps_variants(neighbors: str, skins: str, grids: str) -> list[Variant]:
    """Every combination of the comma-separated neighbour styles, skins [R] and grids."""
    styles = [s.strip() for s in neighbors.split(",") if s.strip()]
    bad = [s for s in styles if s not in ("bin", "multi")]
    if not styles or bad:
        raise ValueError(f"--neighbor takes 'bin', 'multi' or both, got {neighbors!r}")
    sk = [float(t) for t in skins.split(",")]
    if not sk or min(sk) <= 0:
        raise ValueError(f"--lammps-skin must be positive lengths in R, got {skins!r}")
    return [Variant(n, s, g) for n, s, g in itertools.product(styles, sk, parse_grids(grids))]


def write_state_data(w: Workload, workdir: str) -> dict:
    """The LAMMPS data file of a workload's bodies (written once per state)."""
    os.makedirs(workdir, exist_ok=True)
    b = w.bodies
    return lammps_deck.write_data(os.path.join(workdir, lammps_deck.DATA_FILE), b["positions"], b["radii"],
                                  b["masses"], b["types"], b["velocities"], b["lx"], b["ly"], b["zlo"],
                                  b["zhi"], omega=b["omega"], held=b["held"], periodic=b["periodic"])


def write_variant_input(w: Workload, data: dict, variant: Variant, steps: int, workdir: str) -> dict:
    """The input deck of one variant in its own directory, reading the state's data file."""
    vdir = os.path.join(workdir, variant.slug)
    os.makedirs(vdir, exist_ok=True)
    b = w.bodies
    return lammps_deck.write_input(
        os.path.join(vdir, lammps_deck.INPUT_FILE), os.path.join(workdir, lammps_deck.DATA_FILE),
        lammps_deck.material_from_granmech(w.material), b["radii"], b["masses"], b["types"], steps,
        dt=w.dt, skin=variant.skin_R * w.material.radius, neighbor_style=variant.neighbor,
        processors=None if variant.grid == "auto" else variant.grid, n_held=data["n_held"],
        gravity=b["gravity"], periodic=b["periodic"])


def kinetic_energies(bodies: dict) -> dict:
    """Translational and rotational kinetic energy [J] of the bodies (solid spheres,
    I = 2/5 m r^2, as LAMMPS' atom_style sphere)."""
    m, r = np.asarray(bodies["masses"]), np.asarray(bodies["radii"])
    v, w = np.asarray(bodies["velocities"]), np.asarray(bodies["omega"])
    return {"ke": 0.5 * float(np.sum(m * np.einsum("ij,ij->i", v, v))),
            "erot": 0.5 * float(np.sum(0.4 * m * r**2 * np.einsum("ij,ij->i", w, w)))}


def transfer_check(w: Workload, res: dict) -> dict:
    """Did LAMMPS get the bodies?  Its step-0 kinetic energies (thermo ``ke``, ``c_erot``)
    against granmech's of the same bodies, relative differences (~1e-15 expected)."""
    mine, first = kinetic_energies(w.bodies), res["thermo_first"]
    theirs = {"ke": first.get("KinEng"), "erot": first.get("c_erot")}
    rel = {k: None if theirs[k] is None or mine[k] == 0 else abs(theirs[k] - mine[k]) / mine[k] for k in mine}
    return {"granmech": mine, "lammps_step0": theirs, "rel_diff": rel, "atoms": res["atoms"], "bodies": w.n}


def lammps_round_entry(res: dict, idle: dict) -> dict:
    """What a round keeps of one LAMMPS run (the full parse is kept once per variant)."""
    cpu = res.get("cpu_use_percent")
    return {"grain_steps_per_s": res["grain_steps_per_s"], "loop_time_s": res["loop_time_s"],
            **idle, "cpu_use_percent": cpu, "disturbed": cpu is not None and cpu < LAMMPS_CPU_MIN,
            "time_split_percent": {k: v["percent"] for k, v in res["time_split"].items()},
            "neighbor_builds": res["neighbor_builds"], "dangerous_builds": res["dangerous_builds"],
            "total_neighbors": res["total_neighbors"], "ke_final": res["ke_final"],
            "lost_atoms": res.get("lost_atoms", 0), "processor_grid": res["processor_grid"]}


# ------------------------------------------------------------------ statistics
def median_iqr(values) -> dict:
    """Median and quartiles (numpy's linear interpolation) of the values, and their count."""
    x = np.asarray([v for v in values if v is not None], dtype=float)
    if x.size == 0:
        return {"median": None, "q1": None, "q3": None, "count": 0}
    q1, med, q3 = np.percentile(x, [25, 50, 75])
    return {"median": float(med), "q1": float(q1), "q3": float(q3), "count": int(x.size)}


def _plain(x):
    """numpy scalars as Python numbers in the JSON."""
    if isinstance(x, np.generic):
        return x.item()
    raise TypeError(f"{type(x).__name__} is not JSON serialisable")


def write_json(path: str, out: dict) -> None:
    """The result ``out`` as JSON at ``path``, written atomically (a temporary file in the same
    folder, then renamed): an interrupted benchmark leaves the previous file or none."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=".json")
    try:
        with os.fdopen(fd, "w") as fh:
            json.dump(out, fh, indent=1, default=_plain)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def fmt_stat(st: dict, fmt: str = ".3e") -> str:
    """'median (q1-q3)'."""
    if st["median"] is None:
        return "-"
    return f"{st['median']:{fmt}} ({st['q1']:{fmt}}-{st['q3']:{fmt}})"


#: the acceptance numbers of issue 7 (2 cores, the phi = 0.267 paper target at 30 m/s)
TARGET_RATE, TARGET_RATIO = 3.3e7, 3.0


def acceptance(per_mode: dict) -> dict:
    """Issue 7's acceptance per granmech mode, {mode: (rates, ratios)} per round:
    how many rounds reached both TARGET_RATE [grain-steps/s] and TARGET_RATIO, and
    whether the medians over the rounds (each taken on its own) do."""
    modes = {}
    for mode, (rates, ratios) in per_mode.items():
        pts = [(q, x) for q, x in zip(rates, ratios) if q is not None and x is not None]
        if not pts:
            continue
        rate = float(np.median([p[0] for p in pts]))
        ratio = float(np.median([p[1] for p in pts]))
        modes[mode] = {"rounds": len(pts),
                       "rounds_meeting_both": sum(1 for q, x in pts if q >= TARGET_RATE and x >= TARGET_RATIO),
                       "median_rate": rate, "median_ratio": ratio,
                       "medians_meet_both": bool(rate >= TARGET_RATE and ratio >= TARGET_RATIO)}
    return {"target_grain_steps_per_s": TARGET_RATE, "target_ratio": TARGET_RATIO, "modes": modes}


# ------------------------------------------------------------------ metadata
def _git(path: str, *args: str) -> str:
    return subprocess.run(["git", "-C", path, *args], check=True, capture_output=True, text=True).stdout.strip()


def cpu_model(cpuinfo: str | None = None) -> str | None:
    """The processor, from /proc/cpuinfo (or the text ``cpuinfo``): its model name with
    the family and model numbers, which tell generations apart where the name does not
    (AMD family 23 is Zen 1 and 2, 25 is Zen 3 and 4); None where there is no such file."""
    if cpuinfo is None:
        try:
            with open("/proc/cpuinfo") as fh:
                cpuinfo = fh.read()
        except OSError:
            return None
    fields: dict[str, str] = {}
    for line in cpuinfo.splitlines():
        key, sep, value = line.partition(":")
        if sep and key.strip() in ("model name", "cpu family", "model"):
            fields.setdefault(key.strip(), value.strip())
    if "model name" not in fields:
        return None
    return f"{fields['model name']} (family {fields.get('cpu family', '?')}, model {fields.get('model', '?')})"


def code_under_test() -> dict:
    """Which granmech ran: its package directory; if that is the ``granmech/`` of a git
    checkout, the checkout's ``git rev-parse HEAD`` and whether it has uncommitted
    changes to tracked files (``git_dirty``, with the paths), ``git_revision`` short
    with ``+dirty``; else (an installed copy in site-packages, whatever repository
    lies above it) None; ``granmech_is_this_checkout``: the package beside these
    benchmarks; the numba, numpy and Python versions; and the processor
    (:func:`cpu_model`: rates measured on different processors do not compare)."""
    import granmech
    import numba
    path = os.path.dirname(os.path.abspath(granmech.__file__))
    out = {"granmech_path": path, "numba_version": numba.__version__, "numpy_version": np.__version__,
           "python_version": platform.python_version(), "cpu_model": cpu_model(),
           "granmech_is_this_checkout": os.path.samefile(path, os.path.join(HERE, os.pardir, "granmech"))
           if os.path.isdir(os.path.join(HERE, os.pardir, "granmech")) else False}
    none = {"git_head": None, "git_dirty": None, "git_dirty_paths": None, "git_revision": None}
    try:
        top = _git(path, "rev-parse", "--show-toplevel")
        if not os.path.samefile(top, os.path.dirname(path)):
            return {**out, **none}
        head = _git(path, "rev-parse", "HEAD")
        changed = _git(path, "diff", "--name-only", "HEAD").splitlines()
    except (OSError, subprocess.CalledProcessError):
        return {**out, **none}
    return {**out, "git_head": head, "git_dirty": bool(changed), "git_dirty_paths": changed,
            "git_revision": head[:7] + ("+dirty" if changed else "")}


def variant_summary(v: Variant, es: list[dict], full: dict) -> dict:
    """One LAMMPS setting over the rounds: rate median and IQR [grain-steps/s], the
    rates, median timer shares [%], CPU use, and the first run's list and grid."""
    return {"rate": median_iqr(e["grain_steps_per_s"] for e in es),
            "rates": [e["grain_steps_per_s"] for e in es],
            "time_split_percent": {s: median_iqr(e["time_split_percent"].get(s) for e in es)["median"]
                                   for s in es[0]["time_split_percent"]},
            "cpu_use_percent": [e["cpu_use_percent"] for e in es],
            "neighbor_builds": es[0]["neighbor_builds"], "total_neighbors": es[0]["total_neighbors"],
            "neighbors_per_atom": full["neighbors_per_atom"], "lost_atoms": es[0]["lost_atoms"],
            "ke_final": es[0]["ke_final"], "processor_grid": full["processor_grid"],
            "neighbor_info": full["neighbor_info"], "command": full["command"], "variant": vars(v)}


# ------------------------------------------------------------------ rounds
class Bench:
    """The invocation: workloads, LAMMPS variants, and the rounds' records."""

    def __init__(self, a, workloads: list[Workload], variants: list[Variant], modes: list[str]):
        self.a, self.workloads, self.variants, self.modes = a, workloads, variants, modes
        self.rounds: list[dict] = []                       # one per (round, state)
        self.first_lammps: dict = {}                       # (state, variant) -> full parse
        self.data = {}                                     # state label -> data-file info
        for w in workloads:
            self.data[w.label] = write_state_data(w, self.state_dir(w))
            for v in variants:
                write_variant_input(w, self.data[w.label], v, a.steps, self.state_dir(w))

    def state_dir(self, w: Workload) -> str:
        return os.path.join(self.a.workdir, w.label)

    def idle(self) -> dict:
        return wait_idle(self.a.max_busy, self.a.force, self.a.idle_wait)

    def time_granmech(self, w: Workload, k: int) -> dict:
        out = {}
        for mode in self.modes:
            idle = self.idle()
            g = w.granmech(self.a.steps, LEDGER_MODES[mode])
            out[mode] = {"grain_steps_per_s": g["grain_steps_per_s"], **idle,
                         "list_builds": g.get("list_builds"), "time_split": g.get("time_split", {})}
            print(f"[{k + 1}/{self.a.repeat}] {w.label} granmech ({g.get('threads')} threads, {mode}): "
                  f"{g['grain_steps_per_s']:.3e} grain-steps/s"
                  + (" BUSY" if idle["machine_busy"] else "") + "; "
                  + ", ".join(f"{key} {100 * val:.1f}%" for key, val in g.get("time_split", {}).items()))
        return out

    def time_lammps(self, w: Workload, k: int) -> dict:
        out = {}
        for v in self.variants:
            idle = self.idle()
            res = lammps_deck.run_deck(os.path.join(self.state_dir(w), v.slug), np_ranks=self.a.np_ranks,
                                       bind=self.a.bind)
            self.first_lammps.setdefault((w.label, v.label), res)
            e = out[v.label] = lammps_round_entry(res, idle)
            print(f"[{k + 1}/{self.a.repeat}] {w.label} LAMMPS {v.label} ({res['procs']} ranks, grid "
                  f"{res['processor_grid']}): {e['grain_steps_per_s']:.3e} grain-steps/s, CPU use "
                  f"{e['cpu_use_percent']}%" + (" BUSY" if idle["machine_busy"] else "") + "; "
                  + ", ".join(f"{s} {p:.1f}%" for s, p in e["time_split_percent"].items()))
        return out

    def run(self) -> None:
        """--repeat rounds; in each, every state: granmech and LAMMPS, the code run
        first alternating from round to round."""
        for k in range(self.a.repeat):
            for w in self.workloads:
                rec = {"round": k, "state": w.label}
                parts = [("granmech", self.time_granmech), ("lammps", self.time_lammps)]
                if self.a.skip_granmech:
                    parts = parts[1:]
                for name, fn in (parts if k % 2 == 0 else parts[::-1]):
                    rec[name] = fn(w, k)
                runs = [*rec.get("granmech", {}).values(), *rec["lammps"].values()]
                rec["busy"] = any(r["machine_busy"] for r in runs)
                rec["lammps_disturbed"] = any(r["disturbed"] for r in rec["lammps"].values())
                self.rounds.append(rec)

    # -------------------------------------------------------------- summaries
    def summary(self, w: Workload) -> dict:
        """Pooled medians and IQRs over the rounds of one state, the best LAMMPS
        variant (highest median), and the per-round ratios against it."""
        rr = [r for r in self.rounds if r["state"] == w.label]
        lam = {v.label: variant_summary(v, [r["lammps"][v.label] for r in rr], self.first_lammps[(w.label, v.label)])
               for v in self.variants}
        best = max(lam, key=lambda lbl: lam[lbl]["rate"]["median"])
        kes = [e["ke_final"] for r in rr for e in r["lammps"].values() if e["ke_final"] is not None]
        out = {"label": w.label, "source": w.source, "t_s": w.t_s, "step": w.step, "bodies": w.n,
               "steps": self.a.steps, "dt": w.dt, **w.meta,
               "rounds_busy": [r["busy"] for r in rr],
               "rounds_lammps_disturbed": [r["lammps_disturbed"] for r in rr],
               "lammps": lam, "lammps_best": best,
               "transfer_check": transfer_check(w, self.first_lammps[(w.label, best)]),
               "lammps_ke_final_spread": (max(kes) - min(kes)) / abs(np.median(kes)) if kes else None}
        if self.a.skip_granmech:
            return out
        best_rates = lam[best]["rates"]
        out["granmech"], out["ratio"] = {}, {}
        for mode in self.modes:
            rates = [r["granmech"][mode]["grain_steps_per_s"] for r in rr]
            ratios = [g / b for g, b in zip(rates, best_rates)]
            out["granmech"][mode] = {"rate": median_iqr(rates), "rates": rates,
                                     "list_builds": rr[0]["granmech"][mode]["list_builds"]}
            clean = [x for x, r in zip(ratios, rr) if not (r["busy"] or r["lammps_disturbed"])]
            out["ratio"][mode] = {**median_iqr(ratios), "per_round": ratios,
                                  "unflagged_rounds": median_iqr(clean)}
        out["acceptance"] = acceptance({m: (out["granmech"][m]["rates"], out["ratio"][m]["per_round"])
                                        for m in self.modes})
        return out


def print_summary(s: dict) -> None:
    """The per-state lines of the final report."""
    flagged = sum(b or d for b, d in zip(s["rounds_busy"], s["rounds_lammps_disturbed"]))
    print(f"\n== {s['label']}: {s['bodies']} bodies at t = {s['t_s']:.4g} s (step {s['step']}), "
          f"{s['steps']} steps at dt = {s['dt']:g} s; {flagged} of {len(s['rounds_busy'])} rounds flagged "
          f"(busy or LAMMPS < {LAMMPS_CPU_MIN:g}% CPU)")
    for mode, g in s.get("granmech", {}).items():
        print(f"  granmech {mode:10s}: {fmt_stat(g['rate'])} grain-steps/s (median, IQR)")
    for lbl, lm in s["lammps"].items():
        ni = lm["neighbor_info"]
        print(f"  LAMMPS {lbl}{' [best]' if lbl == s['lammps_best'] else ''}: {fmt_stat(lm['rate'])}; "
              f"grid {lm['processor_grid']}, bin {ni['bin']}, {lm['neighbor_builds']} builds, "
              f"{lm['neighbors_per_atom']:.3f} neighbours/atom; "
              + ", ".join(f"{k} {p:.1f}%" for k, p in lm["time_split_percent"].items()))
    for mode, r in s.get("ratio", {}).items():
        print(f"  ratio granmech ({mode}) / LAMMPS best: {fmt_stat(r, '.2f')} (median of per-round "
              f"ratios, IQR); unflagged rounds: {fmt_stat(r['unflagged_rounds'], '.2f')}")
    for mode, acc in s.get("acceptance", {}).get("modes", {}).items():
        print(f"  issue 7 ({TARGET_RATE:.2g} grain-steps/s and {TARGET_RATIO:g}x LAMMPS), {mode}: "
              f"{acc['rounds_meeting_both']} of {acc['rounds']} rounds meet both; medians "
              f"{acc['median_rate']:.3g} and {acc['median_ratio']:.2f}x: "
              f"{'met' if acc['medians_meet_both'] else 'not met'}")
    tc = s["transfer_check"]
    print(f"  bodies given to LAMMPS: {tc['atoms']} of {tc['bodies']}; step-0 kinetic energy differs by "
          + ", ".join(f"{k} {'-' if d is None else f'{d:.1e}'}" for k, d in tc["rel_diff"].items())
          + " (relative)")
    if s["lammps_ke_final_spread"] is not None:
        print(f"  LAMMPS final kinetic energy across settings and rounds: relative spread "
              f"{s['lammps_ke_final_spread']:.1e}")


# ------------------------------------------------------------------ main
def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--from-run", nargs="+", default=None, metavar="FILE.h5",
                    help="granmech impact run files with a /checkpoint: time both codes from each "
                         "checkpoint's state (default: the fresh paper target at t = 0)")
    ap.add_argument("--phi", type=float, default=0.267)
    ap.add_argument("--side", type=float, default=None, help="target side [R] (default 93 unless --n)")
    ap.add_argument("--n", type=int, default=None, help="grain count (sets the side)")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--dt", type=float, default=1e-10, help="time step [s] of the fresh target "
                    "(a run file's own dt is used with --from-run)")
    ap.add_argument("--v", type=float, default=30.0)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--threads", type=int, default=2, help="granmech threads")
    ap.add_argument("--np", type=int, default=2, dest="np_ranks", help="LAMMPS MPI ranks")
    ap.add_argument("--neighbor", default=lammps_deck.DEFAULT_NEIGHBOR,
                    help="LAMMPS neighbour styles, comma-separated ('bin', 'multi' or 'bin,multi')")
    ap.add_argument("--lammps-skin", default="0.4,0.7",
                    help="LAMMPS neighbour skins [R], comma-separated (one skin for all atoms; on the "
                         "paper target 0.4-0.7 R were its fastest: benchmarks/README.md)")
    ap.add_argument("--grids", default=lammps_deck.DEFAULT_GRID,
                    help="LAMMPS processors grids, comma-separated, e.g. '* * 1,2 1 1,1 2 1,* * *' "
                         "('auto': LAMMPS' own choice)")
    ap.add_argument("--bind", default=lammps_deck.DEFAULT_BIND,
                    help="mpirun -bind-to (MPICH hydra: core, hwthread, ...; 'none': no binding)")
    ap.add_argument("--max-busy", type=float, default=0.15)
    ap.add_argument("--force", action="store_true", help="run (flagged) even when the machine is busy")
    ap.add_argument("--idle-wait", type=float, default=60.0,
                    help="seconds to wait for an idle machine before refusing (or --force)")
    ap.add_argument("--skip-granmech", action="store_true")
    ap.add_argument("--ledger", choices=("on", "off", "both"), default="both",
                    help="granmech with its energy ledger, without (LAMMPS' work), or both each "
                         "round (the default)")
    ap.add_argument("--repeat", type=int, default=5, help="rounds (each: every state, both codes)")
    ap.add_argument("--warmup", type=int, default=None,
                    help="--from-run: untimed steps from the first checkpoint, per ledger mode, before "
                         "the rounds (default --steps: every kernel the timed runs call is compiled or "
                         "loaded from numba's cache, list builds and reorderings included)")
    ap.add_argument("--workdir", default=os.path.join(HERE, "_lammps_runs", "peer"))
    ap.add_argument("--json")
    a = ap.parse_args(argv)
    if a.repeat < 1:
        ap.error("--repeat must be >= 1")
    try:
        a.variants = lammps_variants(a.neighbor, a.lammps_skin, a.grids)
    except ValueError as exc:
        ap.error(str(exc))
    a.modes = [m for m in LEDGER_MODES if a.ledger == "both" or m == f"ledger {a.ledger}"]
    return a


def make_workloads(a) -> list[Workload]:
    """The states of this invocation (and, for run files, the JIT warm-up)."""
    if not a.from_run:
        return [fresh_workload(a, a.side if (a.side is not None or a.n is not None) else 93.0)]
    ws = [run_file_workload(p, a.threads) for p in a.from_run]
    if len({w.label for w in ws}) < len(ws):
        raise SystemExit("--from-run files need distinct names (they name the LAMMPS work directories)")
    if not a.skip_granmech:
        for mode in a.modes:                               # compile before the timed rounds
            ws[0].granmech(a.steps if a.warmup is None else a.warmup, LEDGER_MODES[mode])
    return ws


def main(argv=None) -> int:
    a = parse_args(argv)
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    code = code_under_test()
    probe = lammps_deck.binding_probe(a.np_ranks, a.bind)
    print(f"granmech {code['granmech_path']} (git {code['git_revision']}, numba {code['numba_version']}) "
          f"on {code['cpu_model']}")
    if not code["granmech_is_this_checkout"]:
        print(f"WARNING: the granmech imported is not the checkout beside this script "
              f"({os.path.normpath(os.path.join(HERE, os.pardir))}): pip install -e . there")
    print(f"mpirun -bind-to {a.bind}: ranks on cpus {probe.get('ranks_cpus')}"
          + ("" if probe["ok"] else f" -- binding FAILED: {probe.get('error')}"))
    workloads = make_workloads(a)
    for w in workloads:
        print(f"state {w.label}: {w.n} bodies at t = {w.t_s:.4g} s, dt = {w.dt:g} s"
              + (f", {w.meta['held']} held" if w.meta.get("held") else "") + f"; {a.steps} steps")
    bench = Bench(a, workloads, a.variants, a.modes)
    bench.run()
    states = [bench.summary(w) for w in workloads]
    for s in states:
        print_summary(s)
    first = next(iter(bench.first_lammps.values()))
    out = {"argv": sys.argv[1:] if argv is None else list(argv),
           "started": started, "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "cpu_count": os.cpu_count(), **code,
           "lammps_version": first["lammps_version"], "lammps_ranks": a.np_ranks,
           "mpirun_bind": a.bind, "binding_probe": probe, "grids": parse_grids(a.grids),
           "neighbor_styles": a.neighbor.split(","), "lammps_skins_R": sorted({v.skin_R for v in a.variants}),
           "steps": a.steps, "threads": a.threads, "ledger_modes": a.modes,
           "machine_busy": any(r["busy"] for r in bench.rounds),
           "lammps_disturbed": any(r["lammps_disturbed"] for r in bench.rounds),
           "states": states, "rounds": bench.rounds}
    if out["machine_busy"] or out["lammps_disturbed"]:
        print(f"WARNING: some rounds flagged: machine_busy={out['machine_busy']}, "
              f"lammps_disturbed={out['lammps_disturbed']} (per round in the JSON)")
    if a.json:
        write_json(a.json, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
