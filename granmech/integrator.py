"""Velocity Verlet for translation and rotation, on the neighbour lists (docs/model.md §2.6).

One step (solid spheres, no orientation needed):

    v  += dt/2 F/m ,  w += dt/2 T/I          (half kick with the old forces)
    x  += dt v                               (drift; x, y wrapped, images counted)
    F, T = forces(x, v, w)                   (pair law at the half-step velocities)
    v  += dt/2 F/m ,  w += dt/2 T/I          (second half kick)

The velocity-dependent terms are evaluated with the half-step velocities, as
LAMMPS' ``fix nve/sphere`` does.  Pair forces are equal and opposite by
construction, so the total momentum is conserved to round-off.  The work of
every dissipation channel is accumulated as dt D_{n+1} . v_{n+1}, the
dissipative generalised forces of step n+1 (computed with v_{n+1/2}) times the
full-step velocities: exactly the kinetic energy they remove in the scheme
(see :func:`_kick`), so that the energy ledger closes to the integrator's own
(second-order, non-accumulating) error.

The whole inner loop -- kicks, drift, forces, displacement check for the
Verlet list -- is compiled (:func:`advance`); Python only rebuilds lists and
samples output between calls.  The force loop runs over a fixed number of
ranges of bodies (``FORCE_CHUNKS``) on a half list, each writing only its own
bodies, the pairs between ranges being added in a fixed order afterwards, so
the result is bit-identical whatever the number of threads.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit, prange

from .contact import N_CHANNELS, N_PAIR_RESULTS, pair_interaction, pair_potential, params_in_registers
from .material import Material, ParameterError
from .neighbors import NeighborList, closer_than, minimum_image
from .state import ARRAY_FIELDS, State
from .timestep import V_MAX_DEFAULT, check_timestep, default_timestep

#: reorder the bodies in cell order at every SORT_EVERY-th list build
SORT_EVERY = 8
#: dissipative components per body kept for the energy ledger (see :func:`_add_i`)
N_LEDGER = 12
#: default Verlet skin, in grain radii (of the grains near motion: see Simulation)
SKIN_R = 0.4
#: default skin of the grains away from any motion, in grain radii (see Simulation)
QUIET_SKIN_R = 0.02
#: each list build places the moving grains up to LIST_LEAD x their half skin
#: ahead on their paths (see :func:`granmech.neighbors._lead_positions`): on the
#: benchmark impact 17 instead of 28 builds in 2000 steps
LIST_LEAD = 0.75
#: number of work chunks of the parallel kick/drift loops
NCHUNKS = 64
#: number of body ranges of the force loop (fixed, so that results do not depend
#: on the number of threads; more ranges = more cross-range pairs)
FORCE_CHUNKS = 16

# status codes of advance()
DONE, REBUILD, REBUILD_LARGE, NONFINITE = 0, 1, 2, 3


@njit(cache=True, inline="always")
def _touching(x, radius, i, j, lx, ly):
    """Whether bodies i and j overlap."""
    return closer_than(x, i, j, radius[i] + radius[j], lx, ly)


#: pairs per block of the vectorised force loop (a literal size: the compiler
#: then proves that the rows of the block buffer do not overlap)
BLK = 64
#: rows of the block buffer: inputs (separation 3, velocities 6, spins 6,
#: radii 2, inertia shares 4) and the pair's results used by the integrator
#: (NRES, see _add_i)
NIN = 21
NRES = N_PAIR_RESULTS
NROW = NIN + NRES


@njit(cache=True, inline="always")
def _gather(buf, k, x, v, w, S, i, j, lx, ly):
    """Inputs of pair (i, j) into column k of the block buffer; 1 if the two
    bodies overlap, else 0.  S (N, 3) holds each body's radius [m] and its
    inertia shares Z/m [1/kg], Z/I [1/(kg m^2)] of the friction update
    (one row: the three values share a cache line)."""
    dx = minimum_image(x[i, 0] - x[j, 0], lx)
    dy = minimum_image(x[i, 1] - x[j, 1], ly)
    dz = x[i, 2] - x[j, 2]
    ri = S[i, 0]
    rj = S[j, 0]
    buf[0 * BLK + k] = dx
    buf[1 * BLK + k] = dy
    buf[2 * BLK + k] = dz
    for m in range(3):
        buf[(3 + m) * BLK + k] = v[i, m]
        buf[(6 + m) * BLK + k] = v[j, m]
        buf[(9 + m) * BLK + k] = w[i, m]
        buf[(12 + m) * BLK + k] = w[j, m]
    buf[15 * BLK + k] = ri
    buf[16 * BLK + k] = rj
    buf[17 * BLK + k] = S[i, 1]
    buf[18 * BLK + k] = S[i, 2]
    buf[19 * BLK + k] = S[j, 1]
    buf[20 * BLK + k] = S[j, 2]
    rs = ri + rj
    return 1 if dx * dx + dy * dy + dz * dz < rs * rs else 0


@njit(cache=True, error_model="numpy")
def _pair_block(buf, p):
    """The pair law on the BLK columns of the block buffer (a vectorised loop).

    :func:`granmech.contact.pair_interaction` is branch-free, so the compiler
    evaluates BLK pairs in SIMD lanes; columns beyond the filled ones hold
    stale inputs whose results are never used.  Two things keep the loop
    vectorisable (a test reads the compiled code): the parameters are copied
    into registers first (:func:`granmech.contact.params_in_registers`: the
    compiler cannot prove that p and buf do not overlap), and the numpy error model
    (the Python one turns each division into a branch raising
    ZeroDivisionError).

    A called function, not inlined, so that its six call sites share one
    compiled copy of the vectorised pair law (a cold compile takes half as long).
    """
    q = params_in_registers(p)
    for k in range(BLK):
        r = pair_interaction(buf[0 * BLK + k], buf[1 * BLK + k], buf[2 * BLK + k],
                             buf[3 * BLK + k], buf[4 * BLK + k], buf[5 * BLK + k],
                             buf[6 * BLK + k], buf[7 * BLK + k], buf[8 * BLK + k],
                             buf[9 * BLK + k], buf[10 * BLK + k], buf[11 * BLK + k],
                             buf[12 * BLK + k], buf[13 * BLK + k], buf[14 * BLK + k],
                             buf[15 * BLK + k], buf[16 * BLK + k], buf[17 * BLK + k],
                             buf[18 * BLK + k], buf[19 * BLK + k], buf[20 * BLK + k], q)
        # one store per result, indices literal (a loop over a tuple would not vectorise)
        buf[(NIN + 0) * BLK + k] = r[0]
        buf[(NIN + 1) * BLK + k] = r[1]
        buf[(NIN + 2) * BLK + k] = r[2]
        buf[(NIN + 3) * BLK + k] = r[3]
        buf[(NIN + 4) * BLK + k] = r[4]
        buf[(NIN + 5) * BLK + k] = r[5]
        buf[(NIN + 6) * BLK + k] = r[6]
        buf[(NIN + 7) * BLK + k] = r[7]
        buf[(NIN + 8) * BLK + k] = r[8]
        buf[(NIN + 9) * BLK + k] = r[13]
        buf[(NIN + 10) * BLK + k] = r[14]
        buf[(NIN + 11) * BLK + k] = r[15]
        buf[(NIN + 12) * BLK + k] = r[16]
        buf[(NIN + 13) * BLK + k] = r[17]
        buf[(NIN + 14) * BLK + k] = r[18]
        buf[(NIN + 15) * BLK + k] = r[19]
        buf[(NIN + 16) * BLK + k] = r[20]
        buf[(NIN + 17) * BLK + k] = r[21]
        buf[(NIN + 18) * BLK + k] = r[22]
        buf[(NIN + 19) * BLK + k] = r[23]
        buf[(NIN + 20) * BLK + k] = r[24]
        buf[(NIN + 21) * BLK + k] = r[25]
        buf[(NIN + 22) * BLK + k] = r[26]
        buf[(NIN + 23) * BLK + k] = r[27]


@njit(cache=True, inline="always")
def _add_i(F, T, D, C, i, r, k, sm, sk):
    """Add body i's share of pair k's results r[m * sm + k * sk], m < NRES.

    The results (from :func:`granmech.contact.pair_interaction`) are: force on i
    [0:3], torques on i [3:6] and on j [6:9], then the dissipative parts --
    normal damping force on i [9:12], sliding force on i [12:15], sliding
    torques on i [15:18] and on j [18:21], rolling torque on i [21:24] (on j
    its negative).  C (N,) counts the body's contacts.  D (N, 12) collects
    them per body: normal damping force [0:3], sliding force [3:6], sliding
    torque [6:9], rolling torque [9:12].
    The twisting torque is not stored: the normal force is central, so the
    torque is the sum of the sliding, rolling and twisting torques, and the
    twisting torque of a body is T - D[6:9] - D[9:12] (:func:`_body_powers`).
    With the ledger off D is (N, 0) and is left alone."""
    C[i] += 1.0
    for m in range(3):
        F[i, m] += r[m * sm + k * sk]
        T[i, m] += r[(3 + m) * sm + k * sk]
    if D.shape[1] == 0:
        return
    for m in range(3):
        D[i, m] += r[(9 + m) * sm + k * sk]
        D[i, 3 + m] += r[(12 + m) * sm + k * sk]
        D[i, 6 + m] += r[(15 + m) * sm + k * sk]
        D[i, 9 + m] += r[(21 + m) * sm + k * sk]


@njit(cache=True, inline="always")
def _add_j(F, T, D, C, j, r, k, sm, sk):
    """Add the partner j's share of a pair's results (see :func:`_add_i`)."""
    C[j] += 1.0
    for m in range(3):
        F[j, m] -= r[m * sm + k * sk]
        T[j, m] += r[(6 + m) * sm + k * sk]
    if D.shape[1] == 0:
        return
    for m in range(3):
        D[j, m] -= r[(9 + m) * sm + k * sk]
        D[j, 3 + m] -= r[(12 + m) * sm + k * sk]
        D[j, 6 + m] += r[(18 + m) * sm + k * sk]
        D[j, 9 + m] -= r[(21 + m) * sm + k * sk]


@njit(cache=True, inline="always")
def _flush(buf, bi, bj, nb, p, F, T, D, C):
    """Evaluate the block and add its first nb pairs (bi[k], bj[k]) to both bodies."""
    _pair_block(buf, p)
    res = buf[NIN * BLK:]
    for k in range(nb):
        _add_i(F, T, D, C, bi[k], res, k, BLK, 1)
        _add_j(F, T, D, C, bj[k], res, k, BLK, 1)


@njit(cache=True, inline="always")
def _push(buf, bi, bj, nb, x, v, w, S, i, j, lx, ly, p, F, T, D, C):
    """Gather pair (i, j) into column nb of the block; the new fill: nb + 1 if
    the bodies overlap, else nb (the column is overwritten next, no branch).
    A full block is evaluated and added (fill 0)."""
    t = _gather(buf, nb, x, v, w, S, i, j, lx, ly)
    bi[nb] = i
    bj[nb] = j
    nb += t
    if nb == BLK:
        _flush(buf, bi, bj, nb, p, F, T, D, C)
        return 0
    return nb


@njit(cache=True, inline="always")
def _pairs_in_blocks(x, v, w, S, pi, pj, k0, k1, lx, ly, p, F, T, D, C, buf, bi, bj):
    """Add the pairs (pi[k], pj[k]), k0 <= k < k1, that overlap to both bodies.

    Every pair is gathered into the next free column of the block buffer,
    which only advances when the pair overlaps (no branch: the list holds
    about 1/4 of pairs in the skin, which are then overwritten); full blocks
    of BLK overlapping pairs are evaluated in SIMD lanes and added in order."""
    nb = 0
    for k in range(k0, k1):
        nb = _push(buf, bi, bj, nb, x, v, w, S, pi[k], pj[k], lx, ly, p, F, T, D, C)
    if nb > 0:
        _flush(buf, bi, bj, nb, p, F, T, D, C)


@njit(cache=True, inline="always")
def _one_side_in_blocks(x, v, w, S, pi, pj, order, q0, q1, j_side, lx, ly, p, F, T, D,
                        C, buf, bi):
    """Add one body's share of the cross-range pairs that overlap: pairs
    k = q (i's share) or k = order[q] (j's share, ``j_side``), q0 <= q < q1,
    each evaluated as (pi[k], pj[k]) -- the same inputs from either side, so
    the same results -- BLK at a time, added in order."""
    nb = 0
    for q in range(q0, q1):
        k = order[q] if j_side else q
        i = pi[k]
        j = pj[k]
        t = _gather(buf, nb, x, v, w, S, i, j, lx, ly)
        bi[nb] = j if j_side else i
        nb += t
        if nb == BLK or (q == q1 - 1 and nb > 0):
            _pair_block(buf, p)
            res = buf[NIN * BLK:]
            for kk in range(nb):
                if j_side:
                    _add_j(F, T, D, C, bi[kk], res, kk, BLK, 1)
                else:
                    _add_i(F, T, D, C, bi[kk], res, kk, BLK, 1)
            nb = 0


@njit(cache=True, parallel=True, error_model="numpy")
def compute_forces(x, v, w, S, lists, lx, ly, p, F, T, D, C):
    """Forces F, torques T [N, N m], dissipative parts D and contact counts C of
    all small-small pairs (S: the inertia shares, see :func:`_gather`).

    ``lists`` is :meth:`granmech.neighbors.NeighborList.kernel_lists`.  The
    listed pairs that overlap are evaluated BLK at a time in SIMD lanes.

    One parallel region over the body ranges: each range zeroes its bodies'
    F, T, D and C (here rather than in the kick pass after their last use: the
    kick then only reads them, and their lines are written back once per
    step instead of twice -- with the ledger 1-5 % faster, interleaved),
    adds the pairs inside it to both bodies, then i's share of the
    cross-range pairs listed in its rows, then j's share of the cross-range
    pairs whose j it holds (in list order).  A cross-range pair is thus
    evaluated twice, once by each range, from the same inputs; no range
    writes to another's bodies, and every body's sum is taken in a fixed
    order: the result is bit-identical whatever the number of threads.
    """
    own_i, own_j, own_start, cross_i, cross_j, cross_i_start, cross_by_j, cross_j_start = lists
    n = x.shape[0]
    nchunks = own_start.shape[0] - 1
    for c in prange(nchunks):
        lo = c * n // nchunks
        hi = (c + 1) * n // nchunks
        for i in range(lo, hi):
            _zero_body(F, T, D, C, i)
        buf = np.zeros(NROW * BLK)
        bi = np.empty(BLK, np.int32)
        bj = np.empty(BLK, np.int32)
        _pairs_in_blocks(x, v, w, S, own_i, own_j, own_start[c], own_start[c + 1],
                         lx, ly, p, F, T, D, C, buf, bi, bj)
        _one_side_in_blocks(x, v, w, S, cross_i, cross_j, cross_by_j, cross_i_start[c],
                            cross_i_start[c + 1], False, lx, ly, p, F, T, D, C, buf, bi)
        _one_side_in_blocks(x, v, w, S, cross_i, cross_j, cross_by_j, cross_j_start[c],
                            cross_j_start[c + 1], True, lx, ly, p, F, T, D, C, buf, bi)


@njit(cache=True, error_model="numpy")
def add_large_forces(x, v, w, S, large_ids, large_start, large_index, lx, ly, p, F, T, D, C):
    """Add the pairs of the large bodies (serial, fixed order)."""
    buf = np.zeros(NROW * BLK)
    bi = np.empty(BLK, np.int32)
    bj = np.empty(BLK, np.int32)
    nb = 0
    for b in range(large_ids.shape[0]):
        i = large_ids[b]
        for q in range(large_start[b], large_start[b + 1]):
            nb = _push(buf, bi, bj, nb, x, v, w, S, i, large_index[q], lx, ly, p, F, T, D, C)
    if nb > 0:
        _flush(buf, bi, bj, nb, p, F, T, D, C)


@njit(cache=True, inline="always")
def _wrap_axis(x, image, i, k, L):
    """Wrap coordinate k of body i into [0, L), counting images (any number of boxes)."""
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
def _zero_body(F, T, D, C, i):
    """F, T, D and C of body i set to zero."""
    C[i] = 0.0
    for m in range(3):
        F[i, m] = 0.0
        T[i, m] = 0.0
    if D.shape[1] != 0:
        for m in range(N_LEDGER):   # a literal count: the stores are unrolled
            D[i, m] = 0.0


@njit(cache=True, inline="always")
def _half_kick(v, w, F, T, inv_m, inv_I, h, gz, i):
    """v += h F/m (+ h g for free bodies), w += h T/I for body i."""
    for k in range(3):
        v[i, k] += h * F[i, k] * inv_m[i]
        w[i, k] += h * T[i, k] * inv_I[i]
    if inv_m[i] > 0.0:
        v[i, 2] += h * gz


@njit(cache=True, inline="always")
def _drift(x, v, dt, lx, ly, image, x_ref, small, i):
    """x += dt v for body i (x, y wrapped); its squared displacement since the
    last list build (0 for large bodies)."""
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
def _kick_drift(x, v, w, F, T, D, inv_m, inv_I, dt, gz, lx, ly, image, x_ref, lim2, small, dmax):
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
            _half_kick(v, w, F, T, inv_m, inv_I, h, gz, i)
            d2 = _drift(x, v, dt, lx, ly, image, x_ref, small, i)
            e = d2 - lim2[i]
            if d2 > dm:
                dm = d2
            if e > em:
                em = e
        dmax[c, 0] = dm
        dmax[c, 1] = em


@njit(cache=True, inline="always")
def _inertia_shares(S, C, inv_m, inv_I, i):
    """Body i's inertia shares Z/m [1/kg], Z/I [1/(kg m^2)] from its contact
    count Z = C[i] (at least 1), for the friction update of the next
    force evaluation (:func:`granmech.contact.friction_factor`)."""
    z = C[i] if C[i] > 1.0 else 1.0
    S[i, 1] = z * inv_m[i]
    S[i, 2] = z * inv_I[i]


@njit(cache=True, inline="always")
def _body_powers(D, T, i, v0, v1, v2, w0, w1, w2):
    """Power [W] of body i's dissipative forces per channel at velocity v, spin w:
    (normal, sliding, rolling, twisting), each -D . (v or w); the twisting
    torque is T - (sliding + rolling torque) (see :func:`_add_i`)."""
    pn = -(D[i, 0] * v0 + D[i, 1] * v1 + D[i, 2] * v2)
    ps = -(D[i, 3] * v0 + D[i, 4] * v1 + D[i, 5] * v2 + D[i, 6] * w0 + D[i, 7] * w1 + D[i, 8] * w2)
    pr = -(D[i, 9] * w0 + D[i, 10] * w1 + D[i, 11] * w2)
    pt = -((T[i, 0] - D[i, 6] - D[i, 9]) * w0 + (T[i, 1] - D[i, 7] - D[i, 10]) * w1
           + (T[i, 2] - D[i, 8] - D[i, 11]) * w2)
    return pn, ps, pr, pt


@njit(cache=True, parallel=True, error_model="numpy")
def _kick(x, v, w, F, T, D, C, S, inv_m, inv_I, dt, gz, lx, ly, image, x_ref, lim2, small, dmax,
          bad, acc, then_drift):
    """Second half kick; the power of every dissipation channel at the new
    velocities; the inertia shares S of the next force evaluation from the
    contact counts C (:func:`_inertia_shares`); with ``then_drift`` also the
    next step's first half kick and drift (one pass over the bodies instead
    of two: same arithmetic).

    With velocity Verlet the kinetic energy changes over the kicks that use
    the forces of step n+1 (from v_{n+1/2} to v_{n+3/2}) by exactly
    dt F_{n+1} . v_{n+1}: evaluating the dissipative forces with the full-step
    velocities v_{n+1} makes the ledger consistent with the integrator (the
    half-step velocities would leave an error of order eta dt / m).
    Per chunk: a non-finite flag in ``bad``, the four powers in ``acc`` [W] and
    (with ``then_drift``) the displacement maxima in ``dmax`` (see
    :func:`_kick_drift`)."""
    n = v.shape[0]
    nchunks = bad.shape[0]
    h = 0.5 * dt
    ledger = D.shape[1] != 0
    for c in prange(nchunks):
        lo = c * n // nchunks
        hi = (c + 1) * n // nchunks
        fin = 0.0
        pn = 0.0
        ps = 0.0
        pr = 0.0
        pt = 0.0
        dm = 0.0
        em = -np.inf
        for i in range(lo, hi):
            # every input into a local first: the compiler cannot know that
            # v, F, ... do not overlap and would reload them after each store.
            # The arithmetic is that of _half_kick, term for term.
            im = inv_m[i]
            ii = inv_I[i]
            _inertia_shares(S, C, inv_m, inv_I, i)
            g = h * gz if im > 0.0 else 0.0
            dv0 = h * F[i, 0] * im
            dv1 = h * F[i, 1] * im
            dv2 = h * F[i, 2] * im
            dw0 = h * T[i, 0] * ii
            dw1 = h * T[i, 1] * ii
            dw2 = h * T[i, 2] * ii
            v0 = v[i, 0] + dv0
            v1 = v[i, 1] + dv1
            v2 = v[i, 2] + dv2 + g
            w0 = w[i, 0] + dw0
            w1 = w[i, 1] + dw1
            w2 = w[i, 2] + dw2
            if ledger:
                a, b, e, q = _body_powers(D, T, i, v0, v1, v2, w0, w1, w2)
                pn += a
                ps += b
                pr += e
                pt += q
            # non-finite values propagate through the sum (checked per chunk)
            fin += v0 + v1 + v2 + w0 + w1 + w2
            if then_drift:          # the next step's first half kick: the same forces
                v0 = v0 + dv0
                v1 = v1 + dv1
                v2 = v2 + dv2 + g
                w0 = w0 + dw0
                w1 = w1 + dw1
                w2 = w2 + dw2
            v[i, 0] = v0
            v[i, 1] = v1
            v[i, 2] = v2
            w[i, 0] = w0
            w[i, 1] = w1
            w[i, 2] = w2
            if then_drift:
                d2 = _drift_at(x, dt, v0, v1, v2, lx, ly, image, x_ref, small, i)
                e = d2 - lim2[i]
                if d2 > dm:
                    dm = d2
                if e > em:
                    em = e
        bad[c] = 0 if math.isfinite(fin) else 1
        acc[c, 0] = pn
        acc[c, 1] = ps
        acc[c, 2] = pr
        acc[c, 3] = pt
        dmax[c, 0] = dm
        dmax[c, 1] = em


@njit(cache=True, parallel=True, error_model="numpy")
def _half_interval_powers(v, w, F, T, D, inv_m, inv_I, dt, gz, acc):
    """Mean dissipated power [W] per channel over the half step (n, n+1/2) ahead.

    The kick from v_n to v_{n+1/2} is linear in time, so the mean velocity over
    it is v_n + dt/4 (F/m + g); per chunk into acc."""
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
            a, b, e, g = _body_powers(
                D, T, i, v[i, 0] + q * F[i, 0] * inv_m[i], v[i, 1] + q * F[i, 1] * inv_m[i],
                v[i, 2] + q * F[i, 2] * inv_m[i] + g3, w[i, 0] + q * T[i, 0] * inv_I[i],
                w[i, 1] + q * T[i, 1] * inv_I[i], w[i, 2] + q * T[i, 2] * inv_I[i])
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
def _force_kick(x, v, w, F, T, D, C, S, inv_m, inv_I, dt, gz, lx, ly, p, lists,
                large_ids, large_start, large_index, work, acc, bad, image, x_ref, lim2, small,
                dmax, then_drift):
    """Second half of a step: forces at the new positions, half kick, work per
    channel; with ``then_drift`` also the next step's kick and drift.

    Returns True when a velocity became non-finite."""
    compute_forces(x, v, w, S, lists, lx, ly, p, F, T, D, C)
    add_large_forces(x, v, w, S, large_ids, large_start, large_index, lx, ly, p, F, T, D, C)
    _kick(x, v, w, F, T, D, C, S, inv_m, inv_I, dt, gz, lx, ly, image, x_ref, lim2, small, dmax,
          bad, acc, then_drift)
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
def advance(nsteps, x, v, w, F, T, D, C, S, inv_m, inv_I, small, image, dt, gz, lx, ly, p,
            lists, x_ref, lim2, large_ids, large_start, large_index, large_x_ref, skin_large,
            d_small_at_large_build, work, acc, dmax, bad):
    """Run up to ``nsteps`` velocity-Verlet steps; stop when a list must be rebuilt.

    ``work`` (4,) accumulates the dissipated work per channel [J].  Returns
    ``(steps_done, status)``:

    * DONE: all steps taken;
    * REBUILD / REBUILD_LARGE: after ``steps_done`` full steps, the next step's
      kick and drift have been made and moved a small body k more than its half
      skin sqrt(lim2[k]) from its list position (or a large body out of its list's reach); the
      caller rebuilds the list and completes the step with :func:`_force_kick`.
      Forces are therefore never evaluated on a stale list;
    * NONFINITE: a velocity became NaN or infinite.

    The second half kick of a step and the first of the next use the same
    forces; they are made in one pass with the drift (:func:`_kick`).
    """
    if nsteps <= 0:
        return 0, DONE
    _kick_drift(x, v, w, F, T, D, inv_m, inv_I, dt, gz, lx, ly, image, x_ref, lim2, small, dmax)
    for s in range(nsteps):
        status = _must_rebuild(x, dmax, large_ids, large_x_ref, lx, ly, skin_large,
                               d_small_at_large_build)
        if status != DONE:
            return s, status
        last = s == nsteps - 1
        if _force_kick(x, v, w, F, T, D, C, S, inv_m, inv_I, dt, gz, lx, ly, p, lists,
                       large_ids, large_start, large_index, work, acc, bad, image, x_ref, lim2,
                       small, dmax, not last):
            return s + 1, NONFINITE
    return nsteps, DONE


@njit(cache=True, inline="always")
def _pot(x, radius, i, j, lx, ly, p):
    dx = minimum_image(x[i, 0] - x[j, 0], lx)
    dy = minimum_image(x[i, 1] - x[j, 1], ly)
    dz = x[i, 2] - x[j, 2]
    return pair_potential(dx * dx + dy * dy + dz * dz, radius[i], radius[j], p)


@njit(cache=True, error_model="numpy")
def potential_energy(x, radius, lists, large_ids, large_start, large_index, lx, ly, p, out):
    """Elastic and adhesive energy of all contacts [J] into out (2,)."""
    own_i, own_j, own_start, cross_i, cross_j, cross_i_start = lists[:6]
    el = 0.0
    ad = 0.0
    for k in range(own_start[-1]):
        e, a = _pot(x, radius, own_i[k], own_j[k], lx, ly, p)
        el += e
        ad += a
    for k in range(cross_i_start[-1]):
        e, a = _pot(x, radius, cross_i[k], cross_j[k], lx, ly, p)
        el += e
        ad += a
    for b in range(large_ids.shape[0]):
        for q in range(large_start[b], large_start[b + 1]):
            e, a = _pot(x, radius, large_ids[b], large_index[q], lx, ly, p)
            el += e
            ad += a
    out[0] = el
    out[1] = ad


@njit(cache=True, error_model="numpy")
def contact_counts(x, radius, lists, large_ids, large_start, large_index, lx, ly, out):
    """Number of overlapping partners of every body into out (N,) int."""
    own_i, own_j, own_start, cross_i, cross_j, cross_i_start = lists[:6]
    out[:] = 0
    for k in range(own_start[-1]):
        if _touching(x, radius, own_i[k], own_j[k], lx, ly):
            out[own_i[k]] += 1
            out[own_j[k]] += 1
    for k in range(cross_i_start[-1]):
        if _touching(x, radius, cross_i[k], cross_j[k], lx, ly):
            out[cross_i[k]] += 1
            out[cross_j[k]] += 1
    for b in range(large_ids.shape[0]):
        for q in range(large_start[b], large_start[b + 1]):
            i = large_ids[b]
            j = large_index[q]
            if _touching(x, radius, i, j, lx, ly):
                out[i] += 1
                out[j] += 1


class SimulationError(RuntimeError):
    """A run cannot go on (NaN, runaway energy); the message says what to change."""


CHANNELS = ("normal", "slide", "roll", "twist")
_NO_LARGE = np.zeros((0, 3))


class Simulation:
    """The state, the material, the time step and the lists: one integrator.

    Parameters
    ----------
    state : the bodies (modified in place as the run goes)
    material : contact law parameters
    dt : time step [s] (default: :func:`granmech.timestep.default_timestep`)
    skin : Verlet skin [m] of the grains near motion (default 0.4 R; it sets the cell size)
    quiet_skin : skin [m] of the grains away from any motion (default 0.02 R;
        ``skin`` for one skin for all): see :class:`granmech.neighbors.NeighborList`.
        It changes which non-touching pairs are listed, never the forces.
    skin_large : skin of the large bodies' lists [m] (default 1 R)
    gravity : acceleration along z [m/s^2] (negative = downwards; default 0)
    held : optional (N,) boolean mask of bodies held fixed (a support: they feel
        forces but do not move; their velocities are set to zero).  They take up
        momentum, so total momentum is then not conserved; they do no work.
    v_max : largest relative speed the step must resolve [m/s]
        (default max(30 m/s, 2 x the largest speed present))
    ledger : book the work of every dissipation channel (default True).  Off,
        the force loop skips the 12 dissipative components per body (about a
        fifth of the step); the trajectory is bit for bit the same, but
        :meth:`work_done` is refused and :meth:`energies` has no work and no total.
    """

    def __init__(self, state: State, material: Material, dt: float | None = None,
                 skin: float | None = None, skin_large: float | None = None,
                 gravity: float = 0.0, v_max: float | None = None, check: bool = True,
                 held: np.ndarray | None = None, ledger: bool = True,
                 quiet_skin: float | None = None, _initialise: bool = True):
        for name in ("x", "v", "omega"):
            bad = ~np.isfinite(getattr(state, name)).all(axis=1)
            if bad.any():
                ids = state.ids[bad][:5].tolist()
                raise SimulationError(f"the initial state has non-finite {name} for {int(bad.sum())} "
                                      f"bodies (ids {ids}); fix the input state")
        self.state = state
        self.material = material
        R = material.radius
        self.dt = float(default_timestep(material) if dt is None else dt)
        if v_max is None:
            speeds = np.sqrt(np.einsum("ij,ij->i", state.v, state.v)) if state.n else np.zeros(1)
            v_max = max(V_MAX_DEFAULT, 2.0 * float(speeds.max(initial=0.0)))
        self.v_max = float(v_max)
        self.timestep_report = check_timestep(material, self.dt, self.v_max) if check else None
        if not math.isfinite(gravity):
            raise ParameterError(f"gravity must be finite (m/s^2), got {gravity!r}")
        self.gravity = float(gravity)
        self.skin = float(SKIN_R * R if skin is None else skin)
        self.skin_large = float(1.0 * R if skin_large is None else skin_large)
        if not (0 < self.skin <= 2 * R):
            raise ParameterError(f"skin must lie in (0, 2R] = (0, {2 * R:.3g}] m, got {self.skin!r} m")
        if not (self.skin <= self.skin_large):
            raise ParameterError(f"skin_large ({self.skin_large:.3g} m) must be >= skin ({self.skin:.3g} m)")
        self.quiet_skin = float(min(QUIET_SKIN_R * R, self.skin) if quiet_skin is None else quiet_skin)
        if not (0 < self.quiet_skin <= self.skin):
            raise ParameterError(f"quiet_skin must lie in (0, skin] = (0, {self.skin:.3g}] m, "
                                 f"got {quiet_skin!r} m")
        self.params = material.kernel_params(self.dt)
        self.inv_m = 1.0 / state.mass
        self.inv_I = 1.0 / state.inertia
        if held is not None:
            held = np.asarray(held, dtype=bool)
            if held.shape != (state.n,):
                raise ParameterError(f"held must be a boolean mask of the {state.n} bodies")
            # held bodies feel forces but do not move (a fixed support): zero inverse mass
            state.v[held] = 0.0
            state.omega[held] = 0.0
            self.inv_m[held] = 0.0
            self.inv_I[held] = 0.0
        self.nlist = NeighborList(state.radius, state.box, self.skin, self.skin_large,
                                  nchunks=FORCE_CHUNKS, quiet_skin=self.quiet_skin,
                                  lead=LIST_LEAD)
        self.F = np.zeros((state.n, 3))
        self.T = np.zeros((state.n, 3))
        self.work = np.zeros(N_CHANNELS)
        self.ledger = bool(ledger)
        #: wall time [s] spent by :meth:`run` in the compiled stepping loop and in
        #: the list builds (the rest of a run is Python between compiled calls)
        self.seconds = {"stepping": 0.0, "lists": 0.0}
        self.D = np.zeros((state.n, N_LEDGER if self.ledger else 0))
        #: contacts of every body at the last force evaluation, and per body its
        #: radius and the inertia shares (Z/m, Z/I) that the next evaluation uses
        #: in the friction update
        self.C = np.zeros(state.n)
        self.S = np.zeros((state.n, 3))
        self._acc = np.zeros((NCHUNKS, N_CHANNELS))
        self._dmax = np.zeros((NCHUNKS, 2))
        self._bad = np.zeros(NCHUNKS, np.int64)
        self._d_small_at_large_build = 0.0
        self.e0 = None
        if _initialise:
            self.state.wrap()
            self.rebuild()
            self._shares_from_contacts()
            self.compute_forces()
            # the first half kick (v_0 -> v_1/2) uses these forces: book its work
            self.work[:] = self._ahead()

    def held(self) -> np.ndarray:
        """Mask of the bodies held fixed."""
        return self.inv_m == 0.0

    @property
    def d_small_at_large_build(self) -> float:
        """The largest small-body displacement since the last large-body list build [m]."""
        return self._d_small_at_large_build

    @classmethod
    def restore(cls, state: State, material: Material, dt: float, x_ref: np.ndarray,
                x_large_build: np.ndarray, F: np.ndarray, T: np.ndarray, D: np.ndarray,
                work: np.ndarray,
                builds: int, large_builds: int, d_small_at_large_build: float,
                half_skin: np.ndarray | None = None, **kwargs) -> "Simulation":
        """A simulation continuing bit for bit from a checkpoint.

        The lists are rebuilt from the positions of their last builds and the
        per-body half skins of that build (``half_skin``; checkpoints written
        before per-body skins existed have none: skin/2 for all, as those runs
        had), so that they hold the same pairs in the same order; the forces
        and the work are the stored ones, and the build counters are restored
        (they decide when the bodies are next reordered).  The contact counts
        of the friction update are those of the current positions,
        as the interrupted run had them."""
        sim = cls(state, material, dt=dt, _initialise=False, **kwargs)
        sim.nlist.replay(x_ref, x_large_build, state.radius, builds, large_builds, half_skin)
        sim._shares_from_contacts()
        sim._d_small_at_large_build = float(d_small_at_large_build)
        sim.F[...] = F
        sim.T[...] = T
        # checkpoints written before the twisting torque was dropped from D hold
        # 15 columns; the first 12 are the same components in the same order
        sim.D[...] = D[:, :sim.D.shape[1]]
        sim.work[...] = work
        return sim

    # ----------------------------------------------------------- lists, forces
    def rebuild(self, uniform: bool = False) -> None:
        """Rebuild all neighbour lists at the current positions (with ``uniform``
        every small body gets the full skin, else see ``quiet_skin``).

        Every ``SORT_EVERY``-th build first reorders the bodies in cell order
        (large bodies last) so that neighbours are close in memory; body order is
        therefore internal -- use ``state.ids`` to follow a body."""
        nl = self.nlist
        if nl.stats.builds % SORT_EVERY == 0:
            perm = nl.spatial_order(self.state.x)
            if np.any(perm != np.arange(len(perm))):
                self._permute(perm)
        # with the velocities, the first build counts the bodies with a
        # velocity as moving (a resting target starts with quiet skins) and
        # every build lists the moving bodies ahead on their paths; the
        # fallback build with the full skin for all (see run) takes neither
        if uniform:
            nl.build(self.state.x, self.state.radius, 0.5 * self.skin)
        else:
            nl.build(self.state.x, self.state.radius, velocity=self.state.v)
        self._d_small_at_large_build = 0.0

    def _permute(self, perm: np.ndarray) -> None:
        for name in ARRAY_FIELDS:
            arr = getattr(self.state, name)
            arr[...] = arr[perm]
        # x_ref too: the next build compares the positions with it (quiet_skin)
        for arr in (self.F, self.T, self.D, self.C, self.S, self.inv_m, self.inv_I, self.nlist.x_ref):
            arr[...] = arr[perm]
        self.nlist.set_radii(self.state.radius)

    def _rebuild_large(self) -> None:
        nl = self.nlist
        d = self.state.x[nl.small] - nl.x_ref[nl.small]
        b = self.state.box
        d[:, 0] -= b.lx * np.floor(d[:, 0] / b.lx + 0.5)
        d[:, 1] -= b.ly * np.floor(d[:, 1] / b.ly + 0.5)
        self._d_small_at_large_build = float(np.sqrt(np.einsum("ij,ij->i", d, d).max(initial=0.0)))
        nl._build_large(self.state.x, self.state.radius)

    def _shares_from_contacts(self) -> None:
        """Contact counts C of the current positions and the inertia shares S from them
        (the same counts and arithmetic as the force loop and the kick pass)."""
        self.C[:] = self.contact_counts()
        z = np.maximum(self.C, 1.0)
        self.S[:, 0] = self.state.radius
        self.S[:, 1] = z * self.inv_m
        self.S[:, 2] = z * self.inv_I

    def compute_forces(self) -> None:
        """Forces and torques at the current state (no time advance)."""
        s, nl, b = self.state, self.nlist, self.state.box
        compute_forces(s.x, s.v, s.omega, self.S, nl.kernel_lists(), b.lx, b.ly,
                       self.params, self.F, self.T, self.D, self.C)
        add_large_forces(s.x, s.v, s.omega, self.S, nl.large_ids, nl.large_start,
                         nl.large_index, b.lx, b.ly, self.params, self.F, self.T, self.D, self.C)

    # ------------------------------------------------------------------ stepping
    def run(self, nsteps: int) -> None:
        """Advance ``nsteps`` steps (rebuilding lists as needed)."""
        if nsteps < 0:
            raise ValueError("nsteps must be >= 0")
        s, nl, b = self.state, self.nlist, self.state.box
        left = int(nsteps)
        rebuilt_before = False      # the last stop was a small-list rebuild
        full_before = False         # ... which gave every body the full skin
        clock = time.perf_counter
        while left > 0:
            large_ref = getattr(nl, "large_x_ref", _NO_LARGE)
            t0 = clock()
            done, status = advance(left, s.x, s.v, s.omega, self.F, self.T, self.D, self.C, self.S,
                                   self.inv_m, self.inv_I, nl.small, s.image, self.dt, self.gravity,
                                   b.lx, b.ly, self.params, nl.kernel_lists(), nl.x_ref, nl.lim2,
                                   nl.large_ids, nl.large_start, nl.large_index, large_ref, self.skin_large, self._d_small_at_large_build,
                                   self.work, self._acc, self._dmax, self._bad)
            t1 = clock()
            self.seconds["stepping"] += t1 - t0
            # a body beyond its half skin again right after a build: once more with
            # the full skin for all; if even that is crossed in one step, stop
            uniform = status == REBUILD and done == 0 and rebuilt_before
            if uniform and full_before:
                vmax = float(np.sqrt(np.einsum("ij,ij->i", s.v, s.v)).max())
                raise SimulationError(
                    f"a body moved more than skin/2 = {0.5 * self.skin:.3g} m in one step at step {s.step} "
                    f"(t = {s.time:.4g} s; largest speed {vmax:.3g} m/s): the run is unstable. Reduce dt "
                    f"(now {self.dt:.3g} s), or check the initial state (overlaps, speeds)")
            rebuilt_before = status == REBUILD
            full_before = rebuilt_before and (uniform or nl.quiet_skin == nl.skin)
            if status == REBUILD or status == REBUILD_LARGE:
                if status == REBUILD:
                    self.rebuild(uniform=uniform)
                else:
                    self._rebuild_large()
                t2 = clock()
                self.seconds["lists"] += t2 - t1
                bad = _force_kick(s.x, s.v, s.omega, self.F, self.T, self.D, self.C, self.S,
                                  self.inv_m, self.inv_I, self.dt, self.gravity, b.lx, b.ly,
                                  self.params,
                                  nl.kernel_lists(), nl.large_ids, nl.large_start, nl.large_index,
                                  self.work, self._acc, self._bad, s.image, nl.x_ref, nl.lim2,
                                  nl.small, self._dmax, False)
                self.seconds["stepping"] += clock() - t2
                done += 1
                status = NONFINITE if bad else DONE
            left -= done
            s.step += done
            s.time = s.step * self.dt
            if status == NONFINITE:
                raise SimulationError(
                    f"non-finite velocity at step {s.step} (t = {s.time:.4g} s): the run is unstable. "
                    f"Reduce dt (now {self.dt:.3g} s); check the initial state for overlapping bodies")

    # ------------------------------------------------------------------- energy
    def potential_energy(self) -> tuple[float, float]:
        """Elastic (Hertz) and adhesive (DMT surface) energy of all contacts [J]."""
        s, nl, b = self.state, self.nlist, self.state.box
        out = np.zeros(2)
        potential_energy(s.x, s.radius, nl.kernel_lists(), nl.large_ids, nl.large_start,
                         nl.large_index, b.lx, b.ly, self.params, out)
        return float(out[0]), float(out[1])

    def _ahead(self) -> np.ndarray:
        """Work [J] per channel of the current forces over the half step ahead (n, n+1/2)."""
        if not self.ledger:
            return np.zeros(N_CHANNELS)
        s = self.state
        acc = np.zeros_like(self._acc)
        _half_interval_powers(s.v, s.omega, self.F, self.T, self.D, self.inv_m, self.inv_I,
                              self.dt, self.gravity, acc)
        return 0.5 * self.dt * acc.sum(axis=0)

    def work_done(self) -> np.ndarray:
        """Work [J] dissipated by each channel up to the current time.

        The integrator books the work of the forces of step n over their whole
        kick interval (n-1/2, n+1/2) when it computes them; at time n the half
        (n, n+1/2) lies ahead and is taken off (exactly: the kick is linear)."""
        if not self.ledger:
            raise SimulationError("the energy ledger is off (Simulation(ledger=False)): no work is booked")
        return self.work - self._ahead()

    def energies(self) -> dict:
        """The energy ledger [J]: kinetic, potential, dissipated per channel, and their sum
        (with the ledger off: kinetic and potential only)."""
        et, er = self.state.kinetic_energy()
        el, ad = self.potential_energy()
        eg = -self.gravity * float(np.sum(self.state.mass * self.state.x[:, 2]))
        out = {"ke_trans": et, "ke_rot": er, "e_elastic": el, "e_adhesive": ad, "e_gravity": eg}
        if not self.ledger:
            return out
        work = self.work_done()
        for name, wk in zip(CHANNELS, work):
            out[f"w_{name}"] = float(wk)
        out["total"] = et + er + el + ad + eg + float(work.sum())
        return out

    def contact_counts(self) -> np.ndarray:
        """Number of contacts (overlaps) of every body."""
        s, nl, b = self.state, self.nlist, self.state.box
        out = np.zeros(s.n, np.int64)
        contact_counts(s.x, s.radius, nl.kernel_lists(), nl.large_ids, nl.large_start,
                       nl.large_index, b.lx, b.ly, out)
        return out

    def check_energy(self, scale: float, tolerance: float = 0.1) -> dict:
        """Stop with a clear error when the ledger's total drifts by more than
        ``tolerance`` x ``scale`` [J] from its first value (a runaway)."""
        if not self.ledger:
            raise SimulationError("check_energy needs the energy ledger (Simulation(ledger=True))")
        e = self.energies()
        if self.e0 is None:
            self.e0 = e["total"]
        drift = e["total"] - self.e0
        if not math.isfinite(e["total"]) or abs(drift) > tolerance * scale:
            raise SimulationError(
                f"energy runaway at t = {self.state.time:.4g} s: total energy drifted by {drift:.3g} J "
                f"(> {tolerance:g} x {scale:.3g} J). Reduce dt (now {self.dt:.3g} s)")
        return e


def default_dt(material: Material) -> float:
    """The default time step [s] (see :mod:`granmech.timestep`)."""
    return default_timestep(material)
