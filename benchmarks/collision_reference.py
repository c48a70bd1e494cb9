"""Independent reference for the head-on grain-grain collision of docs/model.md §2.1.

A third opinion next to granmech and LAMMPS: the normal equation of motion of
two equal grains, integrated as an ODE with an adaptive high-order integrator
(scipy DOP853, rtol 1e-12) and exact event location of first touch and
separation.  Needs only numpy and scipy (the main system python); no granmech
import, so it also checks granmech's own material numbers.

Model (friction off), overlap delta, rate delta_dot, reduced mass mu = m/2::

    mu * delta_ddot = -F_n
    F_n = max(0, (4/3) M sqrt(R_red delta) (delta + A delta_dot)) - f_adh   (delta > 0)

Contact time: from delta = 0+ (touch) to the first return to delta = 0
(separation).  Restitution: |delta_dot| at separation / v.  "Stuck": the pair
does not separate; once the contact's energy 0.5 mu delta_dot^2 + U(delta),
U = (8/15) M sqrt(R_red) delta^(5/2) - f_adh delta, is negative it never can
(the damping, clipped or not, only removes energy).

    python3 benchmarks/collision_reference.py            # table for the defaults
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp


@dataclass(frozen=True)
class Params:
    radius: float = 0.76e-6
    density: float = 2000.0
    youngs_modulus: float = 54e9
    poisson_ratio: float = 0.17
    gamma: float = 0.05
    A: float = 3e-10
    clip: bool = True   # granmech: max{0, Hertz + damping}; False: LAMMPS dmt (unclipped)

    @property
    def mass(self) -> float:
        return self.density * 4.0 / 3.0 * math.pi * self.radius**3

    @property
    def mu(self) -> float:
        return 0.5 * self.mass

    @property
    def R_red(self) -> float:
        return 0.5 * self.radius

    @property
    def M(self) -> float:
        return self.youngs_modulus / (2.0 * (1.0 - self.poisson_ratio**2))

    @property
    def f_adh(self) -> float:
        return 4.0 * math.pi * self.R_red * self.gamma

    def hertz_time(self, v: float) -> float:
        # 2 * (2/5) B(2/5, 1/2) * (15/16)^(2/5) = 2.8682657
        c = 2.0 * 0.4 * math.gamma(0.4) * math.gamma(0.5) / math.gamma(0.9) * (15.0 / 16.0) ** 0.4
        return c * (self.mu**2 / (self.R_red * self.M**2 * v)) ** 0.2

    def force(self, d: float, dd: float) -> float:
        """F_n (repulsive > 0) at overlap d > 0 and rate dd."""
        rep = 4.0 / 3.0 * self.M * math.sqrt(self.R_red * d) * (d + self.A * dd)
        if self.clip and rep < 0.0:
            rep = 0.0
        return rep - self.f_adh

    def energy(self, d: float, dd: float) -> float:
        u = 8.0 / 15.0 * self.M * math.sqrt(self.R_red) * max(d, 0.0) ** 2.5 - self.f_adh * d
        return 0.5 * self.mu * dd * dd + u


def from_material(mat, clip: bool = True) -> Params:
    """Params from a granmech.material.Material (duck-typed)."""
    return Params(radius=mat.radius, density=mat.density, youngs_modulus=mat.youngs_modulus,
                  poisson_ratio=mat.poisson_ratio, gamma=mat.gamma, A=mat.A, clip=clip)


def collide(p: Params, v: float, rtol: float = 1e-12, t_max_factor: float = 20.0) -> dict:
    """Head-on collision at relative normal speed v [m/s]; exact event times."""
    mu = p.mu

    def rhs(t, y):
        d, dd = y
        if d <= 0.0:
            return [dd, 0.0]
        return [dd, -p.force(d, dd) / mu]

    def sep(t, y):
        return y[0]
    sep.terminal = True
    sep.direction = -1

    t_max = t_max_factor * p.hertz_time(v)
    # start an infinitesimal time after touch (delta = v*t0) so that the
    # separation event is not triggered at t = 0
    t0 = 1e-9 * p.hertz_time(v)
    y0 = [v * t0, v]
    sol = solve_ivp(rhs, (t0, t_max), y0, method="DOP853", rtol=rtol, atol=[1e-22, 1e-14],
                    events=sep, dense_output=False, max_step=p.hertz_time(v) / 200.0)
    dmax = float(np.max(sol.y[0]))
    if sol.t_events[0].size:
        te = float(sol.t_events[0][0])
        v_out = -float(sol.y_events[0][0][1])
        return {"restitution": v_out / v, "contact_time": te, "stuck": False, "max_overlap": dmax}
    d, dd = sol.y[0, -1], sol.y[1, -1]
    e = p.energy(d, dd)
    if e >= 0.0:
        raise RuntimeError(f"v={v}: neither separated nor bound after {t_max:.3g} s")
    return {"restitution": 0.0, "contact_time": math.inf, "stuck": True, "max_overlap": dmax}


def sticking_velocity(p: Params, v_lo: float = 1e-4, v_hi: float = 10.0, rel: float = 1e-7) -> float:
    """Largest speed at which the pair sticks (bisection, relative tolerance rel)."""
    if p.gamma == 0.0:
        return 0.0
    if not collide(p, v_lo)["stuck"]:
        return 0.0
    while collide(p, v_hi)["stuck"]:
        v_hi *= 2.0
    while v_hi - v_lo > rel * v_hi:
        vm = 0.5 * (v_lo + v_hi)
        if collide(p, vm)["stuck"]:
            v_lo = vm
        else:
            v_hi = vm
    return 0.5 * (v_lo + v_hi)


SPEEDS = (0.1, 0.3, 1.0, 3.0, 10.0, 30.0)


def table(p: Params, speeds=SPEEDS) -> dict:
    out = {"params": p.__dict__, "collisions": {}}
    for v in speeds:
        out["collisions"][repr(v)] = collide(p, v)
    out["sticking_velocity"] = sticking_velocity(p)
    return out


if __name__ == "__main__":
    import argparse
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--gamma", type=float, default=0.05)
    ap.add_argument("--A", type=float, default=3e-10)
    ap.add_argument("--no-clip", action="store_true", help="LAMMPS dmt form (damping not clipped)")
    a = ap.parse_args()
    print(json.dumps(table(Params(gamma=a.gamma, A=a.A, clip=not a.no_clip)), indent=1))
