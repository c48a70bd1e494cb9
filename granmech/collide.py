"""Two-body collisions: restitution, contact time, sticking (docs/model.md §2.5, "A").

A grain hits a grain (or the radius-3R projectile) at relative speed v, run with
the full engine (:class:`granmech.engine.Simulation`).  The contact time is
measured from first touch to separation with linear interpolation of the
overlap between steps; the normal coefficient of restitution is the ratio of
the relative normal speeds after and before.  The pair is "stuck" when, in
contact, its energy in the centre-of-mass frame (kinetic, translational and
rotational, plus elastic and adhesive) is negative: every channel only
dissipates, and separated bodies have zero potential and non-negative kinetic
energy, so it can never separate.  A pair still in contact after
``max(50 T_equ, 20 t_c)`` is also reported stuck.
"""

from __future__ import annotations

import math

import numpy as np

from .material import Material, ParameterError
from .state import GRAIN, PROJECTILE, Box, State
from .engine import Simulation

#: steps per contact time scale in a collision run
STEPS_PER_SCALE = 400


def _pair_state(mat: Material, v: float, b: float, projectile: bool, gap: float) -> State:
    R = mat.radius
    r2 = 3.0 * R if projectile else R
    m1, m2 = mat.mass(R), mat.mass(r2)
    L = 40.0 * R + 4.0 * r2
    z1 = 10.0 * R
    dz = math.sqrt(max((R + r2 + gap) ** 2 - b * b, 0.0))
    x = np.array([[L / 2, L / 2, z1], [L / 2 + b, L / 2, z1 + dz]])
    # centre-of-mass frame, approach along z
    vel = np.array([[0.0, 0.0, v * m2 / (m1 + m2)], [0.0, 0.0, -v * m1 / (m1 + m2)]])
    radius = np.array([R, r2])
    mass = np.array([m1, m2])
    return State(x=x, v=vel, omega=np.zeros((2, 3)), radius=radius, mass=mass,
                 inertia=0.4 * mass * radius**2, ids=np.array([1, 2]),
                 types=np.array([GRAIN, PROJECTILE if projectile else GRAIN]),
                 box=Box(lx=L, ly=L, zlo=0.0, zhi=z1 + dz + 10 * R))


def collide(material: Material, v: float, impact_parameter: float = 0.0, projectile: bool = False,
            dt: float | None = None) -> dict:
    """Collide two bodies at relative speed v [m/s] with impact parameter b [m].

    Returns a dict (SI): ``restitution`` (normal, relative normal speed out/in;
    0 when stuck), ``stuck``, ``contact_time`` [s] (None when stuck),
    ``max_overlap`` [m], ``energy_balance_residual`` (ledger drift relative to
    max(initial kinetic energy, E_break)), ``dt``, ``steps``, and the final kinetic
    energy split.
    """
    if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
        raise ParameterError(f"v must be a positive speed in m/s, got {v!r}")
    R = material.radius
    r2 = 3.0 * R if projectile else R
    if not (0.0 <= impact_parameter < R + r2):
        raise ParameterError(f"impact parameter must lie in [0, {R + r2:.3g}) m, got {impact_parameter!r} m")
    m1, m2 = material.mass(R), material.mass(r2)
    tc = material.hertz_contact_time(v, R, r2, m1, m2)
    teq = material.contact_period_equ(R, r2, m1, m2)
    scale = min(tc, teq)
    if dt is None:
        dt = scale / STEPS_PER_SCALE
    gap = 3.5 * v * dt  # first touch mid-step (not on a step boundary)
    state = _pair_state(material, v, impact_parameter, projectile, gap)
    sim = Simulation(state, material, dt=dt, skin=0.1 * R, skin_large=0.5 * R, v_max=max(v, 1e-3))
    e0 = sim.energies()["total"]
    ke0 = sum(state.kinetic_energy())
    t_limit = max(50.0 * teq if math.isfinite(teq) else 0.0, 20.0 * tc)
    n_max = int(t_limit / dt) + 10

    def geometry():
        d = state.x[0] - state.x[1]
        dist = math.sqrt(float(d @ d))
        n = -d / dist  # from body 0 to body 1
        return state.radius.sum() - dist, n

    def com_energy():
        """Energy of the pair in its centre-of-mass frame [J]."""
        m = state.mass
        p = (m[:, None] * state.v).sum(axis=0)
        ke = 0.5 * float(np.sum(m[:, None] * state.v**2)) - 0.5 * float(p @ p) / float(m.sum())
        ke += 0.5 * float(np.sum(state.inertia[:, None] * state.omega**2))
        el, ad = sim.potential_energy()
        return ke + el + ad

    # margin for the integrator's bounded energy error (O(dt^2)), far below any
    # binding energy that keeps a pair together
    e_margin = 1e-6 * material.E_break(R, r2)
    delta_prev, n_in = geometry()
    vn_in = float((state.v[1] - state.v[0]) @ n_in)
    t_prev = 0.0
    t_touch = t_sep = None
    max_overlap = 0.0
    steps = 0
    while steps < n_max:
        sim.run(1)
        steps += 1
        delta, n = geometry()
        t = state.time
        if t_touch is None and delta > 0.0:
            t_touch = t_prev + (t - t_prev) * (0.0 - delta_prev) / (delta - delta_prev)
        if t_touch is not None:
            max_overlap = max(max_overlap, delta)
            if delta <= 0.0:
                t_sep = t_prev + (t - t_prev) * delta_prev / (delta_prev - delta)
                break
            if steps % 16 == 0 and com_energy() < -e_margin:
                break  # bound: it can never separate
        delta_prev, t_prev = delta, t
    if t_touch is None:
        raise RuntimeError("the bodies never touched: increase the run length")
    stuck = t_sep is None
    _, n_out = geometry()
    vn_out = float((state.v[1] - state.v[0]) @ n_out)
    e = sim.energies()
    return {
        "v": v,
        "impact_parameter": impact_parameter,
        "projectile": projectile,
        "restitution": 0.0 if stuck else -vn_out / vn_in,
        "stuck": stuck,
        "contact_time": None if stuck else t_sep - t_touch,
        "max_overlap": max_overlap,
        # relative to the larger of the incoming energy and the break-up energy: at
        # speeds far below sticking the incoming energy is tiny and the switch-on
        # of the constant DMT force (an error ~ f_adh v dt / 2) dominates
        "energy_balance_residual": (e["total"] - e0) / max(ke0, material.E_break(R, r2)),
        "ke_final": e["ke_trans"] + e["ke_rot"],
        "work_normal": e["w_normal"],
        "work_friction": e["w_slide"] + e["w_roll"] + e["w_twist"],
        "hertz_time": tc,
        "dt": dt,
        "steps": steps,
    }


def sticking_velocity(material: Material, projectile: bool = False, v_lo: float = 1e-4,
                      v_hi: float = 30.0, rel_tol: float = 1e-3, dt: float | None = None) -> float | None:
    """Largest head-on speed [m/s] at which the pair sticks (bisection in log v
    until hi/lo - 1 <= ``rel_tol``; the midpoint is returned).

    ``dt`` [s] is passed to :func:`collide` (default: its own per speed).  None
    when the pair does not stick even at ``v_lo``; ``v_hi`` when it sticks at ``v_hi``.
    """
    if not (0.0 < rel_tol < 1.0):
        raise ParameterError(f"rel_tol must lie in (0, 1) (a relative tolerance), got {rel_tol!r}")
    if not (0.0 < v_lo < v_hi):
        raise ParameterError(f"need 0 < v_lo < v_hi (m/s), got v_lo={v_lo!r}, v_hi={v_hi!r}")
    if not collide(material, v_lo, projectile=projectile, dt=dt)["stuck"]:
        return None
    if collide(material, v_hi, projectile=projectile, dt=dt)["stuck"]:
        return v_hi
    lo, hi = v_lo, v_hi
    while hi / lo - 1.0 > rel_tol:
        mid = math.sqrt(lo * hi)
        if collide(material, mid, projectile=projectile, dt=dt)["stuck"]:
            lo = mid
        else:
            hi = mid
    return math.sqrt(lo * hi)


def scan(material: Material, speeds=None, projectile: bool = False) -> dict:
    """Restitution and contact time against speed, and the sticking velocity."""
    if speeds is None:
        speeds = [0.01, 0.03, 0.1, 0.3, 1.0, 3.0, 10.0, 30.0]
    rows = [collide(material, float(v), projectile=projectile) for v in speeds]
    return {"rows": rows, "sticking_velocity": sticking_velocity(material, projectile=projectile)}
