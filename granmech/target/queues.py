"""Priority structures of the target growth: a bucket queue and an indexed binary min-heap.

Both hold grain indices keyed by their selection count (docs/target.md,
"Speed: data structures"; docs/model.md §3 step 3).

Bucket queue (integer keys): one array ``arr`` sorted by bucket; bucket b
occupies ``arr[bstart[b]:bstart[b+1]]``, ``bpos[x]`` is the position of grain x
in ``arr``; bucket 0 collects the removed (blocked) grains.  ``meta[0]`` is the
highest bucket in use; ``bstart[b]`` for ``b > meta[0] + 1`` is stale until it
grows.  Increment = one swap, insertion = one move per higher bucket, minimum =
a scan to the lowest occupied bucket.

Heap (real keys ``key[x]``): ``heap[:size]`` ordered by ``(key, index)``,
``hpos[x]`` the slot of grain x (-1 when absent).  Keys only increase, so an
update is a sift-down.
"""

from __future__ import annotations

from numba import njit


# ------------------------------------------------------------ bucket queue
@njit(cache=True)
def _bq_raise_top(newtop, bstart, meta):
    top = meta[0]
    if newtop > top:
        end = bstart[top + 1]
        for b in range(top + 2, newtop + 2):
            bstart[b] = end
        meta[0] = newtop


@njit(cache=True)
def bq_insert(x, k, arr, bpos, bstart, meta):
    """Insert grain x into bucket k (shifts one element per higher bucket)."""
    _bq_raise_top(k, bstart, meta)
    top = meta[0]
    f = bstart[top + 1]
    for b in range(top, k, -1):
        s = bstart[b]
        if s < f:
            y = arr[s]
            arr[f] = y
            bpos[y] = f
        bstart[b + 1] += 1
        f = s
    arr[f] = x
    bpos[x] = f
    bstart[k + 1] += 1


@njit(cache=True)
def bq_increment(x, c, arr, bpos, bstart, meta):
    """Move grain x from bucket c to bucket c + 1 (one swap)."""
    _bq_raise_top(c + 1, bstart, meta)
    last = bstart[c + 1] - 1
    y = arr[last]
    px = bpos[x]
    arr[px] = y
    bpos[y] = px
    arr[last] = x
    bpos[x] = last
    bstart[c + 1] -= 1


@njit(cache=True)
def bq_remove_min(x, c, arr, bpos, bstart):
    """Move grain x of the lowest occupied bucket c to bucket 0 (removed)."""
    s = bstart[c]
    y = arr[s]
    px = bpos[x]
    arr[px] = y
    bpos[y] = px
    arr[s] = x
    bpos[x] = s
    for b in range(1, c + 1):
        bstart[b] = s + 1


@njit(cache=True)
def bq_min(bstart, meta):
    """Lowest occupied bucket (>= 1), or -1 when the queue is empty."""
    for b in range(1, meta[0] + 1):
        if bstart[b] < bstart[b + 1]:
            return b
    return -1


# ------------------------------------------------------------ indexed heap
@njit(cache=True, inline="always")
def _hp_less(a, b, key):
    return key[a] < key[b] or (key[a] == key[b] and a < b)


@njit(cache=True)
def hp_sift_up(i, heap, hpos, key):
    """Move the element in slot i up to its place (after an insertion at slot i)."""
    x = heap[i]
    while i > 0:
        p = (i - 1) >> 1
        y = heap[p]
        if _hp_less(x, y, key):
            heap[i] = y
            hpos[y] = i
            i = p
        else:
            break
    heap[i] = x
    hpos[x] = i


@njit(cache=True)
def hp_sift_down(i, heap, hpos, key, size):
    """Move the element in slot i down to its place (after its key increased)."""
    x = heap[i]
    while True:
        c = 2 * i + 1
        if c >= size:
            break
        if c + 1 < size and _hp_less(heap[c + 1], heap[c], key):
            c += 1
        y = heap[c]
        if _hp_less(y, x, key):
            heap[i] = y
            hpos[y] = i
            i = c
        else:
            break
    heap[i] = x
    hpos[x] = i


@njit(cache=True)
def hp_pop(heap, hpos, key, size):
    """Remove the top of the heap; returns the new size."""
    hpos[heap[0]] = -1
    size -= 1
    if size > 0:
        heap[0] = heap[size]
        hpos[heap[0]] = 0
        hp_sift_down(0, heap, hpos, key, size)
    return size
