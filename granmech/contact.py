"""The pair law of adhesive grains: small compiled functions, one per term.

Ringl & Urbassek, Comput. Phys. Commun. 183, 986 (2012); the terms and
conventions are those of docs/model.md §2.  Every function takes plain scalars (and
returns scalars or tuples of scalars), so that another backend (a GPU kernel)
can reuse the same formulas.  SI units throughout.

Geometry of a pair (i, j): d = |x_i - x_j| (minimum image), n = (x_i - x_j)/d
(from j to i), overlap delta = R_i + R_j - d, overlap rate
delta_dot = -(v_i - v_j) . n.  Nothing acts for delta <= 0.

The kernel parameter vector ``p`` is :meth:`granmech.material.Material.kernel_params`:
``p = [M, G, gamma, xi, A, eta_slide, eta_roll, eta_twist, dt]``; with dt = 0 the
friction laws are the continuous ones, with the time step of the integrator
their viscosities are limited to what one step can resolve (:func:`friction_factor`).
"""

from __future__ import annotations

import math
from collections import namedtuple

from numba import njit

# indices into the kernel parameter vector
P_M, P_G, P_GAMMA, P_XI, P_A, P_ETA_S, P_ETA_R, P_ETA_T, P_DT = range(9)


@njit(cache=True, inline="always")
def params_in_registers(p):
    """The kernel parameter vector as a tuple of its 9 values (same indices):
    a loop that reads the tuple holds them in registers instead of reloading
    them from memory it cannot prove unchanged."""
    return (p[P_M], p[P_G], p[P_GAMMA], p[P_XI], p[P_A], p[P_ETA_S], p[P_ETA_R], p[P_ETA_T], p[P_DT])


#: number of dissipation channels: normal damping, sliding, rolling, twisting
N_CHANNELS = 4
#: what :func:`pair_interaction` returns, by name (SI): the force on i (on j its
#: negative), the torques on i and on j, the power of each dissipation channel [W],
#: and the dissipative parts for the energy ledger -- the damping part of the
#: normal force on i, the sliding force on i, the sliding torques on i and on j,
#: the rolling and the twisting torque on i (on j their negatives)
PairResult = namedtuple("PairResult", [
    "fx", "fy", "fz", "tix", "tiy", "tiz", "tjx", "tjy", "tjz",
    "p_normal", "p_slide", "p_roll", "p_twist",
    "damp_x", "damp_y", "damp_z", "slide_x", "slide_y", "slide_z",
    "slide_tix", "slide_tiy", "slide_tiz", "slide_tjx", "slide_tjy", "slide_tjz",
    "roll_x", "roll_y", "roll_z", "twist_x", "twist_y", "twist_z"])


@njit(cache=True, inline="always")
def reduced_radius(ri, rj):
    """R_red = R_i R_j / (R_i + R_j) [m]."""
    return ri * rj / (ri + rj)


@njit(cache=True, inline="always")
def adhesion_force(rred, gamma):
    """DMT adhesion f_adh = 4 pi R_red gamma [N] (docs/model.md §2.1)."""
    return 4.0 * math.pi * rred * gamma


@njit(cache=True, inline="always")
def normal_force(delta, delta_dot, rred, M, A, f_adh):
    """Normal force on i along n [N] (docs/model.md §2.1, Brilliantov et al. PRE 53, 5382 (1996)).

    F_n = max{0, (4/3) M sqrt(R_red delta) (delta + A delta_dot)} - f_adh.

    Returns ``(F_n, F_el, F_diss)``: the total, its elastic Hertz part
    (4/3) M sqrt(R_red) delta^(3/2), and the dissipative part
    F_diss = max{0, ...} - F_el (the damping force after the clip at zero).
    The power dissipated by the damping is F_diss * delta_dot >= 0.
    """
    return normal_force_a(delta, delta_dot, math.sqrt(rred * delta), M, A, f_adh)


@njit(cache=True, inline="always")
def normal_force_a(delta, delta_dot, a, M, A, f_adh):
    """:func:`normal_force` with the contact radius a = sqrt(R_red delta) [m] given."""
    k = (4.0 / 3.0) * M * a
    f_el = k * delta
    f_rep = k * (delta + A * delta_dot)
    if f_rep < 0.0:
        f_rep = 0.0
    return f_rep - f_adh, f_el, f_rep - f_el


@njit(cache=True, inline="always")
def elastic_energy(delta, rred, M):
    """Hertz elastic energy (8/15) M sqrt(R_red) delta^(5/2) [J]; integral of F_el."""
    return (8.0 / 15.0) * M * math.sqrt(rred) * delta * delta * math.sqrt(delta)


@njit(cache=True, inline="always")
def adhesive_energy(delta, f_adh):
    """Surface (DMT) energy of a contact, -f_adh delta [J] (zero at first touch)."""
    return -f_adh * delta


@njit(cache=True, inline="always")
def regularised_magnitude(threshold, eta, rate):
    """Magnitude of a regularised friction law, min(threshold, eta * rate) (docs/model.md §2.5).

    ``rate`` >= 0 is the size of the relative motion (m/s or rad/s); ``eta`` is
    physical (kg/s or N m s), so the law does not depend on the time step.
    """
    visc = eta * rate
    return visc if visc < threshold else threshold


@njit(cache=True, inline="always")
def friction_factor(threshold, eta, dt, k, rate):
    """A regularised friction law in one step, as magnitude / rate [kg/s or N m s]:
    min(threshold, eta_eff rate) / rate with eta_eff = min(eta, 1/(dt k)).

    A contact whose relative motion u feels -eta u and whose two bodies give
    it the inverse inertia k loses the fraction eta dt k of u in one explicit
    step.  Up to eta dt k = 1 that is the law itself; beyond it the step would
    reverse u (the chatter of a too stiff viscous branch), so the viscosity is
    limited to 1/(dt k), the one that stops the relative motion in one step.
    dt = 0 gives the continuous law.

    k = Z_i w_i + Z_j w_j, where w is a body's part of the contact's inverse
    effective mass (1/m + a^2/I for sliding, 1/I for rolling and twisting) and
    Z its number of contacts: each body lends an equal share of its inertia to
    each of its contacts, so that the viscous couplings of a body remove at
    most its whole relative motion in one step, whatever their number: the
    update is stable at any eta.  docs/physics.md, "The friction update".

    The force (torque) is -factor times the relative velocity (rotation)
    vector.  One division and no division by zero: eta_eff = e / d with
    (e, d) = (1, dt k) when limited and (eta, 1) otherwise, and the branch is
    chosen by comparing e rate with threshold d."""
    limited = eta * dt * k > 1.0
    e = 1.0 if limited else eta
    d = dt * k if limited else 1.0
    viscous = e * rate <= threshold * d
    num = e if viscous else threshold
    return num / (d if viscous else rate)


@njit(cache=True, inline="always")
def sliding_threshold(a, G):
    """Saturated sliding force f_slide = G pi a^2 / 2 [N] (docs/model.md §2.2)."""
    return 0.5 * G * math.pi * a * a


@njit(cache=True, inline="always")
def rolling_threshold(f_adh, xi):
    """Saturated rolling torque D_r = 2 f_adh xi [N m] (docs/model.md §2.3)."""
    return 2.0 * f_adh * xi


@njit(cache=True, inline="always")
def twisting_threshold(a, G):
    """Saturated twisting torque D_t = G a^3 / (3 pi) [N m] (docs/model.md §2.4)."""
    return G * a * a * a / (3.0 * math.pi)


@njit(cache=True, inline="always")
def pair_interaction(dx, dy, dz, vix, viy, viz, vjx, vjy, vjz,
                     wix, wiy, wiz, wjx, wjy, wjz, ri, rj, zmi, zii, zmj, zij, p):
    """Forces and torques of one pair (docs/model.md §2.1-2.4).

    (dx, dy, dz) = x_i - x_j (minimum image) [m]; v, w: velocities [m/s] and
    angular velocities [rad/s] of i and j; ri, rj radii [m]; zmi = Z_i/m_i
    [1/kg] and zii = Z_i/I_i [1/(kg m^2)] (and the same for j) the inertia
    shares of the friction update (:func:`friction_factor`; zero
    for a body held fixed); p the kernel parameter vector.

    Returns a :data:`PairResult` (31 floats, by name and in this order):

    * ``fx, fy, fz, tix, tiy, tiz, tjx, tjy, tjz``: the force on i (the
      force on j is its negative), the torques on i and on j;
    * ``p_normal, p_slide, p_roll, p_twist``: the power dissipated by each
      channel at the given velocities [W] (each >= 0);
    * the dissipative parts, for the exact work bookkeeping of the
      integrator: ``damp_*`` the damping part of the normal force on i,
      ``slide_*`` the sliding force on i, ``slide_ti*``, ``slide_tj*`` the sliding
      torques on i and on j, ``roll_*`` and ``twist_*`` the rolling and the
      twisting torque on i (on j: the negatives).

    All zero when the grains do not overlap.

    Sliding (docs/model.md §2.2): F_t = -min(G pi a^2/2, eta_s |v_t|) v_t/|v_t|, acting
    at the contact point x_c on the line of centres at distance
    a_i = (d^2 + R_i^2 - R_j^2)/(2d) from i, so that the torques
    (x_c - x_i) x F_t and (x_c - x_j) x (-F_t) conserve angular momentum
    exactly; v_t is the tangential part of the relative velocity of the two
    surfaces at x_c, v_c = (v_i - v_j) - (a_i w_i + a_j w_j) x n (the paper's
    lever arms R_i, R_j replaced by a_i, a_j so that the law is strictly
    dissipative; the difference is of order delta/R).
    Rolling (docs/model.md §2.3): w_r = tangential part of (w_i - w_j), torque on i
    -min(D_r, eta_r |w_r|) w_r/|w_r|, opposite on j.  Twisting (docs/model.md §2.4):
    w_tw = normal part of (w_i - w_j), torque -min(D_t, eta_t |w_tw|) w_tw/|w_tw|.
    Each law is taken in one step by :func:`friction_factor` (the continuous
    law for dt = 0).
    """
    d2 = dx * dx + dy * dy + dz * dz
    rsum = ri + rj
    # Branch-free, so that a loop over pairs vectorises: a pair that does not
    # touch gets delta = 0 (so a = 0, no Hertz force, no sliding or twisting
    # threshold) and no adhesion (so no rolling threshold): every output is 0.
    touch = d2 < rsum * rsum
    d = math.sqrt(d2)
    inv_d = 1.0 / d
    nx = dx * inv_d
    ny = dy * inv_d
    nz = dz * inv_d
    delta = rsum - d if touch else 0.0
    rred = ri * rj / rsum
    M = p[P_M]
    G = p[P_G]
    f_adh = adhesion_force(rred, p[P_GAMMA]) if touch else 0.0

    # relative translational velocity and overlap rate
    gx = vix - vjx
    gy = viy - vjy
    gz = viz - vjz
    gn = gx * nx + gy * ny + gz * nz
    delta_dot = -gn
    a = math.sqrt(delta * rred)
    fn, f_el, f_diss = normal_force_a(delta, delta_dot, a, M, p[P_A], f_adh)
    p_normal = f_diss * delta_dot

    # ---- sliding: velocity of the two surfaces at the contact point (docs/model.md §2.2)
    # x_c lies on the line of centres at a_i from i (a_j = d - a_i from j); the
    # relative velocity of the material points there is
    # v_c = (v_i - v_j) - (a_i w_i + a_j w_j) x n.  (The common form has the lever
    # arms R_i, R_j; they differ from a_i, a_j by ~delta/2, and with them the
    # force could face the true contact velocity and do positive work when the
    # surfaces nearly co-move.  With a_i, a_j the law is strictly dissipative
    # and its torques conserve angular momentum exactly; docs/physics.md.)
    ai = (d2 + ri * ri - rj * rj) * 0.5 * inv_d
    aj = d - ai
    sx = ai * wix + aj * wjx
    sy = ai * wiy + aj * wjy
    sz = ai * wiz + aj * wjz
    # (s x n)
    cx = sy * nz - sz * ny
    cy = sz * nx - sx * nz
    cz = sx * ny - sy * nx
    vcx = gx - cx
    vcy = gy - cy
    vcz = gz - cz
    vcn = vcx * nx + vcy * ny + vcz * nz
    vtx = vcx - vcn * nx
    vty = vcy - vcn * ny
    vtz = vcz - vcn * nz
    vt = math.sqrt(vtx * vtx + vty * vty + vtz * vtz)
    # F_t = -fac v_t (zero for v_t = 0, and for a = 0)
    dt = p[P_DT]
    ks = zmi + ai * ai * zii + zmj + aj * aj * zij
    fac = friction_factor(sliding_threshold(a, G), p[P_ETA_S], dt, ks, vt)
    ftx = -fac * vtx
    fty = -fac * vty
    ftz = -fac * vtz
    p_slide = fac * vt * vt  # -F_t . v_c (F_t is tangential)
    # x_c - x_i = -ai n ; x_c - x_j = aj n
    six = -ai * (ny * ftz - nz * fty)
    siy = -ai * (nz * ftx - nx * ftz)
    siz = -ai * (nx * fty - ny * ftx)
    sjx = -aj * (ny * ftz - nz * fty)
    sjy = -aj * (nz * ftx - nx * ftz)
    sjz = -aj * (nx * fty - ny * ftx)

    # ---- rolling and twisting: relative rotation (docs/model.md §2.3, §2.4)
    ox = wix - wjx
    oy = wiy - wjy
    oz = wiz - wjz
    on = ox * nx + oy * ny + oz * nz
    orx = ox - on * nx
    ory = oy - on * ny
    orz = oz - on * nz
    wr = math.sqrt(orx * orx + ory * ory + orz * orz)
    kr = zii + zij
    fac = friction_factor(rolling_threshold(f_adh, p[P_XI]), p[P_ETA_R], dt, kr, wr)
    rx = -fac * orx
    ry = -fac * ory
    rz = -fac * orz
    p_roll = fac * wr * wr
    wt = abs(on)
    fac = friction_factor(twisting_threshold(a, G), p[P_ETA_T], dt, kr, wt)
    qx = -fac * on * nx
    qy = -fac * on * ny
    qz = -fac * on * nz
    p_twist = fac * wt * wt
    fdx = f_diss * nx
    fdy = f_diss * ny
    fdz = f_diss * nz
    return PairResult(fn * nx + ftx, fn * ny + fty, fn * nz + ftz,
                      six + rx + qx, siy + ry + qy, siz + rz + qz,
                      sjx - rx - qx, sjy - ry - qy, sjz - rz - qz,
                      p_normal, p_slide, p_roll, p_twist,
                      fdx, fdy, fdz, ftx, fty, ftz, six, siy, siz, sjx, sjy, sjz,
                      rx, ry, rz, qx, qy, qz)


@njit(cache=True, inline="always")
def pair_potential(d2, ri, rj, p):
    """Elastic and adhesive energy of a pair at squared distance d2 [J] (0, 0 if apart)."""
    rsum = ri + rj
    if d2 >= rsum * rsum:
        return 0.0, 0.0
    delta = rsum - math.sqrt(d2)
    rred = ri * rj / rsum
    return elastic_energy(delta, rred, p[P_M]), adhesive_energy(delta, adhesion_force(rred, p[P_GAMMA]))
