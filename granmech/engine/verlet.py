"""The velocity-Verlet update of one chunk of bodies: the second half kick with the
new forces, the inertia shares of the next force evaluation and, between two
steps, the next step's first half kick and drift (docs/model.md §2.6).

The force ranges (:func:`granmech.engine.forces.compute_forces`) call
:func:`kick_chunk` on their own chunks as soon as their forces are complete,
and book the energy ledger's powers at the full-step velocities the kick
computes; :func:`granmech.engine.kick.kick` runs it over all chunks as a
pass of its own.  Either way a body's arithmetic is the same, term for term.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .bundles import A_C, A_F, A_T, N_LEDGER, ROW_S, ROW_V, ROW_W, S_ROLL, S_STORQUE
from .neighbors import minimum_image

#: the unsigned index type of the kick and the force loop: numba then leaves out
#: its negative-index wraparound (a compare and a select) at every access
U = np.uint64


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
def drift_at(x, dt, v0, v1, v2, lx, ly, image, x_ref, small, i):
    """:func:`granmech.engine.kick._drift` with body i's velocity given as values
    [m/s] (the kick keeps it in registers: the compiler cannot know that x and v
    do not overlap and would reload it after each store)."""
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


@njit(cache=True, inline="always")
def _inertia_shares(R, A, inv_m, inv_I, i, a):
    """Body i's inertia shares Z/m [1/kg], Z/I [1/(kg m^2)] from its contact
    count Z = A[a, A_C] (at least 1) into its row of R (the columns ROW_S + 1,
    ROW_S + 2), for the friction update of the next force evaluation
    (:func:`granmech.contact.friction_factor`)."""
    c = A[a, A_C]
    z = c if c > 1.0 else 1.0
    R[i, ROW_S + 1] = z * inv_m[i]
    R[i, ROW_S + 2] = z * inv_I[i]


@njit(cache=True, inline="always")
def has_ledger(D):
    """Whether D (a body's or a range's dissipative parts) has the ledger's columns."""
    return D.shape[1] == N_LEDGER


@njit(cache=True, inline="always")
def body_powers(A, D, a, d, v0, v1, v2, w0, w1, w2, st, rl):
    """Power [W] of body i's dissipative forces per channel at velocity v, spin w:
    (normal, sliding, rolling, twisting), each -D . (v or w) with D its
    dissipative parts in row d of D: the damping and the sliding force in
    columns 0:3 and 3:6, the sliding torque from column st, the rolling torque
    from column rl (:data:`~granmech.engine.bundles.D_STORQUE`, ``D_ROLL`` for
    :attr:`granmech.engine.Simulation.D`, ``S_STORQUE``, ``S_ROLL`` for the
    force loop's sums); the twisting torque is T - (sliding + rolling torque),
    T the body's torque A[a, A_T:A_T+3]."""
    pn = -(D[d, 0] * v0 + D[d, 1] * v1 + D[d, 2] * v2)
    ps = -(D[d, 3] * v0 + D[d, 4] * v1 + D[d, 5] * v2
           + D[d, st] * w0 + D[d, st + 1] * w1 + D[d, st + 2] * w2)
    pr = -(D[d, rl] * w0 + D[d, rl + 1] * w1 + D[d, rl + 2] * w2)
    pt = -((A[a, A_T] - D[d, st] - D[d, rl]) * w0 + (A[a, A_T + 1] - D[d, st + 1] - D[d, rl + 1]) * w1
           + (A[a, A_T + 2] - D[d, st + 2] - D[d, rl + 2]) * w2)
    return pn, ps, pr, pt


@njit(cache=True, inline="always")
def kick_chunk(bodies, step, second_kick, dmax, bad, c, Ar, Dr, lo, acc):
    """Second half kick of the bodies of chunk c (of ``bad.shape[0]`` equal
    chunks) with the forces and torques in Ar (the accumulator rows of the
    bodies from lo on: ``bodies.A`` with lo = 0, or a force range's own); their inertia shares
    S of the next force evaluation from the contact counts
    (:func:`_inertia_shares`); with ``second_kick.then_drift`` also the next
    step's first half kick and drift (one pass over the bodies instead of
    two: the same arithmetic).

    With the ledger (Dr has its N_LEDGER columns: the dissipative parts of
    the bodies from lo on, in the force loop's order S_DAMP ...), the powers
    of the small bodies at the full-step velocities v_{n+1} the kick computes
    (:func:`body_powers`), summed in body order into acc[c] (zeros without
    the ledger).

    Into the workspace's arrays (:data:`~granmech.engine.bundles.Workspace`;
    passed as arrays: stores into a bundle's array in a parallel loop can be
    lost, numba issue #7135, and were here with numba 0.68): the
    chunk's non-finite flag ``bad[c]`` and (with ``then_drift``) its
    displacement maxima ``dmax[c]``: the largest squared displacement d^2
    [m^2] of a small body since the list build (``second_kick.x_ref``) and the
    largest d^2 - lim2 (> 0 when a body moved beyond its half skin,
    ``second_kick.lim2`` [m^2])."""
    A, inv_m, inv_I, small, image, R = Ar, bodies.inv_m, bodies.inv_I, bodies.small, bodies.image, bodies.rows
    dt, gz, lx, ly = step.dt, step.gz, step.lx, step.ly
    then_drift, x_ref, lim2 = second_kick.then_drift, second_kick.x_ref, second_kick.lim2
    n = R.shape[0]
    nchunks = bad.shape[0]
    h = 0.5 * dt
    start = U(c * n // nchunks)
    end = U((c + 1) * n // nchunks)
    ulo = U(lo)
    fin = 0.0
    dm = 0.0
    em = -np.inf
    pn = 0.0
    ps = 0.0
    pr = 0.0
    pt = 0.0
    for i in range(start, end):
        # every input into a local first: the compiler cannot know that
        # R, A, ... do not overlap and would reload them after each store
        im = inv_m[i]
        ii = inv_I[i]
        a = i - ulo
        _inertia_shares(R, A, inv_m, inv_I, i, a)
        g = h * gz if im > 0.0 else 0.0
        dv0 = h * A[a, A_F] * im
        dv1 = h * A[a, A_F + 1] * im
        dv2 = h * A[a, A_F + 2] * im
        dw0 = h * A[a, A_T] * ii
        dw1 = h * A[a, A_T + 1] * ii
        dw2 = h * A[a, A_T + 2] * ii
        v0 = R[i, ROW_V] + dv0
        v1 = R[i, ROW_V + 1] + dv1
        v2 = R[i, ROW_V + 2] + dv2 + g
        w0 = R[i, ROW_W] + dw0
        w1 = R[i, ROW_W + 1] + dw1
        w2 = R[i, ROW_W + 2] + dw2
        if has_ledger(Dr) and small[i]:
            qn, qs, qr, qt = body_powers(A, Dr, a, a, v0, v1, v2, w0, w1, w2, S_STORQUE, S_ROLL)
            pn += qn
            ps += qs
            pr += qr
            pt += qt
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
            d2 = drift_at(R, dt, v0, v1, v2, lx, ly, image, x_ref, small, i)
            e2 = d2 - lim2[i]
            if d2 > dm:
                dm = d2
            if e2 > em:
                em = e2
    bad[c] = 0 if math.isfinite(fin) else 1
    dmax[c, 0] = dm
    dmax[c, 1] = em
    acc[c, 0] = pn
    acc[c, 1] = ps
    acc[c, 2] = pr
    acc[c, 3] = pt
