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
(:func:`kick`), so that the energy ledger closes to the integrator's own
(second-order, non-accumulating) error.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from .bundles import ROW_S, ROW_V, ROW_W
from .forces import A_C, A_F, A_T, body_powers, compute_forces
from .neighbors import minimum_image

#: number of work chunks of the parallel kick/drift loops
NCHUNKS = 64

# status codes of advance()
DONE, REBUILD, REBUILD_LARGE, NONFINITE = 0, 1, 2, 3


@njit(cache=True, inline="always")
def _wrap_axis(x, image, i, k, L):
    """Wrap coordinate k of body i into [0, L), counting images (any number of boxes).

    L = 0 is an open direction: nothing is wrapped.  The test sits here, in
    the branch a periodic box takes only when a body crosses a face, so the
    drift of a periodic box is unchanged (an open box takes the branch at
    every drift: ``x >= 0`` or ``x < 0``, and returns)."""
    if L == 0.0:
        return
    if x[i, k] >= L:
        x[i, k] -= L
        image[i, k] += 1
    elif x[i, k] < 0.0:
        x[i, k] += L
        image[i, k] -= 1
    if not (0.0 <= x[i, k] < L) and math.isfinite(x[i, k]):  # moved by more than a box
        sh = math.floor(x[i, k] / L)
        x[i, k] -= sh * L
        image[i, k] += int(sh)
        if x[i, k] >= L:  # round-off of the subtraction
            x[i, k] -= L
            image[i, k] += 1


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
    return _drift_at(x, dt, v[i, 0], v[i, 1], v[i, 2], lx, ly, image, x_ref, small, i)


@njit(cache=True, inline="always")
def _drift_at(x, dt, v0, v1, v2, lx, ly, image, x_ref, small, i):
    """:func:`_drift` with body i's velocity given as values [m/s] (the kick
    pass keeps it in registers: the compiler cannot know that x and v do not
    overlap and would reload it after each store)."""
    x0 = x[i, 0] + dt * v0
    x1 = x[i, 1] + dt * v1
    x2 = x[i, 2] + dt * v2
    x[i, 0] = x0
    x[i, 1] = x1
    x[i, 2] = x2
    if x0 >= lx or x0 < 0.0:
        _wrap_axis(x, image, i, 0, lx)
        x0 = x[i, 0]
    if x1 >= ly or x1 < 0.0:
        _wrap_axis(x, image, i, 1, ly)
        x1 = x[i, 1]
    if not small[i]:
        return 0.0
    dx = minimum_image(x0 - x_ref[i, 0], lx)
    dy = minimum_image(x1 - x_ref[i, 1], ly)
    dz = x2 - x_ref[i, 2]
    return dx * dx + dy * dy + dz * dz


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


@njit(cache=True, inline="always")
def _inertia_shares(R, A, inv_m, inv_I, i):
    """Body i's inertia shares Z/m [1/kg], Z/I [1/(kg m^2)] from its contact
    count Z = A[i, A_C] (at least 1) into its row of R (the columns ROW_S + 1,
    ROW_S + 2), for the friction update of the next force evaluation
    (:func:`granmech.contact.friction_factor`)."""
    c = A[i, A_C]
    z = c if c > 1.0 else 1.0
    R[i, ROW_S + 1] = z * inv_m[i]
    R[i, ROW_S + 2] = z * inv_I[i]


@njit(cache=True, parallel=True, error_model="numpy")
def kick(bodies, step, x_ref, lim2, ws, then_drift):
    """Second half kick; the inertia shares S of the next force evaluation from
    the contact counts C (:func:`_inertia_shares`); with ``then_drift`` also
    the next step's first half kick and drift (one pass over the bodies
    instead of two: same arithmetic).  The power of every dissipation
    channel at the new velocities is booked by the force loop
    (:func:`granmech.engine.forces.compute_forces`).
    Per chunk, into the workspace ``ws``: a non-finite flag in ``bad`` and
    (with ``then_drift``) the displacement maxima in ``dmax`` (see
    :func:`_kick_drift`)."""
    A, inv_m, inv_I, small, image, R = bodies.A, bodies.inv_m, bodies.inv_I, bodies.small, bodies.image, bodies.rows
    dt, gz, lx, ly = step.dt, step.gz, step.lx, step.ly
    dmax, bad = ws.dmax, ws.bad
    n = R.shape[0]
    nchunks = bad.shape[0]
    h = 0.5 * dt
    for c in prange(nchunks):
        lo = c * n // nchunks
        hi = (c + 1) * n // nchunks
        fin = 0.0
        dm = 0.0
        em = -np.inf
        for i in range(lo, hi):
            # every input into a local first: the compiler cannot know that
            # v, A, ... do not overlap and would reload them after each store.
            # The arithmetic is that of _half_kick, term for term.
            im = inv_m[i]
            ii = inv_I[i]
            _inertia_shares(R, A, inv_m, inv_I, i)
            g = h * gz if im > 0.0 else 0.0
            dv0 = h * A[i, A_F] * im
            dv1 = h * A[i, A_F + 1] * im
            dv2 = h * A[i, A_F + 2] * im
            dw0 = h * A[i, A_T] * ii
            dw1 = h * A[i, A_T + 1] * ii
            dw2 = h * A[i, A_T + 2] * ii
            v0 = R[i, ROW_V] + dv0
            v1 = R[i, ROW_V + 1] + dv1
            v2 = R[i, ROW_V + 2] + dv2 + g
            w0 = R[i, ROW_W] + dw0
            w1 = R[i, ROW_W + 1] + dw1
            w2 = R[i, ROW_W + 2] + dw2
            # non-finite values propagate through the sum (checked per chunk)
            fin += v0 + v1 + v2 + w0 + w1 + w2
            if then_drift:          # the next step's first half kick: the same forces
                v0 = v0 + dv0
                v1 = v1 + dv1
                v2 = v2 + dv2 + g
                w0 = w0 + dw0
                w1 = w1 + dw1
                w2 = w2 + dw2
            R[i, ROW_V] = v0
            R[i, ROW_V + 1] = v1
            R[i, ROW_V + 2] = v2
            R[i, ROW_W] = w0
            R[i, ROW_W + 1] = w1
            R[i, ROW_W + 2] = w2
            if then_drift:
                # the row's first three columns are the position (ROW_X = 0)
                d2 = _drift_at(R, dt, v0, v1, v2, lx, ly, image, x_ref, small, i)
                e = d2 - lim2[i]
                if d2 > dm:
                    dm = d2
                if e > em:
                    em = e
        bad[c] = 0 if math.isfinite(fin) else 1
        dmax[c, 0] = dm
        dmax[c, 1] = em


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
                w[i, 1] + q * A[i, A_T + 1] * inv_I[i], w[i, 2] + q * A[i, A_T + 2] * inv_I[i])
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
    arguments as for :func:`advance`).

    Returns True when a velocity became non-finite."""
    compute_forces(bodies, step, p, lists, large, ws.acc, not then_drift)
    kick(bodies, step, x_ref, lim2, ws, then_drift)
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

