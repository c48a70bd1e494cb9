"""Material parameters of adhesive silica grains and every derived quantity.

The defaults are those of Ringl, Bringa & Urbassek, Phys. Rev. E 86, 061313
(2012) and Ringl & Urbassek, Comput. Phys. Commun. 183, 986 (2012) (docs/model.md §1).
Everything is SI. A :class:`Material` holds no arrays; the compiled kernels get
its numbers through :meth:`Material.kernel_params`.

Friction regularisation (docs/physics.md).  The three friction laws of the
paper have a constant magnitude (sliding force, rolling and twisting torque).
Below a crossover rate the law is made viscous, magnitude = min(threshold,
eta * |rate|), with ``eta_slide`` in kg/s and ``eta_roll``, ``eta_twist`` in
N·m·s.  The crossover rates at delta_equ -- ``v_slide_star`` [m/s],
``omega_roll_star``, ``omega_twist_star`` [rad/s] -- are the same parameters
seen from the other side (eta = threshold at delta_equ / crossover) and can be
given instead of the etas (:meth:`Material.replace`).  These are physical
parameters: the time step does not change the law, and the integrator's
friction update is stable at any eta (:func:`granmech.contact.friction_factor`).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

#: the crossover rates at delta_equ that may be given instead of the viscosities:
#: name -> (unit, the viscosity it sets)
CROSSOVERS = {"v_slide_star": ("m/s", "eta_slide"), "omega_roll_star": ("rad/s", "eta_roll"),
              "omega_twist_star": ("rad/s", "eta_twist")}


class ParameterError(ValueError):
    """A parameter is out of range; the message names it and its unit."""


def _positive(name: str, value: float, unit: str, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number in {unit}, got {value!r}") from None
    if not math.isfinite(v):
        raise ParameterError(f"{name} must be finite (in {unit}), got {value!r}")
    if v < 0 or (v == 0 and not allow_zero):
        need = ">= 0" if allow_zero else "> 0"
        raise ParameterError(f"{name} must be {need} {unit}, got {v:g} {unit}")
    return v


@dataclass(frozen=True)
class Material:
    """Silica grain material (docs/model.md §1).  All fields SI.

    Attributes
    ----------
    radius : grain radius R [m]
    density : grain density rho [kg/m^3]
    youngs_modulus : Y [Pa]
    poisson_ratio : nu [-], in (-1, 0.5)
    gamma : adhesion parameter, twice the specific surface energy [J/m^2]
    xi : rolling yield distance [m] (Dominik & Tielens 1997)
    A : viscoelastic dissipation time [s] (Brilliantov et al. 1996)
    eta_slide : viscous coefficient of the regularised sliding law [kg/s]
    eta_roll : viscous coefficient of the regularised rolling law [N·m·s]
    eta_twist : viscous coefficient of the regularised twisting law [N·m·s]
    """

    radius: float = 0.76e-6
    density: float = 2000.0
    youngs_modulus: float = 54e9
    poisson_ratio: float = 0.17
    gamma: float = 0.05
    xi: float = 2e-10
    A: float = 3e-10
    eta_slide: float = 1.0e-6
    eta_roll: float = 4.5e-19
    eta_twist: float = 4.5e-19

    UNITS = {
        "radius": "m", "density": "kg/m^3", "youngs_modulus": "Pa", "poisson_ratio": "-",
        "gamma": "J/m^2", "xi": "m", "A": "s", "eta_slide": "kg/s",
        "eta_roll": "N*m*s", "eta_twist": "N*m*s",
    }

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            unit = self.UNITS[f.name]
            value = getattr(self, f.name)
            if f.name == "poisson_ratio":
                try:
                    v = float(value)
                except (TypeError, ValueError):
                    raise ParameterError(f"poisson_ratio must be a number (dimensionless), got {value!r}") from None
                if not (-1.0 < v < 0.5):
                    raise ParameterError(f"poisson_ratio must lie in (-1, 0.5) (dimensionless), got {v:g}")
            else:
                zero_ok = f.name in ("gamma", "xi", "A", "eta_slide", "eta_roll", "eta_twist")
                v = _positive(f.name, value, unit, allow_zero=zero_ok)
            object.__setattr__(self, f.name, v)

    def replace(self, **changes) -> "Material":
        """A copy with some fields changed (validated again).

        A crossover rate at delta_equ (``v_slide_star`` [m/s], ``omega_roll_star``,
        ``omega_twist_star`` [rad/s], > 0) sets its viscosity: eta = threshold at
        delta_equ / rate, the threshold taken with the other changes applied."""
        unknown = set(changes) - {f.name for f in dataclasses.fields(self)} - set(CROSSOVERS)
        if unknown:
            raise ParameterError(f"unknown material parameter(s): {', '.join(sorted(unknown))}; "
                                 f"known: {', '.join([*self.UNITS, *CROSSOVERS])}")
        stars = {k: changes.pop(k) for k in list(changes) if k in CROSSOVERS}
        for k, v in stars.items():
            unit, eta = CROSSOVERS[k]
            if eta in changes:
                raise ParameterError(f"give {k} [{unit}] or {eta} [{self.UNITS[eta]}], not both")
            rate = _positive(k, v, unit)
            changes[eta] = 1.0   # placeholder, replaced below once the threshold is known
            stars[k] = rate
        out = dataclasses.replace(self, **changes)
        if not stars:
            return out
        thresholds = out.friction_thresholds()
        etas = {CROSSOVERS[k][1]: thresholds[CROSSOVERS[k][1]] / rate for k, rate in stars.items()}
        return dataclasses.replace(out, **etas)

    def friction_thresholds(self) -> dict:
        """The saturated friction laws of two grains at delta_equ, keyed by their
        viscosity: sliding force [N], rolling and twisting torque [N m]."""
        d = self.delta_equ()
        return {"eta_slide": self.sliding_force(d), "eta_roll": self.rolling_torque(),
                "eta_twist": self.twisting_torque(d)}

    @property
    def v_slide_star(self) -> float:
        """Sliding speed at which the viscous branch meets the threshold at delta_equ [m/s]."""
        return self.crossover_rates()["sliding_m_per_s"]

    @property
    def omega_roll_star(self) -> float:
        """Rolling rate at which the viscous branch meets the threshold [rad/s]."""
        return self.crossover_rates()["rolling_rad_per_s"]

    @property
    def omega_twist_star(self) -> float:
        """Twisting rate at which the viscous branch meets the threshold at delta_equ [rad/s]."""
        return self.crossover_rates()["twisting_rad_per_s"]

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    # ------------------------------------------------------------------ moduli
    @property
    def shear_modulus(self) -> float:
        """G = Y / (2(1+nu)) [Pa]."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))

    @property
    def reduced_modulus(self) -> float:
        """M = Y / (2(1-nu^2)) for two bodies of this material [Pa] (docs/model.md §1)."""
        return self.youngs_modulus / (2.0 * (1.0 - self.poisson_ratio**2))

    # ------------------------------------------------------------ grain body
    def mass(self, radius: float | None = None) -> float:
        """Mass of a solid sphere of this material, rho (4/3) pi r^3 [kg]."""
        r = self.radius if radius is None else radius
        return self.density * 4.0 / 3.0 * math.pi * r**3

    def inertia(self, radius: float | None = None) -> float:
        """Moment of inertia of a solid sphere, (2/5) m r^2 [kg m^2]."""
        r = self.radius if radius is None else radius
        return 0.4 * self.mass(r) * r * r

    @property
    def grain_mass(self) -> float:
        return self.mass()

    @property
    def grain_volume(self) -> float:
        """(4/3) pi R^3 [m^3]."""
        return 4.0 / 3.0 * math.pi * self.radius**3

    # ----------------------------------------------------------- pair values
    def reduced_radius(self, ri: float | None = None, rj: float | None = None) -> float:
        """R_red = R_i R_j / (R_i + R_j) [m]; R/2 for two grains."""
        ri = self.radius if ri is None else ri
        rj = self.radius if rj is None else rj
        return ri * rj / (ri + rj)

    def f_adh(self, ri: float | None = None, rj: float | None = None) -> float:
        """DMT adhesion force f_adh = 4 pi R_red gamma [N] (docs/model.md §2.1)."""
        return 4.0 * math.pi * self.reduced_radius(ri, rj) * self.gamma

    def delta_equ(self, ri: float | None = None, rj: float | None = None) -> float:
        """Equilibrium overlap (9 pi^2 gamma^2 R_red / M^2)^(1/3) [m] (docs/model.md §2.1).

        Solves (4/3) M sqrt(R_red) delta^(3/2) = 4 pi R_red gamma.
        """
        rr = self.reduced_radius(ri, rj)
        return (9.0 * math.pi**2 * self.gamma**2 * rr / self.reduced_modulus**2) ** (1.0 / 3.0)

    def E_break(self, ri: float | None = None, rj: float | None = None) -> float:
        """Break-up energy E_break = f_adh delta_equ [J] (docs/model.md §2.1).

        The work needed to pull a contact at rest from delta_equ to delta = 0 is
        f_adh delta_equ - (8/15) M sqrt(R_red) delta_equ^(5/2) = (3/5) f_adh
        delta_equ; the paper quotes f_adh delta_equ, which is the
        adhesive part alone.  Both are reported by :func:`granmech.timestep.material_report`.
        """
        return self.f_adh(ri, rj) * self.delta_equ(ri, rj)

    def contact_radius(self, delta: float, ri: float | None = None, rj: float | None = None) -> float:
        """a = sqrt(delta R_red) [m]."""
        return math.sqrt(max(delta, 0.0) * self.reduced_radius(ri, rj))

    def rolling_torque(self, ri: float | None = None, rj: float | None = None) -> float:
        """Saturated rolling torque D_r = 2 f_adh xi [N m] (docs/model.md §2.3)."""
        return 2.0 * self.f_adh(ri, rj) * self.xi

    def E_roll_90(self, ri: float | None = None, rj: float | None = None) -> float:
        """Work against D_r when grain i rolls 90 deg around a fixed grain j [J].

        Rolling without sliding through 90 deg moves the contact point by
        pi R_i/2 on each surface (for equal grains); the relative rolling angle
        integral of |omega_r| is then (pi/2)(R_i + R_j)/R_j, and the work is
        D_r times it (pi D_r for equal grains).
        """
        ri = self.radius if ri is None else ri
        rj = self.radius if rj is None else rj
        return self.rolling_torque(ri, rj) * 0.5 * math.pi * (ri + rj) / rj

    def sliding_force(self, delta: float, ri: float | None = None, rj: float | None = None) -> float:
        """Saturated sliding force f_slide = G pi a^2 / 2 [N] (docs/model.md §2.2)."""
        a = self.contact_radius(delta, ri, rj)
        return self.shear_modulus * math.pi * a * a / 2.0

    def twisting_torque(self, delta: float, ri: float | None = None, rj: float | None = None) -> float:
        """Saturated twisting torque D_t = G a^3 / (3 pi) [N m] (docs/model.md §2.4)."""
        a = self.contact_radius(delta, ri, rj)
        return self.shear_modulus * a**3 / (3.0 * math.pi)

    def pair_mass(self, mi: float | None = None, mj: float | None = None) -> float:
        """Reduced mass m_i m_j / (m_i + m_j) [kg]."""
        mi = self.grain_mass if mi is None else mi
        mj = self.grain_mass if mj is None else mj
        return mi * mj / (mi + mj)

    # ------------------------------------------------------------ time scales
    def hertz_contact_time(self, v: float, ri: float | None = None, rj: float | None = None,
                           mi: float | None = None, mj: float | None = None) -> float:
        """Duration of an elastic Hertz collision at normal speed v [s].

        t_c = 2.87 (mu^2 / (R_red M^2 v))^(1/5) (Landau & Lifshitz §9; the
        prefactor is 2 (2/5) B(2/5, 1/2) (15/16)^(2/5) = 2.8683).  M here is the
        reduced modulus of docs/model.md §1, the force being F = (4/3) M sqrt(R_red) delta^(3/2).
        """
        v = _positive("v", v, "m/s")
        mu = self.pair_mass(mi, mj)
        rr = self.reduced_radius(ri, rj)
        return HERTZ_TIME_PREFACTOR * (mu**2 / (rr * self.reduced_modulus**2 * v)) ** 0.2

    def contact_period_equ(self, ri: float | None = None, rj: float | None = None,
                           mi: float | None = None, mj: float | None = None) -> float:
        """Period of small normal oscillations of a contact at delta_equ [s].

        Stiffness k = dF/d(delta) = 2 M sqrt(R_red delta_equ); T = 2 pi sqrt(mu/k).
        Infinite (no equilibrium) when gamma = 0.
        """
        d = self.delta_equ(ri, rj)
        if d == 0.0:
            return math.inf
        k = 2.0 * self.reduced_modulus * math.sqrt(self.reduced_radius(ri, rj) * d)
        return 2.0 * math.pi * math.sqrt(self.pair_mass(mi, mj) / k)

    def friction_mass_sliding(self, mi: float | None = None, mj: float | None = None) -> float:
        """m_eff = (2/7) m_i m_j / (m_i + m_j) of the sliding law [kg] (docs/model.md §2.5)."""
        return 2.0 / 7.0 * self.pair_mass(mi, mj)

    def friction_inertia(self, ri: float | None = None, rj: float | None = None) -> float:
        """I_i I_j / (I_i + I_j) of the rolling and twisting laws [kg m^2] (docs/model.md §2.5)."""
        ii, ij = self.inertia(ri), self.inertia(rj)
        return ii * ij / (ii + ij)

    def eta_dt_ratios(self, dt: float) -> dict:
        """eta*dt/m_eff of each regularised law for two grains: the viscous decay of
        their relative motion per step (the update limits it to 1)."""
        ms = self.friction_mass_sliding()
        mi = self.friction_inertia()
        return {"sliding": self.eta_slide * dt / ms,
                "rolling": self.eta_roll * dt / mi,
                "twisting": self.eta_twist * dt / mi}

    def crossover_rates(self) -> dict:
        """Relative rates where the viscous branch meets the threshold, at delta_equ.

        sliding in m/s, rolling and twisting in rad/s.
        """
        d = self.delta_equ()
        inf = math.inf
        return {
            "sliding_m_per_s": self.sliding_force(d) / self.eta_slide if self.eta_slide > 0 else inf,
            "rolling_rad_per_s": self.rolling_torque() / self.eta_roll if self.eta_roll > 0 else inf,
            "twisting_rad_per_s": self.twisting_torque(d) / self.eta_twist if self.eta_twist > 0 else inf,
        }

    # ------------------------------------------------------- kernel interface
    def kernel_params(self, dt: float = 0.0) -> np.ndarray:
        """The numbers the compiled pair law needs, packed in a float64 array.

        Order (see :mod:`granmech.contact`): M, G, gamma, xi, A, eta_slide,
        eta_roll, eta_twist, dt (the time step [s] of the friction
        update; 0 = the continuous laws).
        """
        return np.array([self.reduced_modulus, self.shear_modulus, self.gamma, self.xi,
                         self.A, self.eta_slide, self.eta_roll, self.eta_twist, float(dt)],
                        dtype=np.float64)


#: 2 * integral_0^1 dx / sqrt(1 - x^(5/2)) * (15/16)^(2/5), the integral being
#: (2/5) B(2/5, 1/2) = 1.4716376: t_c = C (mu^2/(R_red M^2 v))^(1/5), C = 2.8683
HERTZ_TIME_PREFACTOR = (2.0 * 0.4 * math.gamma(0.4) * math.gamma(0.5) / math.gamma(0.9)
                        * (15.0 / 16.0) ** 0.4)

SILICA = Material()
