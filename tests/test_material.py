"""Material parameters and derived quantities (docs/model.md §1, §2.1).

Expected values are the numbers of docs/model.md §1 or closed forms written out here
(see conftest.py), never the engine's own output.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from conftest import (approx, GAMMA0, NU0, R0, RHO0, XI0, Y0, delta_equ, f_adh, hertz_time,
                      reduced_modulus, reduced_radius, shear_modulus, sphere_mass)
from granmech.material import Material, ParameterError
from granmech.timestep import material_report


# ------------------------------------------------------------------ defaults
def test_defaults_are_the_model_table(mat):
    """docs/model.md §1 table."""
    assert mat.radius == 0.76e-6
    assert mat.density == 2000.0
    assert mat.youngs_modulus == 54e9
    assert mat.poisson_ratio == 0.17
    assert mat.gamma == 0.05
    assert mat.xi == 2e-10
    assert mat.A == 3e-10


def test_default_derived_numbers_four_digits(mat):
    """The numbers quoted in docs/model.md §1, to 4 digits.

    f_adh = 4 pi (R/2) gamma = 2.3876e-7 N; delta_equ = (9 pi^2 gamma^2 (R/2)/M^2)^(1/3)
    = 4.779e-10 m; E_break = f_adh delta_equ = 1.141e-16 J; m = rho 4/3 pi R^3 = 3.6776e-15 kg.
    """
    assert mat.f_adh() == approx(2.3876e-7, rel=1e-4)
    assert mat.delta_equ() == approx(4.779e-10, rel=1e-4)
    assert mat.E_break() == approx(1.141e-16, rel=1e-4)
    assert mat.grain_mass == approx(3.6776e-15, rel=1e-4)
    assert mat.mass() == approx(3.6776e-15, rel=1e-4)


def test_default_derived_match_closed_forms(mat):
    """Every derived quantity against its formula (docs/model.md §1-2), to round-off."""
    rr = R0 / 2
    M = reduced_modulus()
    G = shear_modulus()
    de = delta_equ(rr)
    fa = f_adh(rr)
    m = sphere_mass(R0)
    assert mat.reduced_radius() == approx(rr, rel=1e-14)
    assert mat.reduced_modulus == approx(M, rel=1e-14)
    assert mat.shear_modulus == approx(G, rel=1e-14)
    assert mat.f_adh() == approx(fa, rel=1e-14)
    assert mat.delta_equ() == approx(de, rel=1e-13)
    assert mat.E_break() == approx(fa * de, rel=1e-13)
    assert mat.inertia() == approx(0.4 * m * R0**2, rel=1e-14)
    assert mat.grain_volume == approx(4 / 3 * math.pi * R0**3, rel=1e-14)
    # saturated friction laws, docs/model.md §2.2-2.4, at delta_equ
    a = math.sqrt(de * rr)
    assert mat.contact_radius(de) == approx(a, rel=1e-14)
    assert mat.sliding_force(de) == approx(G * math.pi * a * a / 2, rel=1e-13)
    assert mat.rolling_torque() == approx(2 * fa * XI0, rel=1e-14)
    assert mat.twisting_torque(de) == approx(G * a**3 / (3 * math.pi), rel=1e-13)


def test_delta_equ_is_force_balance(mat):
    """At delta_equ the Hertz repulsion (4/3) M sqrt(R_red) delta^(3/2) equals f_adh (docs/model.md §2.1)."""
    rr = mat.reduced_radius()
    de = mat.delta_equ()
    rep = 4.0 / 3.0 * reduced_modulus() * math.sqrt(rr) * de**1.5
    assert rep == approx(f_adh(rr), rel=1e-13)


def test_work_to_break_contact(mat):
    """Pulling a rested contact from delta_equ to 0: f_adh de - (8/15) M sqrt(R_red) de^(5/2) = 3/5 f_adh de."""
    rr, de, M = R0 / 2, delta_equ(R0 / 2), reduced_modulus()
    work = f_adh(rr) * de - 8.0 / 15.0 * M * math.sqrt(rr) * de**2.5
    assert work == approx(0.6 * f_adh(rr) * de, rel=1e-12)
    assert material_report(mat)["E_break_total"] == approx(work, rel=1e-12)


def test_time_scales_closed_forms(mat):
    """Hertz time t_c = 2.868 (mu^2/(R_red M^2 v))^(1/5); T_equ = 2 pi sqrt(mu/k), k = 2 M sqrt(R_red delta_equ)."""
    mu = sphere_mass(R0) / 2
    rr = R0 / 2
    M = reduced_modulus()
    for v in (0.1, 1.0, 30.0):
        assert mat.hertz_contact_time(v) == approx(hertz_time(v, mu, rr), rel=1e-12)
    k = 2.0 * M * math.sqrt(rr * delta_equ(rr))
    assert mat.contact_period_equ() == approx(2 * math.pi * math.sqrt(mu / k), rel=1e-12)
    # no adhesion: no equilibrium, no finite period
    assert math.isinf(mat.replace(gamma=0.0).contact_period_equ())


# ------------------------------------------------------- unequal radii (grain / projectile)
@pytest.mark.parametrize("ri, rj", [(R0, 3 * R0), (3 * R0, R0), (0.5e-6, 1.1e-6)])
def test_unequal_radii(mat, ri, rj):
    """R_red = R_i R_j/(R_i+R_j); M = Y/(2(1-nu^2)) independent of radii; f_adh, delta_equ, E_break from R_red."""
    rr = ri * rj / (ri + rj)
    assert mat.reduced_radius(ri, rj) == approx(rr, rel=1e-15)
    assert mat.reduced_modulus == approx(Y0 / (2 * (1 - NU0**2)), rel=1e-15)
    assert mat.f_adh(ri, rj) == approx(4 * math.pi * rr * GAMMA0, rel=1e-14)
    de = (9 * math.pi**2 * GAMMA0**2 * rr / reduced_modulus()**2) ** (1 / 3)
    assert mat.delta_equ(ri, rj) == approx(de, rel=1e-13)
    assert mat.E_break(ri, rj) == approx(4 * math.pi * rr * GAMMA0 * de, rel=1e-13)
    mi, mj = sphere_mass(ri), sphere_mass(rj)
    assert mat.pair_mass(mi, mj) == approx(mi * mj / (mi + mj), rel=1e-14)


def test_hertz_integral():
    """int_0^1 dx / sqrt(1 - x^(5/2)) = (2/5) B(2/5, 1/2) = 1.4716376 (numerical quadrature)."""
    from scipy.integrate import quad
    from scipy.special import beta

    val, err = quad(lambda x: 1.0 / math.sqrt(1.0 - x**2.5), 0.0, 1.0, limit=200)
    assert val == approx(0.4 * beta(0.4, 0.5), rel=1e-9)
    assert val == approx(1.4716376, rel=1e-7)


def test_hertz_time_prefactor():
    """The engine's prefactor equals 2 (15/16)^(2/5) (2/5) B(2/5, 1/2) = 2.8683 (a typo in the
    integral, 1.4716178 for 1.4716376, was found by this test)."""
    from granmech.material import HERTZ_TIME_PREFACTOR

    from conftest import hertz_prefactor
    assert HERTZ_TIME_PREFACTOR == approx(hertz_prefactor(), rel=1e-12)
    assert HERTZ_TIME_PREFACTOR == approx(2.868, rel=2e-4)


def test_grain_projectile_pair(mat):
    """Projectile (docs/model.md §4): radius 3R, mass 27 m: R_red = 3R/4, mu = 27 m/28."""
    m = sphere_mass(R0)
    assert mat.mass(3 * R0) == approx(27 * m, rel=1e-14)
    assert mat.reduced_radius(R0, 3 * R0) == approx(0.75 * R0, rel=1e-15)
    assert mat.pair_mass(m, 27 * m) == approx(27 * m / 28, rel=1e-14)
    mu, rr = 27 * m / 28, 0.75 * R0
    assert mat.hertz_contact_time(1.0, R0, 3 * R0, m, 27 * m) == approx(hertz_time(1.0, mu, rr), rel=1e-12)


def test_friction_masses_and_eta_ratios(mat):
    """docs/model.md §2.5: m_eff = (2/7) m_i m_j/(m_i+m_j) (sliding), I_i I_j/(I_i+I_j) (rotations)."""
    m = sphere_mass(R0)
    I = 0.4 * m * R0**2
    assert mat.friction_mass_sliding() == approx(2 / 7 * m / 2, rel=1e-14)
    assert mat.friction_inertia() == approx(I / 2, rel=1e-14)
    dt = 1e-10
    r = mat.eta_dt_ratios(dt)
    assert r["sliding"] == approx(mat.eta_slide * dt / (m / 7), rel=1e-13)
    assert r["rolling"] == approx(mat.eta_roll * dt / (I / 2), rel=1e-13)
    assert r["twisting"] == approx(mat.eta_twist * dt / (I / 2), rel=1e-13)


def test_crossover_rates(mat):
    """Crossover of the regularised laws at delta_equ: threshold / eta (docs/model.md §2.5)."""
    rr, de, G = R0 / 2, delta_equ(R0 / 2), shear_modulus()
    a = math.sqrt(rr * de)
    c = mat.crossover_rates()
    assert c["sliding_m_per_s"] == approx(G * math.pi * a * a / 2 / mat.eta_slide, rel=1e-12)
    assert c["rolling_rad_per_s"] == approx(2 * f_adh(rr) * XI0 / mat.eta_roll, rel=1e-12)
    assert c["twisting_rad_per_s"] == approx(G * a**3 / (3 * math.pi) / mat.eta_twist, rel=1e-12)


def test_crossover_rates_set_the_viscosities(mat):
    """v_slide_star, omega_roll_star, omega_twist_star given to replace() set eta = threshold at
    delta_equ / rate, with the thresholds of the other changes (here a new gamma); read back as
    properties; an eta and its crossover together, or a rate <= 0, are refused with the unit."""
    rr, G = R0 / 2, shear_modulus()
    gamma = 0.2
    de = delta_equ(rr, gamma)
    a = math.sqrt(rr * de)
    m2 = mat.replace(gamma=gamma, v_slide_star=0.6, omega_roll_star=20.0, omega_twist_star=1e3)
    assert m2.eta_slide == approx(G * math.pi * a * a / 2 / 0.6, rel=1e-12)
    assert m2.eta_roll == approx(2 * f_adh(rr, gamma) * XI0 / 20.0, rel=1e-12)
    assert m2.eta_twist == approx(G * a**3 / (3 * math.pi) / 1e3, rel=1e-12)
    assert m2.v_slide_star == approx(0.6, rel=1e-12) and m2.omega_roll_star == approx(20.0, rel=1e-12)
    assert m2.omega_twist_star == approx(1e3, rel=1e-12)
    # the defaults: 6.6 m/s, 212 rad/s, 1.3e4 rad/s (docs/physics.md)
    assert mat.v_slide_star == approx(6.58, rel=2e-3) and mat.omega_roll_star == approx(212.2, rel=2e-3)
    with pytest.raises(ParameterError, match="v_slide_star .*m/s.*eta_slide|not both"):
        mat.replace(eta_slide=1e-6, v_slide_star=1.0)
    with pytest.raises(ParameterError, match="omega_roll_star must be > 0 rad/s"):
        mat.replace(omega_roll_star=0.0)


def test_kernel_params_order(mat):
    """The kernel vector is [M, G, gamma, xi, A, eta_slide, eta_roll, eta_twist, dt] (granmech.contact)."""
    p = mat.kernel_params()
    expect = [reduced_modulus(), shear_modulus(), GAMMA0, XI0, 3e-10, mat.eta_slide, mat.eta_roll,
              mat.eta_twist, 0.0]
    assert p.dtype == np.float64
    np.testing.assert_allclose(p, expect, rtol=1e-14)
    assert mat.kernel_params(1.2e-10)[-1] == 1.2e-10


# ---------------------------------------------------------------- validation
UNIT_WORDS = {
    "radius": "m", "density": "kg/m^3", "youngs_modulus": "Pa", "gamma": "J/m^2", "xi": "m",
    "A": "s", "eta_slide": "kg/s", "eta_roll": "N*m*s", "eta_twist": "N*m*s",
}


def _check_message(excinfo, name, unit):
    msg = str(excinfo.value)
    assert name in msg, msg
    assert unit in msg, msg


@pytest.mark.parametrize("name", sorted(UNIT_WORDS))
@pytest.mark.parametrize("bad", [-1.0, float("nan"), float("inf"), "abc", None, [1.0]])
def test_bad_parameter_raises_with_name_and_unit(name, bad):
    with pytest.raises(ParameterError) as ei:
        Material(**{name: bad})
    _check_message(ei, name, UNIT_WORDS[name])


@pytest.mark.parametrize("name", ["radius", "density", "youngs_modulus"])
def test_zero_is_refused_where_it_makes_no_sense(name):
    with pytest.raises(ParameterError) as ei:
        Material(**{name: 0.0})
    _check_message(ei, name, UNIT_WORDS[name])


@pytest.mark.parametrize("name", ["gamma", "xi", "A", "eta_slide", "eta_roll", "eta_twist"])
def test_zero_is_allowed_for_switches(name):
    """gamma = 0 (no adhesion), A = 0 (elastic), eta = 0 (friction off) are meaningful."""
    assert getattr(Material(**{name: 0.0}), name) == 0.0


@pytest.mark.parametrize("bad", [0.5, 0.6, -1.0, -2.0, float("nan"), "abc"])
def test_poisson_ratio_range(bad):
    """nu must lie in (-1, 0.5); the message names it and says it is dimensionless."""
    with pytest.raises(ParameterError) as ei:
        Material(poisson_ratio=bad)
    _check_message(ei, "poisson_ratio", "dimensionless")


def test_parameter_error_is_value_error():
    assert issubclass(ParameterError, ValueError)


def test_values_are_stored_as_float():
    m = Material(radius=1e-6, density=2500)
    assert type(m.density) is float and m.density == 2500.0


def test_replace(mat):
    m2 = mat.replace(gamma=0.1, A=0.0)
    assert m2.gamma == 0.1 and m2.A == 0.0 and m2.radius == mat.radius
    assert mat.gamma == 0.05  # the original is unchanged (frozen)
    # f_adh and delta_equ follow the changed gamma: f ∝ gamma, delta_equ ∝ gamma^(2/3)
    assert m2.f_adh() == approx(2 * mat.f_adh(), rel=1e-14)
    assert m2.delta_equ() == approx(2 ** (2 / 3) * mat.delta_equ(), rel=1e-13)


def test_replace_unknown_key_raises(mat):
    with pytest.raises(ParameterError) as ei:
        mat.replace(radious=1e-6)
    assert "radious" in str(ei.value)


def test_replace_validates_again(mat):
    with pytest.raises(ParameterError) as ei:
        mat.replace(radius=-1e-6)
    _check_message(ei, "radius", "m")


def test_frozen(mat):
    with pytest.raises(dataclasses.FrozenInstanceError):
        mat.radius = 1.0  # type: ignore[misc]


def test_to_dict_roundtrip(mat):
    d = mat.to_dict()
    assert d["radius"] == R0 and d["density"] == RHO0
    assert Material(**d) == mat
