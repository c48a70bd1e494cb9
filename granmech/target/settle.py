"""Settling check: a built target run with the full contact model should stay at rest.

SI units throughout (docs/model.md §2.5, §3; measured values in docs/target.md,
"Settling check of the five paper targets").
"""

from __future__ import annotations

import numpy as np

from ..material import Material, ParameterError
from ..state import State


def settle_check(state: State, material: Material, steps: int = 10_000, dt: float | None = None,
                 chunk: int = 500) -> dict:
    """Run a built target with the full contact model and report whether it stays at rest.

    The target's contacts sit at delta_equ, where the normal force vanishes;
    with no velocities nothing should move.  Reported (SI): the largest grain
    speed at integer steps, at half steps (v - dt/2 F/m, where friction chatter
    would hide, docs/model.md §2.5) and the largest angular velocity, each as the maximum
    over the run and at its end, and the kinetic energy.  The state is copied.
    """
    from ..engine import Simulation

    if steps < 1:
        raise ParameterError(f"settling steps must be >= 1 (steps), got {steps}")
    sim = Simulation(state.copy(), material, dt=dt)
    s = sim.state
    out = {"settle_steps": int(steps), "settle_dt": sim.dt, "settle_max_speed": 0.0,
           "settle_max_half_step_speed": 0.0, "settle_max_omega": 0.0, "settle_max_ke": 0.0}
    done = 0
    while done < steps:
        k = min(chunk, steps - done)
        sim.run(k)
        done += k
        vh = s.v - 0.5 * sim.dt * sim.F / s.mass[:, None]
        sp = float(np.sqrt(np.einsum("ij,ij->i", s.v, s.v)).max())
        sph = float(np.sqrt(np.einsum("ij,ij->i", vh, vh)).max())
        om = float(np.sqrt(np.einsum("ij,ij->i", s.omega, s.omega)).max())
        ke = sum(s.kinetic_energy())
        out["settle_max_speed"] = max(out["settle_max_speed"], sp)
        out["settle_max_half_step_speed"] = max(out["settle_max_half_step_speed"], sph)
        out["settle_max_omega"] = max(out["settle_max_omega"], om)
        out["settle_max_ke"] = max(out["settle_max_ke"], ke)
    out.update({"settle_final_speed": sp, "settle_final_half_step_speed": sph, "settle_final_omega": om,
                "settle_final_ke": ke, "settle_time": sim.state.time})
    return out
