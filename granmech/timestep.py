"""Choice and checking of the time step against the contact time scales (docs/model.md §2.5).

Two time scales bound the step of the explicit integrator:

* the Hertz collision time t_c(v_max) of a grain pair at the largest relative
  normal speed expected (default 30 m/s, the paper's top impact speed);
* the period T_equ of small oscillations of an adhesive contact at delta_equ.

The default step is ``t_c(v_max) / STEPS_PER_COLLISION`` (0.105 ns for silica
at 30 m/s), never more than ``T_equ / 50``.  A step above ``t_c/5`` or
``T_equ/10`` is refused; above ``t_c/15`` a warning is given.  The friction
laws set no limit: their viscosities are limited to what one step resolves,
which is stable at any viscosity (:func:`granmech.contact.friction_factor`);
the report gives eta*dt/m_eff.
"""

from __future__ import annotations

import math
import warnings

from .material import CROSSOVERS, Material, ParameterError

#: Steps per Hertz collision at v_max in the default time step.
STEPS_PER_COLLISION = 20
#: Refuse a step above t_c / REFUSE_STEPS_PER_COLLISION.
REFUSE_STEPS_PER_COLLISION = 5
#: Warn for a step above t_c / WARN_STEPS_PER_COLLISION.
WARN_STEPS_PER_COLLISION = 15
#: Default largest relative speed of a pair [m/s].
V_MAX_DEFAULT = 30.0


def time_scales(mat: Material, v_max: float = V_MAX_DEFAULT) -> dict:
    """The contact time scales [s] of a grain pair: Hertz time at v_max and at 1 m/s,
    and the oscillation period at delta_equ."""
    return {
        "hertz_time_vmax": mat.hertz_contact_time(v_max),
        "hertz_time_1mps": mat.hertz_contact_time(1.0),
        "contact_period_equ": mat.contact_period_equ(),
        "v_max": v_max,
    }


def default_timestep(mat: Material, v_max: float = V_MAX_DEFAULT) -> float:
    """Default Δt [s] = min(t_c(v_max)/20, T_equ/50)."""
    ts = time_scales(mat, v_max)
    return min(ts["hertz_time_vmax"] / STEPS_PER_COLLISION, ts["contact_period_equ"] / 50.0)


def check_timestep(mat: Material, dt: float, v_max: float = V_MAX_DEFAULT) -> dict:
    """Validate Δt [s] against the contact time scales.

    Returns a report (the time scales, dt per scale, eta*dt/m_eff per law).
    Raises :class:`ParameterError` with a message saying what to change when
    the step is clearly unstable.
    """
    if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
        raise ParameterError(f"dt must be a positive time step in s, got {dt!r}")
    ts = time_scales(mat, v_max)
    tc, teq = ts["hertz_time_vmax"], ts["contact_period_equ"]
    if dt > tc / REFUSE_STEPS_PER_COLLISION:
        raise ParameterError(
            f"dt = {dt:.3g} s is unstable: the Hertz collision time at v_max = {v_max:g} m/s is "
            f"{tc:.3g} s, and dt must be at most t_c/{REFUSE_STEPS_PER_COLLISION} = "
            f"{tc / REFUSE_STEPS_PER_COLLISION:.3g} s (default {default_timestep(mat, v_max):.3g} s)")
    if dt > teq / 10.0:
        raise ParameterError(
            f"dt = {dt:.3g} s is unstable: the oscillation period of a contact at delta_equ is "
            f"{teq:.3g} s, and dt must be at most T_equ/10 = {teq / 10:.3g} s")
    ratios = mat.eta_dt_ratios(dt)
    if dt > tc / WARN_STEPS_PER_COLLISION:
        warnings.warn(f"dt = {dt:.3g} s resolves a {v_max:g} m/s Hertz collision ({tc:.3g} s) "
                      f"with only {tc / dt:.1f} steps; {STEPS_PER_COLLISION} are recommended",
                      stacklevel=2)
    return {**ts, "dt": dt, "steps_per_collision": tc / dt, "steps_per_period_equ": teq / dt,
            **{f"eta_dt_over_meff_{k}": v for k, v in ratios.items()}}


def material_report(mat: Material, dt: float | None = None) -> dict:
    """Every derived quantity of a material for two grains (SI), with the default Δt and
    the η Δt ratios at ``dt`` (default: that Δt), as ``granmech materials`` prints them."""
    d = mat.delta_equ()
    out = {
        "radius": mat.radius,
        "grain_mass": mat.grain_mass,
        "grain_inertia": mat.inertia(),
        "reduced_radius": mat.reduced_radius(),
        "reduced_modulus": mat.reduced_modulus,
        "shear_modulus": mat.shear_modulus,
        "f_adh": mat.f_adh(),
        "delta_equ": d,
        "contact_radius_equ": mat.contact_radius(d),
        "E_break": mat.E_break(),
        "E_break_total": 0.6 * mat.E_break(),
        "rolling_torque": mat.rolling_torque(),
        "E_roll_90": mat.E_roll_90(),
        "sliding_force_equ": mat.sliding_force(d),
        "twisting_torque_equ": mat.twisting_torque(d),
        "contact_period_equ": mat.contact_period_equ(),
        "hertz_time_1mps": mat.hertz_contact_time(1.0),
        "hertz_time_30mps": mat.hertz_contact_time(30.0),
        "dt_default": default_timestep(mat),
    }
    out.update({f"crossover_{k}": v for k, v in mat.crossover_rates().items()})
    out.update({k: getattr(mat, k) for k in CROSSOVERS})
    dt_eval = out["dt_default"] if dt is None else dt
    out.update({f"eta_dt_over_meff_{k}": v for k, v in mat.eta_dt_ratios(dt_eval).items()})
    return out


def format_report(rep: dict) -> str:
    """Human-readable lines: Δt against the time scales."""
    return "\n".join([
        f"dt = {rep['dt']:.4g} s",
        f"  Hertz collision time at {rep['v_max']:g} m/s: {rep['hertz_time_vmax']:.4g} s "
        f"({rep['steps_per_collision']:.1f} steps)",
        f"  contact oscillation period at delta_equ: {rep['contact_period_equ']:.4g} s "
        f"({rep['steps_per_period_equ']:.1f} steps)",
        "  eta*dt/m_eff of two grains (limited to 1 per contact share): sliding {:.3g}, rolling {:.3g}, "
        "twisting {:.3g}".format(rep["eta_dt_over_meff_sliding"], rep["eta_dt_over_meff_rolling"],
                                 rep["eta_dt_over_meff_twisting"]),
    ])
