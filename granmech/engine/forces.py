"""The force loop: every listed pair that overlaps, through the pair law in SIMD lanes.

Pairs are gathered into a block buffer whose column advances only when the pair
overlaps (no branch); a full block runs :func:`granmech.contact.pair_interaction`
on all its columns at once, and the results are added to both bodies, four
adjacent values of a row at a time (:mod:`granmech.engine.simd`).  Each of
the fixed body ranges writes only its own bodies, so the forces are the same
for any number of threads (ARCHITECTURE.md, "The force loop").

With the energy ledger, each range sums its bodies' dissipative parts in a
scratch array of its own, written out (``bodies.D``) only when asked
(``keep``), and books the power of every dissipation channel once their
forces are complete.  In the stepping loop each range then makes the second
half kick of its bodies (:func:`granmech.engine.verlet.kick_chunk`), which
books the powers at the velocities it computes; the pairs across ranges and
those of the large bodies are evaluated before the ranges start, so no range
reads another's bodies.  Without the kick
(:meth:`granmech.engine.Simulation.compute_forces`, the timing of the force
loop alone) :func:`_range_powers` books them.

Every index into the bodies' arrays and the block buffer is unsigned (``U``):
numba then leaves out its negative-index wraparound, a compare and a select
at every access, which it cannot prove away for indices read from the lists.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from ..contact import pair_interaction, params_in_registers
from .bundles import (A_C, A_F, A_T, D_DAMP, D_ROLL, D_SLIDE, D_STORQUE, N_ACC, ROW_S, ROW_V,
                      ROW_W, ROW_X, S_DAMP, S_ROLL, S_SLIDE, S_STORQUE)
from .neighbors import closer_than, minimum_image
from .prefetch import prefetch_at, prefetch_row
from .simd import add4, add_sub4, copy4, sub4
from .verlet import U, body_powers, has_ledger, kick_chunk



@njit(cache=True, inline="always")
def touching(x, radius, i, j, lx, ly):
    """Whether bodies i and j overlap."""
    return closer_than(x, i, j, radius[i] + radius[j], lx, ly)


#: pairs per block of the vectorised force loop (a literal size: the compiler
#: then proves that the rows of the block buffer do not overlap)
BLK = 64
#: constants of the unsigned index type U of the force loop (numba freezes
#: them as uint64 values)
U0, U1, UBLK = U(0), U(1), U(BLK)
#: the pair's inputs in the block buffer: NPLAIN rows of BLK values (the
#: separation x_i - x_j, then Z/I of i and of j), then each body's 8 values
#: v, omega, radius, Z/m (columns ROW_V to ROW_S + 1 of its row), copied 4 at
#: a time as the groups I_I0, I_I1 (of i) and I_J0, I_J1 (of j) of 4 values
#: per pair (:func:`_gather`)
NPLAIN = 5
I_I0, I_I1, I_J0, I_J1 = range(4)
NIN = NPLAIN + 16
#: a pair's results as the bodies' rows take them: NGROUP groups of 4 values,
#: each added to 4 adjacent columns of a row at once (:mod:`granmech.engine.simd`):
#: G_F (force on i, 0) into A[:, A_F:A_F+4] (to i, from j: the pad A_F+3 stays 0),
#: G_TI and G_TJ (torque on i or on j, one contact) into A[:, A_T:A_T+4] of i
#: or of j, and with the ledger the dissipative parts (:func:`_add_i`, in the
#: force loop's order S_DAMP ...) into D[:, 0:4] (G_D0: damping force, sliding
#: force x) and D[:, 4:8] (G_D1: sliding force y, z, rolling torque x, y), both
#: to i and from j, and D[:, 8:12] (rolling torque z, sliding torque: G_D2I
#: of i, G_D2J of j)
G_F, G_TI, G_TJ, G_D0, G_D1, G_D2I, G_D2J = range(7)
NGROUP = 7
#: values of a pair's results (a record of LR and XR: its groups side by side)
NREC = 4 * NGROUP
#: the block buffer: the inputs, then the results; a group holds the BLK
#: pairs' 4 values side by side (:func:`_in_at`, :func:`_res_at`)
NROW = NIN + NREC
#: offsets of the input groups and of the results in the block buffer, and
#: from one group to the next
UIN, URES, UGROUP = U(NPLAIN * BLK), U(NIN * BLK), U(4 * BLK)
# the groups rely on these columns being adjacent
assert A_C == A_T + 3 and A_F + 3 < A_T and ROW_W == ROW_V + 3 and ROW_S == ROW_W + 3
assert (S_DAMP, S_SLIDE, S_ROLL, S_STORQUE) == (0, 3, 6, 9)


@njit(cache=True, inline="always")
def _at(row, k):
    """Index of column k (unsigned) of input row ``row`` of the block buffer."""
    return U(row * BLK) + k


@njit(cache=True, inline="always")
def _in_at(k):
    """Index of the input groups of the block's pair k (unsigned): group g
    begins at _in_at(k) + g UGROUP."""
    return UIN + U(4) * k


@njit(cache=True, inline="always")
def _res_at(k):
    """Index of the results of the block's pair k (unsigned): its group g
    begins at _res_at(k) + g UGROUP."""
    return URES + U(4) * k


@njit(cache=True, inline="always")
def _put(buf, g, k, a, b, c, d):
    """The 4 values of group g of the block's pair k (k a loop index)."""
    o = (NIN + 4 * g) * BLK + 4 * k
    buf[o] = a
    buf[o + 1] = b
    buf[o + 2] = c
    buf[o + 3] = d


@njit(cache=True, inline="always")
def _gather(buf, k, R, i, j, lx, ly):
    """Inputs of pair (i, j) into column k of the block buffer's input rows
    and pair k of its input groups (all three unsigned); 1 if the two bodies
    overlap, else 0.  R is the bodies' rows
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
    buf[_at(3, k)] = R[i, ROW_S + 2]
    buf[_at(4, k)] = R[j, ROW_S + 2]
    o = _in_at(k)
    copy4(buf, o + U(I_I0) * UGROUP, R, i, ROW_V)
    copy4(buf, o + U(I_I1) * UGROUP, R, i, ROW_V + 4)
    copy4(buf, o + U(I_J0) * UGROUP, R, j, ROW_V)
    copy4(buf, o + U(I_J1) * UGROUP, R, j, ROW_V + 4)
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
        a = NPLAIN * BLK + 4 * (I_I0 * BLK + k)    # v_i, omega_i x
        b = NPLAIN * BLK + 4 * (I_I1 * BLK + k)    # omega_i y z, R_i, Z/m_i
        c = NPLAIN * BLK + 4 * (I_J0 * BLK + k)
        d = NPLAIN * BLK + 4 * (I_J1 * BLK + k)
        r = pair_interaction(buf[0 * BLK + k], buf[1 * BLK + k], buf[2 * BLK + k],
                             buf[a], buf[a + 1], buf[a + 2], buf[c], buf[c + 1], buf[c + 2],
                             buf[a + 3], buf[b], buf[b + 1], buf[c + 3], buf[d], buf[d + 1],
                             buf[b + 2], buf[d + 2], buf[b + 3], buf[3 * BLK + k],
                             buf[d + 3], buf[4 * BLK + k], q)
        # one store per result, groups by name (a loop over a tuple would not
        # vectorise); the compiler interleaves each group's 4 vectors of lanes
        _put(buf, G_F, k, r.fx, r.fy, r.fz, 0.0)
        _put(buf, G_TI, k, r.tix, r.tiy, r.tiz, 1.0)
        _put(buf, G_TJ, k, r.tjx, r.tjy, r.tjz, 1.0)
        _put(buf, G_D0, k, r.damp_x, r.damp_y, r.damp_z, r.slide_x)
        _put(buf, G_D1, k, r.slide_y, r.slide_z, r.roll_x, r.roll_y)
        _put(buf, G_D2I, k, r.roll_z, r.slide_tix, r.slide_tiy, r.slide_tiz)
        _put(buf, G_D2J, k, -r.roll_z, r.slide_tjx, r.slide_tjy, r.slide_tjz)


@njit(cache=True, inline="always")
def _add_i(A, D, i, d, r, o, gs):
    """Add body i's share of a pair's results (group g at r[o + g gs], see
    G_F ...) to its row of the accumulator A: force, torque, one contact; and
    with the ledger to row d of D the dissipative parts in the force loop's
    order (:data:`~granmech.engine.bundles.S_DAMP` ...): normal damping force
    [0:3], sliding force [3:6], rolling torque [6:9], sliding torque [9:12].
    The twisting torque is not stored: the normal force is central, so the
    torque is the sum of the sliding, rolling and twisting torques, and the
    twisting torque of a body is T - D[9:12] - D[6:9] (:func:`body_powers`).
    Without the ledger D has no columns and the dissipative parts are skipped."""
    add4(A, i, A_F, r, o + U(G_F) * gs)
    add4(A, i, A_T, r, o + U(G_TI) * gs)
    if not has_ledger(D):
        return
    add4(D, d, 0, r, o + U(G_D0) * gs)
    add4(D, d, 4, r, o + U(G_D1) * gs)
    add4(D, d, 8, r, o + U(G_D2I) * gs)


@njit(cache=True, inline="always")
def _add_j(A, D, j, d, r, o, gs):
    """Add the partner j's share of a pair's results (see :func:`_add_i`)."""
    sub4(A, j, A_F, r, o + U(G_F) * gs)
    add4(A, j, A_T, r, o + U(G_TJ) * gs)
    if not has_ledger(D):
        return
    sub4(D, d, 0, r, o + U(G_D0) * gs)
    sub4(D, d, 4, r, o + U(G_D1) * gs)
    add4(D, d, 8, r, o + U(G_D2J) * gs)


@njit(cache=True, inline="always")
def _add_both(A, D, i, j, lo, r, o, gs):
    """Add both shares of a pair's results (as :func:`_add_i` to i and
    :func:`_add_j` to j, A and D holding the bodies from lo on), the groups
    that both take read once."""
    di = i - lo
    dj = j - lo
    add_sub4(A, di, dj, A_F, r, o + U(G_F) * gs)
    add4(A, di, A_T, r, o + U(G_TI) * gs)
    add4(A, dj, A_T, r, o + U(G_TJ) * gs)
    if not has_ledger(D):
        return
    add_sub4(D, di, dj, 0, r, o + U(G_D0) * gs)
    add_sub4(D, di, dj, 4, r, o + U(G_D1) * gs)
    add4(D, di, 8, r, o + U(G_D2I) * gs)
    add4(D, dj, 8, r, o + U(G_D2J) * gs)


@njit(cache=True, inline="always")
def _flush(buf, bi, bj, nb, p, A, D, lo):
    """Evaluate the block and add its first nb pairs (bi[k], bj[k]) to both
    bodies (A, D: the rows of the bodies from lo on)."""
    _pair_block(buf, p)
    for k in range(nb):
        _add_both(A, D, U(bi[k]), U(bj[k]), lo, buf, _res_at(k), UGROUP)


#: pairs ahead whose partner rows the force loop asks the cache for (:func:`_prefetch_body`)
AHEAD = 8
UAHEAD = U(AHEAD)


@njit(cache=True, inline="always")
def _prefetch_inputs(R, j):
    """Hint the row of body j that a pair reads (its first and last values:
    the row's two cache lines)."""
    prefetch_row(R, j)
    prefetch_at(R, j, R.shape[1] - 1)


@njit(cache=True, inline="always")
def _prefetch_body(R, A, j, lo):
    """Hint the rows of body j that a pair reads (R) and adds into (A, from
    body lo on)."""
    _prefetch_inputs(R, j)
    prefetch_row(A, j - lo)


@njit(cache=True, inline="always")
def _push(buf, bi, bj, nb, R, i, j, lx, ly, p, A, D, lo):
    """Gather pair (i, j) into column nb of the block; the new fill: nb + 1 if
    the bodies overlap, else nb (the column is overwritten next, no branch).
    A full block is evaluated and added (fill 0)."""
    t = _gather(buf, nb, R, i, j, lx, ly)
    bi[nb] = i
    bj[nb] = j
    nb += t
    if nb == UBLK:
        _flush(buf, bi, bj, nb, p, A, D, lo)
        return U0
    return nb


@njit(cache=True, inline="always")
def _pairs_in_blocks(R, pi, pj, k0, k1, lx, ly, p, A, D, lo, buf, bi, bj):
    """Add the pairs (pi[k], pj[k]), k0 <= k < k1, that overlap to both bodies.

    Every pair is gathered into the next free column of the block buffer,
    which only advances when the pair overlaps (no branch: the list holds
    about 1/4 of pairs in the skin, which are then overwritten); full blocks
    of BLK overlapping pairs are evaluated in SIMD lanes and added in order."""
    nb = U0
    end = U(k1)
    for k in range(U(k0), end):
        if k + UAHEAD < end:
            _prefetch_body(R, A, U(pj[k + UAHEAD]), lo)
        nb = _push(buf, bi, bj, nb, R, U(pi[k]), U(pj[k]), lx, ly, p, A, D, lo)
    if nb > U0:
        _flush(buf, bi, bj, nb, p, A, D, lo)


@njit(cache=True, inline="always")
def _kicked_powers(R, A, D, inv_m, inv_I, h, gz, i, a, d):
    """The powers of :func:`body_powers` at body i's velocities (its forces in
    row a of A, its dissipative parts in row d of D) after the
    half kick v + h F/m (+ h g for a free body), w + h T/I: those of the
    full step, v_{n+1} (the arithmetic of :func:`granmech.engine.verlet.kick_chunk`,
    term for term).

    With velocity Verlet the kinetic energy changes over the kicks that use
    the forces of step n+1 (from v_{n+1/2} to v_{n+3/2}) by exactly
    dt F_{n+1} . v_{n+1}: booking the dissipative forces at the full-step
    velocities v_{n+1} makes the ledger consistent with the integrator (the
    half-step velocities would leave an error of order eta dt / m)."""
    im = inv_m[i]
    ii = inv_I[i]
    g = h * gz if im > 0.0 else 0.0
    v0 = R[i, ROW_V] + h * A[a, A_F] * im
    v1 = R[i, ROW_V + 1] + h * A[a, A_F + 1] * im
    v2 = R[i, ROW_V + 2] + h * A[a, A_F + 2] * im + g
    w0 = R[i, ROW_W] + h * A[a, A_T] * ii
    w1 = R[i, ROW_W + 1] + h * A[a, A_T + 1] * ii
    w2 = R[i, ROW_W + 2] + h * A[a, A_T + 2] * ii
    return body_powers(A, D, a, d, v0, v1, v2, w0, w1, w2, S_STORQUE, S_ROLL)


@njit(cache=True, inline="always")
def _range_powers(R, A, D, inv_m, inv_I, small, h, gz, lo, c, nranges, acc):
    """Book the powers [W] of the small bodies of range c (bodies lo ..., their
    forces and dissipative parts in A and D from row 0) into the rows of acc
    (the kick pass's chunks: acc.shape[0] is a multiple of nranges, so that
    range c holds whole chunks), one sum per chunk and channel in body order.  Without the
    ledger the rows are set to zero."""
    n = R.shape[0]
    nacc = acc.shape[0]
    per = nacc // nranges
    for cc in range(c * per, (c + 1) * per):
        pn = 0.0
        ps = 0.0
        pr = 0.0
        pt = 0.0
        if has_ledger(D):
            for i in range(U(cc * n // nacc), U((cc + 1) * n // nacc)):
                if small[i]:
                    a, b, e, q = _kicked_powers(R, A, D, inv_m, inv_I, h, gz, i, i - U(lo), i - U(lo))
                    pn += a
                    ps += b
                    pr += e
                    pt += q
        acc[cc, 0] = pn
        acc[cc, 1] = ps
        acc[cc, 2] = pr
        acc[cc, 3] = pt


@njit(cache=True, inline="always")
def _store_block(buf, bq, nb, p, LR):
    """Evaluate the block and store the results of its first nb pairs as the
    records bq[k] of LR (NREC values per pair, its groups side by side)."""
    _pair_block(buf, p)
    for k in range(nb):
        o = U(bq[k]) * U(NREC)
        for g in range(NGROUP):
            for m in range(4):
                LR[o + U(4 * g + m)] = buf[_res_at(U(k)) + U(g) * UGROUP + U(m)]


@njit(cache=True, inline="always")
def _store_pair(buf, bq, nb, R, i, j, q, lx, ly, p, LR, hit):
    """Gather pair (i, j) into column nb of the block as pair q of LR (see
    :func:`_push`): hit[q] = 1 if the two overlap, else 0; a full block is
    evaluated and its results stored (:func:`_store_block`).  The new fill."""
    t = _gather(buf, nb, R, i, j, lx, ly)
    hit[q] = t
    bq[nb] = q
    nb += t
    if nb == UBLK:
        _store_block(buf, bq, nb, p, LR)
        return U0
    return nb


@njit(cache=True, inline="always")
def _large_results(R, large, lx, ly, p, LR, hit, buf, bq):
    """Every listed pair (large body b, partner large.index[q]), evaluated once:
    hit[q] = 1 where the two overlap, and then the results in row q of LR."""
    ids, start, index = large.ids, large.start, large.index
    nb = U0
    for b in range(ids.shape[0]):
        i = U(ids[b])
        for q in range(start[b], start[b + 1]):
            nb = _store_pair(buf, bq, nb, R, i, U(index[q]), U(q), lx, ly, p, LR, hit)
    if nb > U0:
        _store_block(buf, bq, nb, p, LR)


@njit(cache=True, parallel=True, error_model="numpy")
def _cross_results(R, lists, lx, ly, p, XR, xhit):
    """Every cross-range pair (lists.cross_i[q], lists.cross_j[q]) evaluated
    once, in parallel over the ranges of their i: xhit[q] and the results in
    row q of XR, which both ranges then add (:func:`_cross_shares`)."""
    ci, cj, start = lists.cross_i, lists.cross_j, lists.cross_i_start
    for c in prange(start.shape[0] - 1):
        buf = np.zeros(NROW * BLK)
        bq = np.empty(BLK, np.uint32)
        nb = U0
        end = U(start[c + 1])
        for q in range(U(start[c]), end):
            if q + UAHEAD < end:
                _prefetch_inputs(R, ci[q + UAHEAD])
                _prefetch_inputs(R, cj[q + UAHEAD])
            nb = _store_pair(buf, bq, nb, R, U(ci[q]), U(cj[q]), q, lx, ly, p, XR, xhit)
        if nb > U0:
            _store_block(buf, bq, nb, p, XR)


@njit(cache=True, inline="always")
def _cross_shares(A, D, lists, XR, xhit, c, lo):
    """Add range c's shares of its cross-range pairs that overlap, from their
    results in XR: i's share of the pairs listed in its rows, then j's share
    of the pairs whose j it holds, each in list order (A, D: the rows of the
    bodies from lo on)."""
    ci, cj, by_j = lists.cross_i, lists.cross_j, lists.cross_by_j
    istart, jstart = lists.cross_i_start, lists.cross_j_start
    for q in range(U(istart[c]), U(istart[c + 1])):
        if xhit[q]:
            i = U(ci[q])
            _add_i(A, D, i - lo, i - lo, XR, q * U(NREC), U(4))
    for q in range(U(jstart[c]), U(jstart[c + 1])):
        k = U(by_j[q])
        if xhit[k]:
            j = U(cj[k])
            _add_j(A, D, j - lo, j - lo, XR, k * U(NREC), U(4))


@njit(cache=True, inline="always")
def _large_partners_in_range(A, D, large, small, LR, hit, lo, hi):
    """Add the small partners' shares of the large pairs to the bodies lo <= j < hi
    (in list order, after their small-small pairs: the order of the sums is
    that of a serial loop over the large bodies' lists; A, D: the rows of the
    bodies from lo on)."""
    index = large.index
    for q in range(U0, U(index.shape[0])):
        j = U(index[q])
        if hit[q] and j >= U(lo) and j < U(hi) and small[j]:
            _add_j(A, D, j - U(lo), j - U(lo), LR, q * U(NREC), U(4))


@njit(cache=True, inline="always")
def _slot(ids, i):
    """Index of body i in the large bodies' ids."""
    for b in range(ids.shape[0]):
        if ids[b] == i:
            return b
    return -1


@njit(cache=True, error_model="numpy")
def _large_shares(large, small, LR, hit, AL, DL):
    """The large bodies' shares of their pairs (and both shares of a pair of
    two large bodies), in list order, into row b of AL (force, torque, count:
    the columns of A) and of DL (their dissipative parts) for large body b."""
    ids, start, index = large.ids, large.start, large.index
    for b in range(ids.shape[0]):
        for q in range(U(start[b]), U(start[b + 1])):
            if not hit[q]:
                continue
            _add_i(AL, DL, U(b), U(b), LR, q * U(NREC), U(4))
            j = U(index[q])
            if not small[j]:
                s = U(_slot(ids, j))
                _add_j(AL, DL, s, s, LR, q * U(NREC), U(4))


@njit(cache=True, inline="always")
def _keep_parts(D, i, S, d):
    """Row d of the force loop's sums S (columns S_DAMP ...) into body i's row of
    D (columns D_DAMP ...: the sliding torque before the rolling torque)."""
    for k in range(3):
        D[i, D_DAMP + k] = S[d, S_DAMP + k]
        D[i, D_SLIDE + k] = S[d, S_SLIDE + k]
        D[i, D_STORQUE + k] = S[d, S_STORQUE + k]
        D[i, D_ROLL + k] = S[d, S_ROLL + k]


@njit(cache=True, inline="always")
def _chunk_of(i, n, nacc):
    """The kick chunk (of nacc equal chunks of n bodies) that holds body i."""
    cc = i * nacc // n
    while cc * n // nacc > i:
        cc -= 1
    while (cc + 1) * n // nacc <= i:
        cc += 1
    return cc


@njit(cache=True, inline="always")
def _large_rows_in_range(A, large, AL, lo, hi):
    """The large bodies lo <= i < hi: their sums AL into their rows of A (the
    rows of the bodies from lo on)."""
    ids = large.ids
    for b in range(ids.shape[0]):
        i = ids[b]
        if lo <= i < hi:
            for m in range(N_ACC):
                A[i - lo, m] = AL[b, m]


@njit(cache=True, inline="always")
def _large_powers_in_range(bodies, step, large, Ar, DL, lo, hi, keep, PL):
    """The large bodies lo <= i < hi, with the ledger: their powers at v_{n+1}
    (their forces in Ar, the range's rows from lo on) into row b of PL (before
    the range's kick), and with ``keep`` their dissipative parts into bodies.D."""
    R, D, inv_m, inv_I = bodies.rows, bodies.D, bodies.inv_m, bodies.inv_I
    ids = large.ids
    if not has_ledger(D):
        return
    for b in range(ids.shape[0]):
        i = ids[b]
        if lo <= i < hi:
            PL[b, 0], PL[b, 1], PL[b, 2], PL[b, 3] = _kicked_powers(
                R, Ar, DL, inv_m, inv_I, 0.5 * step.dt, step.gz, U(i), U(i - lo), U(b))
            if keep:
                _keep_parts(D, i, DL, U(b))


@njit(cache=True, inline="always")
def _book_large_powers(large, PL, lo, hi, n, acc):
    """Add the powers PL of the large bodies lo <= i < hi to their chunks of acc,
    after the small bodies' sums (in the order of large.ids)."""
    ids = large.ids
    for b in range(ids.shape[0]):
        i = ids[b]
        if lo <= i < hi:
            cc = _chunk_of(i, n, acc.shape[0])
            for k in range(4):
                acc[cc, k] += PL[b, k]


@njit(cache=True, parallel=True, error_model="numpy")
def _ranges(bodies, step, p, lists, large, LR, hit, XR, xhit, AL, DL, ws, keep, second_kick):
    """The parallel region of :func:`compute_forces`: each range's forces and
    powers (with ``keep`` its forces and dissipative parts written to
    ``bodies.A`` and ``bodies.D``); with ``second_kick.on`` the second half
    kick of its chunks, which books the small bodies' powers
    (:func:`granmech.engine.verlet.kick_chunk`), else the powers alone
    (:func:`_range_powers`)."""
    R, A, D = bodies.rows, bodies.A, bodies.D
    inv_m, inv_I, small = bodies.inv_m, bodies.inv_I, bodies.small
    lx, ly, h, gz = step.lx, step.ly, 0.5 * step.dt, step.gz
    own_i, own_j, own_start = lists.own_i, lists.own_j, lists.own_start
    acc, dmax, bad = ws.acc, ws.dmax, ws.bad
    n = R.shape[0]
    nl = large.ids.shape[0]
    nled = D.shape[1]
    nchunks = own_start.shape[0] - 1
    per = acc.shape[0] // nchunks
    for c in prange(nchunks):
        lo = c * n // nchunks
        hi = (c + 1) * n // nchunks
        Ar = np.zeros((hi - lo, N_ACC))
        _large_rows_in_range(Ar, large, AL, lo, hi)
        Dr = np.zeros((hi - lo, nled))
        ulo = U(lo)
        buf = np.zeros(NROW * BLK)
        bi = np.empty(BLK, np.uint32)
        bj = np.empty(BLK, np.uint32)
        _pairs_in_blocks(R, own_i, own_j, own_start[c], own_start[c + 1],
                         lx, ly, p, Ar, Dr, ulo, buf, bi, bj)
        _cross_shares(Ar, Dr, lists, XR, xhit, c, ulo)
        _large_partners_in_range(Ar, Dr, large, small, LR, hit, lo, hi)
        PL = np.zeros((nl, 4))
        _large_powers_in_range(bodies, step, large, Ar, DL, lo, hi, keep, PL)
        if keep:
            A[lo:hi] = Ar
            for i in range(lo, hi):
                if nled > 0 and small[i]:
                    _keep_parts(D, i, Dr, U(i - lo))
        if second_kick.on:
            for cc in range(c * per, (c + 1) * per):
                kick_chunk(bodies, step, second_kick, dmax, bad, cc, Ar, Dr, lo, acc)
        else:
            _range_powers(R, Ar, Dr, inv_m, inv_I, small, h, gz, lo, c, nchunks, acc)
        _book_large_powers(large, PL, lo, hi, n, acc)


@njit(cache=True, error_model="numpy")
def compute_forces(bodies, step, p, lists, large, ws, keep, second_kick):
    """Forces, torques [N, N m] and contact counts of all pairs, summed by each
    body range in accumulator rows of its own and with ``keep`` written to
    ``bodies.A`` (a :data:`~granmech.engine.bundles.Bodies`; the
    pairs' inputs are read from ``bodies.rows``, see :func:`_gather`), for the
    step's box periods (0 for an open direction: the separation is then the
    plain difference, see :func:`granmech.engine.neighbors.minimum_image`)
    and the kernel parameters p.  With the ledger (``bodies.D`` has N_LEDGER
    columns), the power [W] of each dissipation channel at the velocities
    after the half kick with these forces (:func:`_kicked_powers`) into
    ``ws.acc`` (a row per chunk of the kick pass); with ``keep`` also each
    body's dissipative parts into bodies.D (they are otherwise summed in a
    scratch array of each range and not kept).  With ``second_kick.on``
    (a :data:`~granmech.engine.bundles.SecondKick`) each range then makes
    the second half kick of its bodies (:func:`granmech.engine.verlet.kick_chunk`,
    into ``ws.bad`` and ``ws.dmax``).

    ``lists`` is :meth:`granmech.engine.neighbors.NeighborList.kernel_lists`,
    ``large`` the large bodies' :data:`~granmech.engine.bundles.LargeLists`.
    The listed pairs that overlap are evaluated BLK at a time in SIMD lanes.

    First, serially, every pair of a large body is evaluated and the large
    bodies' shares are summed.  Then, in parallel, every pair across two
    ranges is evaluated once.  Last, one parallel region over the body
    ranges: each range adds the
    pairs inside it to both bodies, then i's share of the cross-range pairs
    listed in its rows, then j's share of the cross-range pairs whose j it
    holds (in list order), then its bodies' shares of the large pairs, and
    books its bodies' powers.  No range reads or writes another's bodies,
    so a range can kick its bodies as soon as it is done, and every body's
    sum is taken in a fixed order: the result is bit-identical whatever the
    number of threads.
    """
    R = bodies.rows
    nq = large.index.shape[0]
    nl = large.ids.shape[0]
    LR = np.empty(NREC * nq)
    hit = np.zeros(nq, np.uint64)
    AL = np.zeros((nl, N_ACC))
    DL = np.zeros((nl, bodies.D.shape[1]))
    if nq > 0:
        buf = np.zeros(NROW * BLK)
        bq = np.empty(BLK, np.uint32)
        _large_results(R, large, step.lx, step.ly, p, LR, hit, buf, bq)
        _large_shares(large, bodies.small, LR, hit, AL, DL)
    ncross = lists.cross_i_start[-1]
    XR = np.empty(NREC * ncross)
    xhit = np.zeros(ncross, np.uint64)
    _cross_results(R, lists, step.lx, step.ly, p, XR, xhit)
    _ranges(bodies, step, p, lists, large, LR, hit, XR, xhit, AL, DL, ws, keep, second_kick)
