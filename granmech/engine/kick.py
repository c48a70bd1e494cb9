"""Half kicks, drift and the booked power of each dissipation channel; the compiled
stepping loop :func:`advance` (docs/model.md §2.6).

One step (solid spheres, no orientation needed)::

    v  += dt/2 F/m ,  w += dt/2 T/I          (half kick with the old forces)
    x  += dt v                               (drift; x, y wrapped, images counted,
                                              where the box is periodic)
    F, T = forces(x, v, w)                   (pair law at the half-step velocities)
    v  += dt/2 F/m ,  w += dt/2 T/I          (second half kick)

The work of every dissipation channel is accumulated as dt D_{n+1} . v_{n+1}:
exactly the kinetic energy the dissipative forces remove in the scheme
(:func:`granmech.engine.forces._kicked_powers`), so that the energy ledger
closes to the integrator's own (second-order, non-accumulating) error.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .bundles import A_F, A_T, D_ROLL, D_STORQUE, SecondKick
from .forces import compute_forces
from .neighbors import minimum_image
from .verlet import body_powers, drift_at, kick_chunk

# status codes of advance()
DONE, REBUILD, REBUILD_LARGE, NONFINITE = 0, 1, 2, 3


@njit(cache=True, inline="always")
def _half_kick(v, w, A, inv_m, inv_I, h, gz, i):
    """v += h F/m (+ h g for free bodies), w += h T/I for body i (F, T: its row of
    the accumulator A)."""
    for k in range(3):
        v[i, k] += h * A[i, A_F + k] * inv_m[i]
        w[i, k] += h * A[i, A_T + k] * inv_I[i]
    if inv_m[i] > 0.0:
        v[i, 2] += h * gz


@njit(cache=True, inline="always")
def _drift(x, v, dt, lx, ly, image, x_ref, small, i):
    """x += dt v for body i (x, y wrapped where the periods lx, ly are not 0);
    its squared displacement since the last list build (0 for large bodies)."""
    return drift_at(x, dt, v[i, 0], v[i, 1], v[i, 2], lx, ly, image, x_ref, small, i)


@njit(cache=True, parallel=True, error_model="numpy")
def _kick_drift(x, v, w, A, inv_m, inv_I, dt, gz, lx, ly, image, x_ref, lim2, small, dmax):
    """First half kick and drift; per chunk the largest squared displacement d^2
    of the small bodies since the list build (dmax[c, 0]) and the largest
    d^2 - lim2 (dmax[c, 1], > 0 when a body moved beyond its half skin)."""
    n = x.shape[0]
    nchunks = dmax.shape[0]
    h = 0.5 * dt
    for c in prange(nchunks):
        lo = c * n // nchunks
        hi = (c + 1) * n // nchunks
        dm = 0.0
        em = -np.inf
        for i in range(lo, hi):
            _half_kick(v, w, A, inv_m, inv_I, h, gz, i)
            d2 = _drift(x, v, dt, lx, ly, image, x_ref, small, i)
            e = d2 - lim2[i]
            if d2 > dm:
                dm = d2
            if e > em:
                em = e
        dmax[c, 0] = dm
        dmax[c, 1] = em


@njit(cache=True, parallel=True, error_model="numpy")
def kick(bodies, step, second_kick, ws):
    """The second half kick of every chunk as a pass of its own
    (:func:`granmech.engine.verlet.kick_chunk`, booking no powers; the
    stepping loop has the force ranges make it instead, see :func:`force_kick`)."""
    dmax, bad = ws.dmax, ws.bad
    nothing = np.zeros((0, 0))
    dropped = np.empty_like(ws.acc)
    for c in prange(bad.shape[0]):
        kick_chunk(bodies, step, second_kick, dmax, bad, c, bodies.A, nothing, 0, dropped)


@njit(cache=True, parallel=True, error_model="numpy")
def half_interval_powers(v, w, A, D, inv_m, inv_I, dt, gz, acc):
    """Mean dissipated power [W] per channel over the half step (n, n+1/2) ahead.

    The kick from v_n to v_{n+1/2} is linear in time, so the mean velocity over
    it is v_n + dt/4 (F/m + g); F, T from the accumulator A, the dissipative
    parts from D; per chunk into acc."""
    n = v.shape[0]
    nchunks = acc.shape[0]
    q = 0.25 * dt
    for c in prange(nchunks):
        lo = c * n // nchunks
        hi = (c + 1) * n // nchunks
        pn = 0.0
        ps = 0.0
        pr = 0.0
        pt = 0.0
        for i in range(lo, hi):
            g3 = q * gz if inv_m[i] > 0.0 else 0.0
            a, b, e, g = body_powers(
                A, D, i, i, v[i, 0] + q * A[i, A_F] * inv_m[i], v[i, 1] + q * A[i, A_F + 1] * inv_m[i],
                v[i, 2] + q * A[i, A_F + 2] * inv_m[i] + g3, w[i, 0] + q * A[i, A_T] * inv_I[i],
                w[i, 1] + q * A[i, A_T + 1] * inv_I[i], w[i, 2] + q * A[i, A_T + 2] * inv_I[i],
                D_STORQUE, D_ROLL)
            pn += a
            ps += b
            pr += e
            pt += g
        acc[c, 0] = pn
        acc[c, 1] = ps
        acc[c, 2] = pr
        acc[c, 3] = pt


@njit(cache=True, error_model="numpy")
def _large_displacement(x, large_ids, large_x_ref, lx, ly):
    dm = 0.0
    for b in range(large_ids.shape[0]):
        i = large_ids[b]
        dx = minimum_image(x[i, 0] - large_x_ref[b, 0], lx)
        dy = minimum_image(x[i, 1] - large_x_ref[b, 1], ly)
        dz = x[i, 2] - large_x_ref[b, 2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz)
        if d > dm:
            dm = d
    return dm


@njit(cache=True, error_model="numpy")
def force_kick(bodies, step, p, lists, x_ref, lim2, large, ws, then_drift):
    """Second half of a step: forces at the new positions, half kick, work per
    channel; with ``then_drift`` also the next step's kick and drift (the
    arguments as for :func:`advance`).  Each force range kicks its bodies as
    soon as their forces are complete (:func:`granmech.engine.forces.compute_forces`).

    Returns True when a velocity became non-finite."""
    compute_forces(bodies, step, p, lists, large, ws, not then_drift,
                   SecondKick(True, then_drift, x_ref, lim2))
    work, acc, bad, dt = ws.work, ws.acc, ws.bad, step.dt
    for k in range(work.shape[0]):
        tot = 0.0
        for c in range(acc.shape[0]):
            tot += acc[c, k]
        work[k] += dt * tot
    for c in range(bad.shape[0]):
        if bad[c]:
            return True
    return False


@njit(cache=True, error_model="numpy")
def _must_rebuild(x, dmax, large_ids, large_x_ref, lx, ly, skin_large, d_small_at_large_build):
    """DONE, REBUILD or REBUILD_LARGE after a drift (see :func:`advance`):
    REBUILD when a small body moved more than its half skin since the build."""
    d2 = 0.0
    for c in range(dmax.shape[0]):
        if dmax[c, 1] > 0.0:
            return REBUILD
        if dmax[c, 0] > d2:
            d2 = dmax[c, 0]
    if large_ids.shape[0] > 0:
        dl = _large_displacement(x, large_ids, large_x_ref, lx, ly)
        if dl + math.sqrt(d2) + d_small_at_large_build > skin_large:
            return REBUILD_LARGE
    return DONE


@njit(cache=True, error_model="numpy")
def advance(nsteps, bodies, step, p, lists, x_ref, lim2, large, ws):
    """Run up to ``nsteps`` velocity-Verlet steps; stop when a list must be rebuilt.

    bodies, step, lists, large, ws : the bundles of :mod:`granmech.engine.bundles`
        (``ws.work`` (4,) accumulates the dissipated work per channel [J])
    p : the kernel parameter vector; x_ref, lim2 : the list positions [m] and the
        squared half skins [m^2] of the last build

    Returns ``(steps_done, status)``:

    * DONE: all steps taken;
    * REBUILD / REBUILD_LARGE: after ``steps_done`` full steps, the next step's
      kick and drift have been made and moved a small body k more than its half
      skin sqrt(lim2[k]) from its list position (or a large body out of its list's reach); the
      caller rebuilds the list and completes the step with :func:`force_kick`
      (``then_drift`` False).
      Forces are therefore never evaluated on a stale list;
    * NONFINITE: a velocity became NaN or infinite.

    The second half kick of a step and the first of the next use the same
    forces; they are made in one pass with the drift (:func:`kick`).
    """
    x, v, w, A = bodies.x, bodies.v, bodies.w, bodies.A
    inv_m, inv_I, small, image = bodies.inv_m, bodies.inv_I, bodies.small, bodies.image
    dt, gz, lx, ly, skin_large, d_small_at_large_build = step
    dmax = ws.dmax
    if nsteps <= 0:
        return 0, DONE
    _kick_drift(x, v, w, A, inv_m, inv_I, dt, gz, lx, ly, image, x_ref, lim2, small, dmax)
    for s in range(nsteps):
        status = _must_rebuild(x, dmax, large.ids, large.x_ref, lx, ly, skin_large,
                               d_small_at_large_build)
        if status != DONE:
            return s, status
        last = s == nsteps - 1
        if force_kick(bodies, step, p, lists, x_ref, lim2, large, ws, not last):
            return s + 1, NONFINITE
    return nsteps, DONE

