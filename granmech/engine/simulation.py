"""Simulation: the state, the material, the time step and the lists -- one integrator.

Python rebuilds the lists and samples between calls of the compiled stepping
loop (:func:`granmech.engine.kick.advance`); body order is internal (bodies are
reordered by cell every few builds), follow bodies by ``state.ids``.
"""

from __future__ import annotations

import math
import time

import numpy as np

from ..contact import N_CHANNELS
from ..material import Material, ParameterError
from ..state import ARRAY_FIELDS, State
from ..timestep import V_MAX_DEFAULT, check_timestep, default_timestep
from .energy import contact_counts, potential_energy
from .bundles import (A_C, A_F, A_T, N_ACC, N_LEDGER, ROW_S, ROW_V, ROW_W, ROW_WIDTH, ROW_X, Bodies,
                      LargeLists, SecondKick, Step, Workspace)
from .forces import compute_forces
from .kick import DONE, NONFINITE, REBUILD, REBUILD_LARGE, advance, force_kick, half_interval_powers
from .neighbors import NeighborList

#: reorder the bodies in cell order at every SORT_EVERY-th list build
SORT_EVERY = 8
#: default Verlet skin, in grain radii (of the grains near motion: see Simulation)
SKIN_R = 0.4
#: default skin of the grains away from any motion, in grain radii (see Simulation)
QUIET_SKIN_R = 0.02
#: each list build places the moving grains up to LIST_LEAD x their half skin
#: ahead on their paths (:class:`~granmech.engine.neighbors.NeighborList`)
LIST_LEAD = 0.75
#: body ranges of the force loop: at least FORCE_CHUNKS, and none of more than
#: RANGE_BODIES bodies, so that a range's rows, accumulator and ledger scratch
#: stay in a core's cache from its forces to its kick (:func:`force_ranges`);
#: fewer ranges, fewer pairs across ranges
FORCE_CHUNKS = 16
RANGE_BODIES = 4096
#: chunks of the kick per force range (each range kicks its own chunks)
KICK_CHUNKS_PER_RANGE = 4


def force_ranges(n: int) -> int:
    """The number of body ranges of the force loop for n bodies:
    max(FORCE_CHUNKS, ceil(n / RANGE_BODIES)).  It depends on n alone, so
    results do not depend on the number of threads."""
    return max(FORCE_CHUNKS, -(-int(n) // RANGE_BODIES))


class SimulationError(RuntimeError):
    """A run cannot go on (NaN, runaway energy); the message says what to change."""


CHANNELS = ("normal", "slide", "roll", "twist")
_NO_LARGE = np.zeros((0, 3))


class Simulation:
    """The state, the material, the time step and the lists: one integrator.

    The simulation keeps each body's position, velocity, angular velocity and
    the inertia shares of the friction update in one row of :attr:`rows`, so
    that the force loop reads a partner's inputs from two cache lines; it
    makes ``state.x``, ``state.v`` and ``state.omega`` views of those rows
    (arrays taken from the state before are not updated by the run).  An
    array assigned to one of them later (``state.v = ...``) is taken into
    the rows when the kernels next get their arrays (:meth:`bundles`: at the
    start of :meth:`run` and of a force evaluation).

    Parameters
    ----------
    state : the bodies (modified in place as the run goes)
    material : contact law parameters
    dt : time step [s] (default: :func:`granmech.timestep.default_timestep`)
    skin : Verlet skin [m] of the grains near motion (default 0.4 R; it sets the cell size)
    quiet_skin : skin [m] of the grains away from any motion (default 0.02 R;
        ``skin`` for one skin for all): see :class:`granmech.engine.neighbors.NeighborList`.
        It changes which non-touching pairs are listed, never the forces.
    skin_large : skin of the large bodies' lists [m] (default 1 R)
    gravity : acceleration along z [m/s^2] (negative = downwards; default 0)
    held : optional (N,) boolean mask of bodies held fixed (a support: they feel
        forces but do not move; their velocities are set to zero).  They take up
        momentum, so total momentum is then not conserved; they do no work.
    v_max : largest relative speed the step must resolve [m/s]
        (default max(30 m/s, 2 x the largest speed present))
    ledger : book the work of every dissipation channel (default True).  Off,
        the force loop skips the 12 dissipative components per body; the trajectory is bit for bit the same, but
        :meth:`work_done` is refused and :meth:`energies` has no work and no total.
    """

    def __init__(self, state: State, material: Material, dt: float | None = None,
                 skin: float | None = None, skin_large: float | None = None,
                 gravity: float = 0.0, v_max: float | None = None, check: bool = True,
                 held: np.ndarray | None = None, ledger: bool = True,
                 quiet_skin: float | None = None, _initialise: bool = True):
        for name in ("x", "v", "omega"):
            bad = ~np.isfinite(getattr(state, name)).all(axis=1)
            if bad.any():
                ids = state.ids[bad][:5].tolist()
                raise SimulationError(f"the initial state has non-finite {name} for {int(bad.sum())} "
                                      f"bodies (ids {ids}); fix the input state")
        #: per body one row: x [m], v [m/s], omega [rad/s] and S (radius [m] and
        #: the inertia shares Z/m [1/kg], Z/I [1/(kg m^2)] that the next force
        #: evaluation uses in the friction update); columns ROW_X ... in
        #: :mod:`granmech.engine.bundles`; state.x, state.v, state.omega and S are views
        self.rows = np.zeros((state.n, ROW_WIDTH))
        self.S = self.rows[:, ROW_S:ROW_S + 3]
        self.state = state
        self._state_views = {}                  # the views last given to state.x, .v, .omega
        self._attach_state()
        self.material = material
        R = material.radius
        self.dt = float(default_timestep(material) if dt is None else dt)
        if v_max is None:
            speeds = np.sqrt(np.einsum("ij,ij->i", state.v, state.v)) if state.n else np.zeros(1)
            v_max = max(V_MAX_DEFAULT, 2.0 * float(speeds.max(initial=0.0)))
        self.v_max = float(v_max)
        self.timestep_report = check_timestep(material, self.dt, self.v_max) if check else None
        if not math.isfinite(gravity):
            raise ParameterError(f"gravity must be finite (m/s^2), got {gravity!r}")
        self.gravity = float(gravity)
        self.skin = float(SKIN_R * R if skin is None else skin)
        self.skin_large = float(1.0 * R if skin_large is None else skin_large)
        if not (0 < self.skin <= 2 * R):
            raise ParameterError(f"skin must lie in (0, 2R] = (0, {2 * R:.3g}] m, got {self.skin!r} m")
        if not (self.skin <= self.skin_large):
            raise ParameterError(f"skin_large ({self.skin_large:.3g} m) must be >= skin ({self.skin:.3g} m)")
        self.quiet_skin = float(min(QUIET_SKIN_R * R, self.skin) if quiet_skin is None else quiet_skin)
        if not (0 < self.quiet_skin <= self.skin):
            raise ParameterError(f"quiet_skin must lie in (0, skin] = (0, {self.skin:.3g}] m, "
                                 f"got {quiet_skin!r} m")
        self.params = material.kernel_params(self.dt)
        self.inv_m = 1.0 / state.mass
        self.inv_I = 1.0 / state.inertia
        if held is not None:
            held = np.asarray(held, dtype=bool)
            if held.shape != (state.n,):
                raise ParameterError(f"held must be a boolean mask of the {state.n} bodies")
            # held bodies feel forces but do not move (a fixed support): zero inverse mass
            state.v[held] = 0.0
            state.omega[held] = 0.0
            self.inv_m[held] = 0.0
            self.inv_I[held] = 0.0
        self.nlist = NeighborList(state.radius, state.box, self.skin, self.skin_large,
                                  nchunks=force_ranges(state.n), quiet_skin=self.quiet_skin,
                                  lead=LIST_LEAD)
        self.work = np.zeros(N_CHANNELS)
        self.ledger = bool(ledger)
        #: one row per body (columns: A_F ... in :mod:`granmech.engine.bundles`)
        #: of the forces [N], torques [N m] and contact counts of the last force
        #: evaluation of a run (the force ranges sum each step's in rows of their
        #: own and write them here at the end of a call); F, T and C are views of it
        self.A = np.zeros((state.n, N_ACC))
        #: with the ledger, the 12 dissipative parts of every body at the last
        #: force evaluation of a run ((N, 0) without)
        self.D = np.zeros((state.n, N_LEDGER if self.ledger else 0))
        self._views()
        #: wall time [s] spent by :meth:`run` in the compiled stepping loop and in
        #: the list builds (the rest of a run is Python between compiled calls)
        self.seconds = {"stepping": 0.0, "lists": 0.0}
        #: what the kernels accumulate: the work per channel (self.work), per-chunk
        #: powers, displacement maxima and non-finite flags
        chunks = KICK_CHUNKS_PER_RANGE * self.nlist.nchunks
        self.workspace = Workspace(self.work, np.zeros((chunks, N_CHANNELS)), np.zeros((chunks, 2)),
                                   np.zeros(chunks, np.int64))
        self._d_small_at_large_build = 0.0
        self.e0 = None
        if _initialise:
            self.state.wrap()
            self.rebuild()
            self._shares_from_contacts()
            self.compute_forces()
            # the first half kick (v_0 -> v_1/2) uses these forces: book its work
            self.work[:] = self._ahead()

    def _views(self) -> None:
        """F, T and C as views of the accumulator A (with D, the arrays the run files store)."""
        A = self.A
        self.F = A[:, A_F:A_F + 3]
        self.T = A[:, A_T:A_T + 3]
        self.C = A[:, A_C]

    def _attach_state(self) -> None:
        """Make state.x, state.v and state.omega views of :attr:`rows` again
        where an array was assigned to them (the rows take its values)."""
        views = self._state_views
        for name, col in (("x", ROW_X), ("v", ROW_V), ("omega", ROW_W)):
            arr = getattr(self.state, name)
            if views.get(name) is not arr:
                if np.shape(arr) != (self.rows.shape[0], 3):
                    raise ParameterError(f"state.{name} must have shape ({self.rows.shape[0]}, 3) "
                                         f"(SI units), got {np.shape(arr)}")
                view = self.rows[:, col:col + 3]
                view[...] = arr
                setattr(self.state, name, view)
                views[name] = view

    def held(self) -> np.ndarray:
        """Mask of the bodies held fixed."""
        return self.inv_m == 0.0

    @property
    def d_small_at_large_build(self) -> float:
        """The largest small-body displacement since the last large-body list build [m]."""
        return self._d_small_at_large_build

    @classmethod
    def restore(cls, state: State, material: Material, dt: float, x_ref: np.ndarray,
                x_large_build: np.ndarray, F: np.ndarray, T: np.ndarray, D: np.ndarray,
                work: np.ndarray,
                builds: int, large_builds: int, d_small_at_large_build: float,
                half_skin: np.ndarray, **kwargs) -> "Simulation":
        """A simulation continuing bit for bit from a checkpoint.

        The lists are rebuilt from the positions of their last builds and the
        per-body half skins of that build (``half_skin``), so that they hold the
        same pairs in the same order; the forces
        and the work are the stored ones, and the build counters are restored
        (they decide when the bodies are next reordered).  The contact counts
        of the friction update are those of the current positions,
        as the interrupted run had them."""
        sim = cls(state, material, dt=dt, _initialise=False, **kwargs)
        sim.nlist.replay(x_ref, x_large_build, state.radius, builds, large_builds, half_skin)
        sim._shares_from_contacts()
        sim._d_small_at_large_build = float(d_small_at_large_build)
        sim.F[...] = F
        sim.T[...] = T
        if sim.ledger:
            sim.D[...] = D
        sim.work[...] = work
        return sim

    # ----------------------------------------------------------- lists, forces
    def rebuild(self, uniform: bool = False) -> None:
        """Rebuild all neighbour lists at the current positions (with ``uniform``
        every small body gets the full skin, else see ``quiet_skin``).

        Every ``SORT_EVERY``-th build first reorders the bodies in cell order
        (large bodies last) so that neighbours are close in memory; body order is
        therefore internal -- use ``state.ids`` to follow a body."""
        nl = self.nlist
        if nl.stats.builds % SORT_EVERY == 0:
            perm = nl.spatial_order(self.state.x)
            if np.any(perm != np.arange(len(perm))):
                self._permute(perm)
        # with the velocities, the first build counts the bodies with a
        # velocity as moving (a resting target starts with quiet skins) and
        # every build lists the moving bodies ahead on their paths; the
        # fallback build with the full skin for all (see run) takes neither
        if uniform:
            nl.build(self.state.x, self.state.radius, 0.5 * self.skin)
        else:
            nl.build(self.state.x, self.state.radius, velocity=self.state.v)
        self._d_small_at_large_build = 0.0

    def _permute(self, perm: np.ndarray) -> None:
        for name in ARRAY_FIELDS:
            arr = getattr(self.state, name)
            arr[...] = arr[perm]
        # x_ref too: the next build compares the positions with it (quiet_skin)
        for arr in (self.A, self.D, self.S, self.inv_m, self.inv_I, self.nlist.x_ref):
            arr[...] = arr[perm]
        self.nlist.set_radii(self.state.radius)

    def _rebuild_large(self) -> None:
        nl = self.nlist
        d = self.state.x[nl.small] - nl.x_ref[nl.small]
        for k, L in enumerate(self.state.box.periods):
            if L:                               # minimum image where periodic
                d[:, k] -= L * np.floor(d[:, k] / L + 0.5)
        self._d_small_at_large_build = float(np.sqrt(np.einsum("ij,ij->i", d, d).max(initial=0.0)))
        nl.build_large(self.state.x, self.state.radius)

    def _shares_from_contacts(self) -> None:
        """Contact counts C of the current positions and the inertia shares S from them
        (the same counts and arithmetic as the force loop and the kick pass)."""
        self.C[:] = self.contact_counts()
        z = np.maximum(self.C, 1.0)
        self.S[:, 0] = self.state.radius
        self.S[:, 1] = z * self.inv_m
        self.S[:, 2] = z * self.inv_I

    def compute_forces(self) -> None:
        """Forces and torques at the current state (no time advance)."""
        bodies, step, large = self.bundles()
        ws, nl = self.workspace, self.nlist
        compute_forces(bodies, step, self.params, nl.kernel_lists(), large,
                       ws._replace(acc=np.zeros_like(ws.acc)), True,
                       SecondKick(False, False, nl.x_ref, nl.lim2))

    # ------------------------------------------------------------------ stepping
    def bundles(self) -> tuple[Bodies, Step, LargeLists]:
        """The compiled kernels' bundles of the current arrays (:mod:`granmech.engine.bundles`;
        make them anew after a run: bodies are reordered and lists replaced)."""
        self._attach_state()
        s, nl = self.state, self.nlist
        bodies = Bodies(s.x, s.v, s.omega, self.A, self.S, self.inv_m, self.inv_I, nl.small, s.image,
                        self.rows, self.D)
        lx, ly = s.box.periods                  # 0 in an open direction
        step = Step(float(self.dt), float(self.gravity), lx, ly, float(self.skin_large),
                    float(self._d_small_at_large_build))
        large = LargeLists(nl.large_ids, nl.large_start, nl.large_index,
                           getattr(nl, "large_x_ref", _NO_LARGE))
        return bodies, step, large

    def run(self, nsteps: int) -> None:
        """Advance ``nsteps`` steps (rebuilding lists as needed)."""
        if nsteps < 0:
            raise ValueError("nsteps must be >= 0")
        s, nl = self.state, self.nlist
        left = int(nsteps)
        rebuilt_before = False      # the last stop was a small-list rebuild
        full_before = False         # ... which gave every body the full skin
        clock = time.perf_counter
        ws = self.workspace
        while left > 0:
            bodies, step, large = self.bundles()
            t0 = clock()
            done, status = advance(left, bodies, step, self.params, nl.kernel_lists(), nl.x_ref, nl.lim2,
                                   large, ws)
            t1 = clock()
            self.seconds["stepping"] += t1 - t0
            # a body beyond its half skin again right after a build: once more with
            # the full skin for all; if even that is crossed in one step, stop
            uniform = status == REBUILD and done == 0 and rebuilt_before
            if uniform and full_before:
                vmax = float(np.sqrt(np.einsum("ij,ij->i", s.v, s.v)).max())
                raise SimulationError(
                    f"a body moved more than skin/2 = {0.5 * self.skin:.3g} m in one step at step {s.step} "
                    f"(t = {s.time:.4g} s; largest speed {vmax:.3g} m/s): the run is unstable. Reduce dt "
                    f"(now {self.dt:.3g} s), or check the initial state (overlaps, speeds)")
            rebuilt_before = status == REBUILD
            full_before = rebuilt_before and (uniform or nl.quiet_skin == nl.skin)
            if status == REBUILD or status == REBUILD_LARGE:
                if status == REBUILD:
                    self.rebuild(uniform=uniform)
                else:
                    self._rebuild_large()
                t2 = clock()
                self.seconds["lists"] += t2 - t1
                bodies, step, large = self.bundles()
                bad = force_kick(bodies, step, self.params, nl.kernel_lists(), nl.x_ref, nl.lim2, large, ws,
                                 False)
                self.seconds["stepping"] += clock() - t2
                done += 1
                status = NONFINITE if bad else DONE
            left -= done
            s.step += done
            s.time = s.step * self.dt
            if status == NONFINITE:
                raise SimulationError(
                    f"non-finite velocity at step {s.step} (t = {s.time:.4g} s): the run is unstable. "
                    f"Reduce dt (now {self.dt:.3g} s); check the initial state for overlapping bodies")

    # ------------------------------------------------------------------- energy
    def potential_energy(self) -> tuple[float, float]:
        """Elastic (Hertz) and adhesive (DMT surface) energy of all contacts [J]."""
        s, (_, step, large) = self.state, self.bundles()
        out = np.zeros(2)
        potential_energy(s.x, s.radius, self.nlist.kernel_lists(), large, step.lx, step.ly, self.params, out)
        return float(out[0]), float(out[1])

    def _ahead(self) -> np.ndarray:
        """Work [J] per channel of the current forces over the half step ahead (n, n+1/2)."""
        if not self.ledger:
            return np.zeros(N_CHANNELS)
        s = self.state
        acc = np.zeros_like(self.workspace.acc)
        half_interval_powers(s.v, s.omega, self.A, self.D, self.inv_m, self.inv_I,
                              self.dt, self.gravity, acc)
        return 0.5 * self.dt * acc.sum(axis=0)

    def work_done(self) -> np.ndarray:
        """Work [J] dissipated by each channel up to the current time.

        The integrator books the work of the forces of step n over their whole
        kick interval (n-1/2, n+1/2) when it computes them; at time n the half
        (n, n+1/2) lies ahead and is taken off (exactly: the kick is linear)."""
        if not self.ledger:
            raise SimulationError("the energy ledger is off (Simulation(ledger=False)): no work is booked")
        return self.work - self._ahead()

    def energies(self) -> dict:
        """The energy ledger [J]: kinetic, potential, dissipated per channel, and their sum
        (with the ledger off: kinetic and potential only)."""
        et, er = self.state.kinetic_energy()
        el, ad = self.potential_energy()
        eg = -self.gravity * float(np.sum(self.state.mass * self.state.x[:, 2]))
        out = {"ke_trans": et, "ke_rot": er, "e_elastic": el, "e_adhesive": ad, "e_gravity": eg}
        if not self.ledger:
            return out
        work = self.work_done()
        for name, wk in zip(CHANNELS, work):
            out[f"w_{name}"] = float(wk)
        out["total"] = et + er + el + ad + eg + float(work.sum())
        return out

    def contact_counts(self) -> np.ndarray:
        """Number of contacts (overlaps) of every body."""
        s, (_, step, large) = self.state, self.bundles()
        out = np.zeros(s.n, np.int64)
        contact_counts(s.x, s.radius, self.nlist.kernel_lists(), large, step.lx, step.ly, out)
        return out

    def check_energy(self, scale: float, tolerance: float = 0.1) -> dict:
        """Stop with a clear error when the ledger's total drifts by more than
        ``tolerance`` x ``scale`` [J] from its first value (a runaway)."""
        if not self.ledger:
            raise SimulationError("check_energy needs the energy ledger (Simulation(ledger=True))")
        e = self.energies()
        if self.e0 is None:
            self.e0 = e["total"]
        drift = e["total"] - self.e0
        if not math.isfinite(e["total"]) or abs(drift) > tolerance * scale:
            raise SimulationError(
                f"energy runaway at t = {self.state.time:.4g} s: total energy drifted by {drift:.3g} J "
                f"(> {tolerance:g} x {scale:.3g} J). Reduce dt (now {self.dt:.3g} s)")
        return e


def default_dt(material: Material) -> float:
    """The default time step [s] (see :mod:`granmech.timestep`)."""
    return default_timestep(material)
