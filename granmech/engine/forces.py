"""The force loop: every listed pair that overlaps, through the pair law in SIMD lanes.

Pairs are gathered into a block buffer whose column advances only when the pair
overlaps (no branch); a full block runs :func:`granmech.contact.pair_interaction`
on all its columns at once, and the results are added to both bodies.  Each of
the fixed body ranges writes only its own bodies, so the forces are the same
for any number of threads (ARCHITECTURE.md, "The force loop").

Every index into the bodies' arrays and the block buffer is unsigned (``U``):
numba then leaves out its negative-index wraparound, a compare and a select
at every access, which it cannot prove away for indices read from the lists.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..contact import N_PAIR_RESULTS, pair_interaction, params_in_registers
from .neighbors import closer_than, minimum_image
from .bundles import ROW_S, ROW_V, ROW_W, ROW_X
from .prefetch import prefetch_at, prefetch_row

#: dissipative components per body kept for the energy ledger (see :func:`_add_i`)
N_LEDGER = 12
#: columns of the per-body accumulator A that the force loop adds into: force
#: [A_F, A_F+3), torque [A_T, A_T+3), contact count A_C, and with the ledger the
#: dissipative parts [A_D, A_D+N_LEDGER).  One row per body, so that adding a
#: pair's results to a body touches three cache lines instead of six
A_F, A_T, A_C, A_D = 0, 3, 6, 7
#: row widths of A without and with the ledger (64 and 160 bytes)
N_ACC, N_ACC_LEDGER = 8, 20


@njit(cache=True, inline="always")
def has_ledger(A):
    """Whether the accumulator A holds the dissipative parts (the energy ledger is on)."""
    return A.shape[1] == N_ACC_LEDGER


@njit(cache=True, inline="always")
def touching(x, radius, i, j, lx, ly):
    """Whether bodies i and j overlap."""
    return closer_than(x, i, j, radius[i] + radius[j], lx, ly)


#: pairs per block of the vectorised force loop (a literal size: the compiler
#: then proves that the rows of the block buffer do not overlap)
BLK = 64
#: the unsigned index type of the force loop, and its constants (numba freezes
#: them as uint64 values)
U = np.uint64
U0, U1, UBLK = U(0), U(1), U(BLK)
#: rows of the block buffer: inputs (separation 3, velocities 6, spins 6,
#: radii 2, inertia shares 4) and the pair's results used by the integrator
#: (NRES, see _add_i)
NIN = 21
NRES = N_PAIR_RESULTS
NROW = NIN + NRES
#: the pair's results in the block buffer, rows after the NIN inputs (3 each):
#: force on i, torques on i and on j, the damping part of the normal force on i,
#: the sliding force on i, the sliding torques on i and on j, the rolling torque on i
R_F, R_TI, R_TJ, R_DAMP, R_SLIDE, R_SLIDE_TI, R_SLIDE_TJ, R_ROLL = 0, 3, 6, 9, 12, 15, 18, 21


@njit(cache=True, inline="always")
def _at(row, k):
    """Index of column k (unsigned) of row ``row`` of the block buffer."""
    return U(row * BLK) + k


@njit(cache=True, inline="always")
def _gather(buf, k, R, i, j, lx, ly):
    """Inputs of pair (i, j) into column k of the block buffer (all three
    unsigned); 1 if the two bodies overlap, else 0.  R is the bodies' rows
    (:attr:`granmech.engine.Simulation.rows`: x, v, omega and S, the radius [m]
    and the inertia shares Z/m [1/kg], Z/I [1/(kg m^2)] of the friction
    update; columns ROW_X ... in :mod:`granmech.engine.bundles`)."""
    dx = minimum_image(R[i, ROW_X] - R[j, ROW_X], lx)
    dy = minimum_image(R[i, ROW_X + 1] - R[j, ROW_X + 1], ly)
    dz = R[i, ROW_X + 2] - R[j, ROW_X + 2]
    ri = R[i, ROW_S]
    rj = R[j, ROW_S]
    buf[_at(0, k)] = dx
    buf[_at(1, k)] = dy
    buf[_at(2, k)] = dz
    for m in range(3):
        buf[_at(3 + m, k)] = R[i, ROW_V + m]
        buf[_at(6 + m, k)] = R[j, ROW_V + m]
        buf[_at(9 + m, k)] = R[i, ROW_W + m]
        buf[_at(12 + m, k)] = R[j, ROW_W + m]
    buf[_at(15, k)] = ri
    buf[_at(16, k)] = rj
    buf[_at(17, k)] = R[i, ROW_S + 1]
    buf[_at(18, k)] = R[i, ROW_S + 2]
    buf[_at(19, k)] = R[j, ROW_S + 1]
    buf[_at(20, k)] = R[j, ROW_S + 2]
    rs = ri + rj
    return U1 if dx * dx + dy * dy + dz * dz < rs * rs else U0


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
        # one store per result, rows by name (a loop over a tuple would not vectorise)
        buf[(NIN + R_F + 0) * BLK + k] = r.fx
        buf[(NIN + R_F + 1) * BLK + k] = r.fy
        buf[(NIN + R_F + 2) * BLK + k] = r.fz
        buf[(NIN + R_TI + 0) * BLK + k] = r.tix
        buf[(NIN + R_TI + 1) * BLK + k] = r.tiy
        buf[(NIN + R_TI + 2) * BLK + k] = r.tiz
        buf[(NIN + R_TJ + 0) * BLK + k] = r.tjx
        buf[(NIN + R_TJ + 1) * BLK + k] = r.tjy
        buf[(NIN + R_TJ + 2) * BLK + k] = r.tjz
        buf[(NIN + R_DAMP + 0) * BLK + k] = r.damp_x
        buf[(NIN + R_DAMP + 1) * BLK + k] = r.damp_y
        buf[(NIN + R_DAMP + 2) * BLK + k] = r.damp_z
        buf[(NIN + R_SLIDE + 0) * BLK + k] = r.slide_x
        buf[(NIN + R_SLIDE + 1) * BLK + k] = r.slide_y
        buf[(NIN + R_SLIDE + 2) * BLK + k] = r.slide_z
        buf[(NIN + R_SLIDE_TI + 0) * BLK + k] = r.slide_tix
        buf[(NIN + R_SLIDE_TI + 1) * BLK + k] = r.slide_tiy
        buf[(NIN + R_SLIDE_TI + 2) * BLK + k] = r.slide_tiz
        buf[(NIN + R_SLIDE_TJ + 0) * BLK + k] = r.slide_tjx
        buf[(NIN + R_SLIDE_TJ + 1) * BLK + k] = r.slide_tjy
        buf[(NIN + R_SLIDE_TJ + 2) * BLK + k] = r.slide_tjz
        buf[(NIN + R_ROLL + 0) * BLK + k] = r.roll_x
        buf[(NIN + R_ROLL + 1) * BLK + k] = r.roll_y
        buf[(NIN + R_ROLL + 2) * BLK + k] = r.roll_z


@njit(cache=True, inline="always")
def _add_i(A, i, r, k):
    """Add body i's share of the results of column k, r[_at(m, k)], m < NRES (the
    rows R_F, R_TI, ... of the block buffer) to its row of the accumulator A: force,
    torque, one contact, and with the ledger the dissipative parts
    A[i, A_D:A_D+12]: normal damping force [0:3], sliding force [3:6], sliding
    torque [6:9], rolling torque [9:12].
    The twisting torque is not stored: the normal force is central, so the
    torque is the sum of the sliding, rolling and twisting torques, and the
    twisting torque of a body is T - D[6:9] - D[9:12] (:func:`_body_powers`).
    Without the ledger A has N_ACC columns and the dissipative parts are skipped."""
    A[i, A_C] += 1.0
    for m in range(3):
        A[i, A_F + m] += r[_at(R_F + m, k)]
        A[i, A_T + m] += r[_at(R_TI + m, k)]
    if not has_ledger(A):
        return
    for m in range(3):
        A[i, A_D + m] += r[_at(R_DAMP + m, k)]
        A[i, A_D + 3 + m] += r[_at(R_SLIDE + m, k)]
        A[i, A_D + 6 + m] += r[_at(R_SLIDE_TI + m, k)]
        A[i, A_D + 9 + m] += r[_at(R_ROLL + m, k)]


@njit(cache=True, inline="always")
def _add_j(A, j, r, k):
    """Add the partner j's share of a pair's results (see :func:`_add_i`)."""
    A[j, A_C] += 1.0
    for m in range(3):
        A[j, A_F + m] -= r[_at(R_F + m, k)]
        A[j, A_T + m] += r[_at(R_TJ + m, k)]
    if not has_ledger(A):
        return
    for m in range(3):
        A[j, A_D + m] -= r[_at(R_DAMP + m, k)]
        A[j, A_D + 3 + m] -= r[_at(R_SLIDE + m, k)]
        A[j, A_D + 6 + m] += r[_at(R_SLIDE_TJ + m, k)]
        A[j, A_D + 9 + m] -= r[_at(R_ROLL + m, k)]


@njit(cache=True, inline="always")
def _flush(buf, bi, bj, nb, p, A):
    """Evaluate the block and add its first nb pairs (bi[k], bj[k]) to both bodies."""
    _pair_block(buf, p)
    res = buf[NIN * BLK:]
    for k in range(nb):
        _add_i(A, bi[k], res, k)
        _add_j(A, bj[k], res, k)


#: pairs ahead whose partner rows the force loop asks the cache for (:func:`_prefetch_body`)
AHEAD = 8
UAHEAD = U(AHEAD)


@njit(cache=True, inline="always")
def _prefetch_body(R, A, j):
    """Hint the rows of body j that a pair reads (R: its first and last
    values, the row's two cache lines) and adds into (A)."""
    prefetch_row(R, j)
    prefetch_at(R, j, R.shape[1] - 1)
    prefetch_row(A, j)


@njit(cache=True, inline="always")
def _push(buf, bi, bj, nb, R, i, j, lx, ly, p, A):
    """Gather pair (i, j) into column nb of the block; the new fill: nb + 1 if
    the bodies overlap, else nb (the column is overwritten next, no branch).
    A full block is evaluated and added (fill 0)."""
    t = _gather(buf, nb, R, i, j, lx, ly)
    bi[nb] = i
    bj[nb] = j
    nb += t
    if nb == UBLK:
        _flush(buf, bi, bj, nb, p, A)
        return U0
    return nb


@njit(cache=True, inline="always")
def _pairs_in_blocks(R, pi, pj, k0, k1, lx, ly, p, A, buf, bi, bj):
    """Add the pairs (pi[k], pj[k]), k0 <= k < k1, that overlap to both bodies.

    Every pair is gathered into the next free column of the block buffer,
    which only advances when the pair overlaps (no branch: the list holds
    about 1/4 of pairs in the skin, which are then overwritten); full blocks
    of BLK overlapping pairs are evaluated in SIMD lanes and added in order."""
    nb = U0
    end = U(k1)
    for k in range(U(k0), end):
        if k + UAHEAD < end:
            _prefetch_body(R, A, pj[k + UAHEAD])
        nb = _push(buf, bi, bj, nb, R, U(pi[k]), U(pj[k]), lx, ly, p, A)
    if nb > U0:
        _flush(buf, bi, bj, nb, p, A)


@njit(cache=True, inline="always")
def _one_side_in_blocks(R, pi, pj, order, q0, q1, j_side, lx, ly, p, A, buf, bi):
    """Add one body's share of the cross-range pairs that overlap: pairs
    k = q (i's share) or k = order[q] (j's share, ``j_side``), q0 <= q < q1,
    each evaluated as (pi[k], pj[k]) -- the same inputs from either side, so
    the same results -- BLK at a time, added in order."""
    nb = U0
    end = U(q1)
    for q in range(U(q0), end):
        if q + UAHEAD < end:
            ka = U(order[q + UAHEAD]) if j_side else q + UAHEAD
            _prefetch_body(R, A, pi[ka])
            _prefetch_body(R, A, pj[ka])
        k = U(order[q]) if j_side else q
        i = U(pi[k])
        j = U(pj[k])
        t = _gather(buf, nb, R, i, j, lx, ly)
        bi[nb] = j if j_side else i
        nb += t
        if nb == UBLK or (q == end - U1 and nb > U0):
            _pair_block(buf, p)
            res = buf[NIN * BLK:]
            for kk in range(nb):
                if j_side:
                    _add_j(A, bi[kk], res, kk)
                else:
                    _add_i(A, bi[kk], res, kk)
            nb = U0


@njit(cache=True, inline="always")
def _zero_body(A, i):
    """Body i's row of the accumulator A set to zero."""
    if has_ledger(A):
        for m in range(N_ACC_LEDGER):   # a literal count: the stores are unrolled
            A[i, m] = 0.0
    else:
        for m in range(N_ACC):
            A[i, m] = 0.0


@njit(cache=True, parallel=True, error_model="numpy")
def compute_forces(bodies, lists, lx, ly, p):
    """Forces, torques [N, N m], contact counts and (with the ledger) dissipative
    parts of all small-small pairs into the accumulator ``bodies.A`` (a
    :data:`~granmech.engine.bundles.Bodies`; the pairs' inputs are read from
    ``bodies.rows``, see :func:`_gather`), for the box periods lx, ly [m] (0 for an open direction: the
    separation is then the plain difference, see
    :func:`granmech.engine.neighbors.minimum_image`) and the kernel parameters p.

    ``lists`` is :meth:`granmech.engine.neighbors.NeighborList.kernel_lists`.  The
    listed pairs that overlap are evaluated BLK at a time in SIMD lanes.

    One parallel region over the body ranges: each range zeroes its bodies'
    rows of A (here rather than in the kick pass after their last use: the
    kick then only reads them, and their lines are written back once per
    step instead of twice),
    adds the pairs inside it to both bodies, then i's share of the
    cross-range pairs listed in its rows, then j's share of the cross-range
    pairs whose j it holds (in list order).  A cross-range pair is thus
    evaluated twice, once by each range, from the same inputs; no range
    writes to another's bodies, and every body's sum is taken in a fixed
    order: the result is bit-identical whatever the number of threads.
    """
    R, A = bodies.rows, bodies.A
    own_i, own_j, own_start, cross_i, cross_j, cross_i_start, cross_by_j, cross_j_start = lists
    n = R.shape[0]
    nchunks = own_start.shape[0] - 1
    for c in prange(nchunks):
        lo = c * n // nchunks
        hi = (c + 1) * n // nchunks
        for i in range(U(lo), U(hi)):
            _zero_body(A, i)
        buf = np.zeros(NROW * BLK)
        bi = np.empty(BLK, np.uint32)
        bj = np.empty(BLK, np.uint32)
        _pairs_in_blocks(R, own_i, own_j, own_start[c], own_start[c + 1],
                         lx, ly, p, A, buf, bi, bj)
        _one_side_in_blocks(R, cross_i, cross_j, cross_by_j, cross_i_start[c],
                            cross_i_start[c + 1], False, lx, ly, p, A, buf, bi)
        _one_side_in_blocks(R, cross_i, cross_j, cross_by_j, cross_j_start[c],
                            cross_j_start[c + 1], True, lx, ly, p, A, buf, bi)


@njit(cache=True, error_model="numpy")
def add_large_forces(bodies, large, lx, ly, p):
    """Add the pairs of the large bodies (``large``: a
    :data:`~granmech.engine.bundles.LargeLists`; serial, fixed order)."""
    R, A = bodies.rows, bodies.A
    large_ids, large_start, large_index = large.ids, large.start, large.index
    buf = np.zeros(NROW * BLK)
    bi = np.empty(BLK, np.uint32)
    bj = np.empty(BLK, np.uint32)
    nb = U0
    for b in range(large_ids.shape[0]):
        i = U(large_ids[b])
        for q in range(large_start[b], large_start[b + 1]):
            nb = _push(buf, bi, bj, nb, R, i, U(large_index[q]), lx, ly, p, A)
    if nb > U0:
        _flush(buf, bi, bj, nb, p, A)
