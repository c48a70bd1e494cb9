"""Compiled growth kernels of the porous target (docs/model.md §3 steps 1-5, docs/target.md).

The whole growth runs in :func:`grow`; :func:`granmech.target.build.build_target`
allocates the arrays and calls it.  Shared arrays (lengths in m):

* ``fp`` (float64): L, Lz, R, contact distance 2R - delta_equ, r_loc,
  cell_xy, cell_z, zmin = R, zmax = Lz - R, lower and upper plane of the
  surface correction.
* ``ip`` (int64): n_cell_xy, n_cell_z, counting reach in cells (xy, z),
  max_tries, mode (:data:`MODE_NONE`, :data:`MODE_FRACTION`, :data:`MODE_MIRROR`).
* ``sc`` (int64 statistics): n_placed, n_blocked, heap size, directions tried,
  outside [zmin, zmax], overlapping.
* ``meta``: top bucket of the bucket queue (:mod:`granmech.target.queues`).
* per grain: ``pos`` (m), ``counts`` (selection count), ``raw`` (centres within
  r_loc, itself included), ``frac`` (fraction of the counting sphere between
  the planes), ``qtype`` (which queue holds it).
* cell grid: ``head`` / ``nxt`` insert-only linked lists; ``bx, by, bz`` scratch.
"""

from __future__ import annotations

import math

from numba import njit

from .geometry import axis_cells, cell_index, fraction_inside, min_image, wrap
from .queues import bq_increment, bq_insert, bq_min, bq_remove_min, hp_pop, hp_sift_down, hp_sift_up

#: Kernel codes of the surface-correction modes (``ip[5]``).
MODE_NONE, MODE_FRACTION, MODE_MIRROR = 0, 1, 2
_DEAD, _IN_BUCKETS, _IN_HEAP = 0, 1, 2


@njit(cache=True)
def is_free(x, y, z, parent, pos, head, nxt, fp, ip, bx, by, bz):
    """True when no centre other than ``parent`` lies closer than 2R to (x, y, z)."""
    L = fp[0]
    r2 = (2.0 * fp[2]) ** 2
    ncxy, ncz = ip[0], ip[1]
    cx = cell_index(x, fp[5], ncxy)
    cy = cell_index(y, fp[5], ncxy)
    cz = cell_index(z, fp[6], ncz)
    mx = axis_cells(cx, 1, ncxy, True, bx)
    my = axis_cells(cy, 1, ncxy, True, by)
    mz = axis_cells(cz, 1, ncz, False, bz)
    for a in range(mz):
        for b in range(my):
            for c in range(mx):
                i = head[(bz[a] * ncxy + by[b]) * ncxy + bx[c]]
                while i >= 0:
                    if i != parent:
                        dx = min_image(pos[i, 0] - x, L)
                        dy = min_image(pos[i, 1] - y, L)
                        dz = pos[i, 2] - z
                        if dx * dx + dy * dy + dz * dz < r2:
                            return False
                    i = nxt[i]
    return True


@njit(cache=True)
def count_around(x, y, z, real, pos, counts, raw, frac, qtype, head, nxt, arr, bpos, bstart, meta,
                 heap, hpos, key, sc, fp, ip, bx, by, bz):
    """Add one to the selection count of every placed grain within r_loc of the point
    (x, y, z) [m], re-ordering the queues, and to its raw count when ``real`` (the point is a
    grain, not a mirror image); returns how many grains there were."""
    L = fp[0]
    rl2 = fp[4] * fp[4]
    ncxy, ncz = ip[0], ip[1]
    cx = cell_index(x, fp[5], ncxy)
    cy = cell_index(y, fp[5], ncxy)
    cz = cell_index(z, fp[6], ncz)
    mx = axis_cells(cx, ip[2], ncxy, True, bx)
    my = axis_cells(cy, ip[2], ncxy, True, by)
    mz = axis_cells(cz, ip[3], ncz, False, bz)
    m = 0
    for a in range(mz):
        for b in range(my):
            for c in range(mx):
                i = head[(bz[a] * ncxy + by[b]) * ncxy + bx[c]]
                while i >= 0:
                    dx = min_image(pos[i, 0] - x, L)
                    dy = min_image(pos[i, 1] - y, L)
                    dz = pos[i, 2] - z
                    if dx * dx + dy * dy + dz * dz <= rl2:
                        m += 1
                        counts[i] += 1
                        if real:
                            raw[i] += 1
                        if qtype[i] == _IN_BUCKETS:
                            bq_increment(i, counts[i] - 1, arr, bpos, bstart, meta)
                        elif qtype[i] == _IN_HEAP:
                            key[i] = counts[i] / frac[i]
                            hp_sift_down(hpos[i], heap, hpos, key, sc[2])
                    i = nxt[i]
    return m


@njit(cache=True)
def add_grain(j, x, y, z, pos, counts, raw, frac, qtype, head, nxt, arr, bpos, bstart, meta,
              heap, hpos, key, sc, fp, ip, bx, by, bz):
    """Place grain j at (x, y, z) [m]: update the counts within r_loc, the grid and the queues."""
    ncxy, ncz = ip[0], ip[1]
    mode = ip[5]
    m = count_around(x, y, z, True, pos, counts, raw, frac, qtype, head, nxt, arr, bpos, bstart, meta,
                     heap, hpos, key, sc, fp, ip, bx, by, bz)
    raw[j] = m + 1
    if mode == MODE_MIRROR:  # mirror images in the planes z = fp[9] and z = fp[10]
        for plane in (fp[9], fp[10]):
            h = abs(z - plane)
            if h <= fp[4]:
                m += count_around(x, y, 2.0 * plane - z, False, pos, counts, raw, frac, qtype, head, nxt,
                                  arr, bpos, bstart, meta, heap, hpos, key, sc, fp, ip, bx, by, bz)
                if 2.0 * h <= fp[4]:  # its own image
                    m += 1
    cx = cell_index(x, fp[5], ncxy)
    cy = cell_index(y, fp[5], ncxy)
    cz = cell_index(z, fp[6], ncz)
    pos[j, 0] = x
    pos[j, 1] = y
    pos[j, 2] = z
    cell = (cz * ncxy + cy) * ncxy + cx
    nxt[j] = head[cell]
    head[cell] = j
    counts[j] = m + 1
    f = fraction_inside(z - fp[9], fp[4], fp[10] - fp[9])
    frac[j] = f
    if mode == MODE_FRACTION and f < 1.0:
        qtype[j] = _IN_HEAP
        key[j] = counts[j] / f
        n = sc[2]
        heap[n] = j
        hpos[j] = n
        sc[2] = n + 1
        hp_sift_up(n, heap, hpos, key)
    else:
        qtype[j] = _IN_BUCKETS
        bq_insert(j, counts[j], arr, bpos, bstart, meta)
    sc[0] = j + 1


@njit(cache=True)
def grow(rng, n_stop, pos, counts, raw, frac, qtype, head, nxt, arr, bpos, bstart, meta,
         heap, hpos, key, sc, fp, ip, bx, by, bz):
    """Grow the target until n_stop grains are placed.  Returns 0, or 1 when every grain is blocked."""
    L, dc, zmin, zmax = fp[0], fp[3], fp[7], fp[8]
    max_tries = ip[4]
    if sc[0] == 0 and n_stop > 0:
        x = rng.random() * L
        y = rng.random() * L
        z = zmin + rng.random() * (zmax - zmin)
        add_grain(0, wrap(x, L), wrap(y, L), z, pos, counts, raw, frac, qtype, head, nxt, arr, bpos,
                  bstart, meta, heap, hpos, key, sc, fp, ip, bx, by, bz)
    while sc[0] < n_stop:
        # ---- step 3: the candidate of lowest (corrected) local filling factor
        cmin = bq_min(bstart, meta)
        hsize = sc[2]
        if cmin < 0 and hsize == 0:
            return 1
        from_heap = False
        nb = 0
        if cmin >= 0:
            nb = bstart[cmin + 1] - bstart[cmin]
        if cmin < 0:
            from_heap = True
        elif hsize > 0:
            kh = key[heap[0]]
            if kh < cmin:
                from_heap = True
            elif kh == cmin:
                from_heap = rng.integers(0, nb + 1) == nb
        if from_heap:
            p = heap[0]
        else:
            p = arr[bstart[cmin] + rng.integers(0, nb)]
        # ---- step 4: attach a grain in a random direction
        placed = False
        for t in range(max_tries):
            sc[3] += 1
            cth = 2.0 * rng.random() - 1.0
            sth = math.sqrt(max(0.0, 1.0 - cth * cth))
            ph = 2.0 * math.pi * rng.random()
            z = pos[p, 2] + dc * cth
            if z < zmin or z > zmax:
                sc[4] += 1
                continue
            x = wrap(pos[p, 0] + dc * sth * math.cos(ph), L)
            y = wrap(pos[p, 1] + dc * sth * math.sin(ph), L)
            if not is_free(x, y, z, p, pos, head, nxt, fp, ip, bx, by, bz):
                sc[5] += 1
                continue
            add_grain(sc[0], x, y, z, pos, counts, raw, frac, qtype, head, nxt, arr, bpos, bstart,
                      meta, heap, hpos, key, sc, fp, ip, bx, by, bz)
            placed = True
            break
        if not placed:
            if from_heap:
                sc[2] = hp_pop(heap, hpos, key, sc[2])
            else:
                bq_remove_min(p, cmin, arr, bpos, bstart)
            qtype[p] = _DEAD
            sc[1] += 1
    return 0
