"""Neighbour search (granmech.engine.neighbors): the cell/Verlet lists must find exactly
the pairs of a brute-force minimum-image search.

The reference (``reference_pairs``) is written here from the definition: a pair
is a candidate when its minimum-image distance (periodic in x and y, open in z)
is below r_i + r_j + skin (small-small) or r_i + r_j + skin_large (a pair with a
large body).  It is compared with the engine's lists and with the engine's own
``brute_force_pairs``.
"""

from __future__ import annotations

import numpy as np
import pytest

from conftest import R0
from granmech.engine.neighbors import NeighborList, brute_force_pairs
from granmech.state import Box

R = R0


def reference_pairs(x, radius, box, skin, skin_large, small_radius):
    """All i < j with minimum-image distance < r_i + r_j + cutoff (loops in numpy);
    one skin for all: :func:`reference_pairs_per_body` with h = skin/2."""
    return reference_pairs_per_body(x, radius, box, np.full(len(x), 0.5 * skin), skin_large,
                                    small_radius)


def as_set(p):
    return {tuple(map(int, r)) for r in p}


def check(x, radius, box, skin, skin_large=None, small_radius=None):
    """Build the engine's lists and compare them with the references; return the list."""
    skin_large = skin if skin_large is None else skin_large
    nl = NeighborList(radius, box, skin, skin_large, small_radius=small_radius)
    nl.build(x, radius)
    got = nl.pairs()
    srad = nl.small_radius
    ref = reference_pairs(x, radius, box, skin, skin_large, srad)
    assert got.ndim == 2 and got.shape[1] == 2
    assert np.all(got[:, 0] < got[:, 1])
    assert len(np.unique(got, axis=0)) == len(got)
    missing = as_set(ref) - as_set(got)
    extra = as_set(got) - as_set(ref)
    assert not missing, f"{len(missing)} pairs missed, e.g. {sorted(missing)[:5]}"
    assert not extra, f"{len(extra)} spurious pairs, e.g. {sorted(extra)[:5]}"
    if skin_large == skin:
        # the engine's own brute force agrees with the definition too
        assert as_set(brute_force_pairs(x, radius, box, skin)) == as_set(ref)
    return nl, ref


def faces_and_edges(box, rng, k):
    """Grains on and next to the periodic faces and corners, and beyond the nominal z bounds."""
    eps = [0.0, 1e-15, 1e-12 * box.lx, 0.01 * R, 0.5 * R]
    pts = []
    for e in eps:
        for (fx, fy) in ((e, None), (box.lx - e - 1e-16 * box.lx, None), (None, e),
                         (None, box.ly - e - 1e-16 * box.ly), (e, e), (box.lx * (1 - 1e-15), box.ly * (1 - 1e-15))):
            p = rng.uniform(0, 1, 3) * [box.lx, box.ly, box.zhi - box.zlo] + [0, 0, box.zlo]
            if fx is not None:
                p[0] = fx
            if fy is not None:
                p[1] = fy
            pts.append(p)
    pts = np.array(pts)[:k]
    # below zlo and above zhi: z is open
    pts[:4, 2] = [box.zlo - 0.3 * R, box.zlo - 2.1 * R, box.zhi + 0.2 * R, box.zhi + 1.9 * R]
    return pts


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_random_periodic_box_with_large_body(seed):
    """Random positions, grains at the faces, one radius-3R body and one 2.5R body."""
    rng = np.random.default_rng(seed)
    box = Box(lx=24 * R, ly=19 * R, zlo=0.0, zhi=20 * R)
    n = 900
    x = rng.uniform(0, 1, (n, 3)) * [box.lx, box.ly, box.zhi]
    x = np.concatenate([x, faces_and_edges(box, rng, 30)])
    radius = np.full(len(x), R)
    radius[5] = 3 * R       # the projectile
    radius[77] = 2.5 * R    # a second large body (large-large pairs by brute force)
    x[5] = [0.2 * R, box.ly - 0.4 * R, 10 * R]   # the projectile straddles a periodic corner
    x[77] = [2.0 * R, box.ly - 4.6 * R, 11 * R]  # close to it
    skin = 0.15 * R
    nl, ref = check(x, radius, box, skin)
    assert len(ref) > 1000
    assert (5, 77) in as_set(ref)
    # with a larger skin for the large bodies (the engine's default is skin_large = 1 R)
    check(x, radius, box, skin, skin_large=1.0 * R)


@pytest.mark.parametrize("seed", [3, 4])
def test_polydisperse_grains(seed):
    """Small bodies of different radii (all below 1.5 r_min): cutoff r_i + r_j + skin."""
    rng = np.random.default_rng(seed)
    box = Box(lx=20 * R, ly=20 * R, zlo=0.0, zhi=15 * R)
    n = 700
    x = rng.uniform(0, 1, (n, 3)) * [box.lx, box.ly, box.zhi]
    radius = rng.uniform(0.8 * R, 1.15 * R, n)
    check(x, radius, box, 0.2 * R)


@pytest.mark.parametrize("cells", [(2, 2), (3, 3), (3, 5), (4, 3), (5, 4)])
def test_small_boxes(cells):
    """Only 2-5 cells per side: neighbouring cells must not be scanned twice nor missed."""
    rng = np.random.default_rng(sum(cells))
    skin = 0.3 * R
    cs = 2 * R + skin
    box = Box(lx=(cells[0] + 0.4) * cs, ly=(cells[1] + 0.7) * cs, zlo=0.0, zhi=4 * cs)
    n = 160
    x = rng.uniform(0, 1, (n, 3)) * [box.lx, box.ly, box.zhi]
    x = np.concatenate([x, faces_and_edges(box, rng, 20)])
    radius = np.full(len(x), R)
    nl, ref = check(x, radius, box, skin)
    assert (nl.nx, nl.ny) == cells
    assert len(ref) > 50


def test_dense_lattice_at_cell_boundaries():
    """Grains on a lattice whose planes coincide with the cell boundaries (binning edge cases)."""
    skin = 0.15 * R
    cs = 2 * R + skin
    box = Box(lx=6 * cs, ly=5 * cs, zlo=0.0, zhi=5 * cs)
    g = np.arange(0, 6 * cs - 1e-12 * R, 0.5 * cs)
    gy = np.arange(0, 5 * cs - 1e-12 * R, 0.5 * cs)
    gz = np.arange(0, 5 * cs, 0.5 * cs)
    xx, yy, zz = np.meshgrid(g, gy, gz, indexing="ij")
    x = np.stack([xx.ravel(), yy.ravel(), zz.ravel()], axis=1)
    radius = np.full(len(x), R)
    nl, ref = check(x, radius, box, skin)
    assert len(ref) > 0


@pytest.mark.parametrize("seed", [5, 6])
def test_grains_far_above_fold_the_z_grid(seed):
    """Grains far above the nominal volume (ejecta): the z grid is folded, and
    grains folded into the same cell layer but far apart in z are not pairs."""
    rng = np.random.default_rng(seed)
    skin = 0.15 * R
    cs = 2 * R + skin
    box = Box(lx=12 * R, ly=12 * R, zlo=0.0, zhi=10 * R)
    n = 300
    x = rng.uniform(0, 1, (n, 3)) * [box.lx, box.ly, box.zhi]
    # ejecta: isolated, in pairs, and in a small clump, at heights up to 1e4 R
    far = []
    for h in (60 * R, 137.3 * R, 500 * R, 1e4 * R):
        base = rng.uniform(0, 1, 3) * [box.lx, box.ly, 0] + [0, 0, h]
        far.append(base)
        far.append(base + [1.9 * R, 0.1 * R, 0.05 * R])             # its touching partner
        far.append(base + [0.0, 0.0, 2 * R + 0.5 * skin])           # within the skin above
        far.append(base + [0.0, 0.0, 2 * R + 1.5 * skin])           # just out of reach
    # grains exactly one (folded) grid period above others: same folded cell, not neighbours
    for k in range(5):
        far.append(x[k] + [0, 0, 2 * 7 * cs])
        far.append(x[k] + [0, 0, 4 * 7 * cs])
    x = np.concatenate([x, np.array(far)])
    x[:, 0] %= box.lx
    x[:, 1] %= box.ly
    radius = np.full(len(x), R)
    nl, ref = check(x, radius, box, skin)
    refset = as_set(ref)
    i0 = n
    assert (i0, i0 + 1) in refset and (i0, i0 + 2) in refset and (i0, i0 + 3) not in refset
    # the folded grid is smaller than the unfolded extent would need
    span = x[:, 2].max() - x[:, 2].min()
    assert nl.stats.cells < nl.nx * nl.ny * span / cs


def test_projectile_far_above_and_below():
    """The large body away from all grains (before impact) and below them."""
    rng = np.random.default_rng(7)
    box = Box(lx=16 * R, ly=16 * R, zlo=0.0, zhi=16 * R)
    x = rng.uniform(0, 1, (400, 3)) * [box.lx, box.ly, box.zhi]
    radius = np.full(401, R)
    radius[-1] = 3 * R
    for zp in (box.zhi + 3.5 * R, box.zhi + 30 * R, -3.6 * R, 8 * R):
        xp = np.concatenate([x, [[8 * R, 8 * R, zp]]])
        check(xp, radius, box, 0.15 * R, skin_large=0.5 * R)


def test_rebuild_counts_and_new_positions():
    """A second build at moved positions gives that configuration's pairs; builds are counted."""
    rng = np.random.default_rng(8)
    box = Box(lx=14 * R, ly=14 * R, zlo=0.0, zhi=14 * R)
    x = rng.uniform(0, 1, (350, 3)) * [box.lx, box.ly, box.zhi]
    radius = np.full(350, R)
    skin = 0.2 * R
    nl = NeighborList(radius, box, skin)
    nl.build(x, radius)
    assert nl.stats.builds == 1
    x2 = x + rng.normal(0, 0.7 * R, x.shape)
    x2[:, 0] %= box.lx
    x2[:, 1] %= box.ly
    nl.build(x2, radius)
    assert nl.stats.builds == 2
    assert as_set(nl.pairs()) == as_set(reference_pairs(x2, radius, box, skin, skin, 1.5 * R))


def test_box_too_small_is_refused():
    """Minimum image needs a box at least twice the cutoff wide."""
    with pytest.raises(ValueError):
        NeighborList(np.full(3, R), Box(lx=3 * R, ly=10 * R, zlo=0, zhi=10 * R), 0.15 * R)
    with pytest.raises(ValueError):
        NeighborList(np.full(3, R), Box(lx=10 * R, ly=10 * R, zlo=0, zhi=10 * R), 0.0)


# ------------------------------------------------------------------ the flat lists
def test_flat_lists_split_by_body_range():
    """Own pairs lie inside their range; every cross pair crosses ranges, is
    grouped by the range of i, and is listed exactly once, in increasing order,
    under the range of j."""
    rng = np.random.default_rng(7)
    box = Box(lx=30 * R0, ly=30 * R0, zlo=0.0, zhi=30 * R0)
    x = rng.uniform(0, 30 * R0, (3000, 3))
    radius = np.full(len(x), R0)
    nl = NeighborList(radius, box, skin=0.3 * R0, nchunks=7)
    nl.build(x, radius)
    n, nc = len(x), nl.nchunks
    bounds = [c * n // nc for c in range(nc + 1)]
    rng_of = np.searchsorted(bounds, np.arange(n), side="right") - 1
    for c in range(nc):
        i = nl.own_i[nl.own_start[c]:nl.own_start[c + 1]]
        j = nl.own_j[nl.own_start[c]:nl.own_start[c + 1]]
        assert np.all(rng_of[i] == c) and np.all(rng_of[j] == c)
    m = nl.n_cross
    ci, cj = nl.cross_i[:m], nl.cross_j[:m]
    assert m > 100 and np.all(rng_of[ci] != rng_of[cj])
    for c in range(nc):
        assert np.all(rng_of[ci[nl.cross_i_start[c]:nl.cross_i_start[c + 1]]] == c)
    seen = []
    for c in range(nc):
        ks = nl.cross_by_j[nl.cross_j_start[c]:nl.cross_j_start[c + 1]]
        assert np.all(np.diff(ks) > 0) and np.all(rng_of[cj[ks]] == c)
        seen.extend(ks.tolist())
    assert sorted(seen) == list(range(m))


def test_spatial_order_is_a_morton_curve_of_the_cells():
    """spatial_order sorts the grains by the bit-interleaved (Z-curve) code of
    their cell coordinates, computed here independently; large bodies last."""
    rng = np.random.default_rng(3)
    box = Box(lx=24 * R0, ly=24 * R0, zlo=0.0, zhi=24 * R0)
    x = rng.uniform(0, 24 * R0, (800, 3))
    radius = np.full(len(x), R0)
    radius[5] = 3 * R0
    nl = NeighborList(radius, box, skin=0.15 * R0)
    perm = nl.spatial_order(x)
    assert sorted(perm.tolist()) == list(range(len(x))) and perm[-1] == 5
    _, _, _, _, cxyz = nl.bin(x)

    def code(c):
        out = 0
        for bit in range(10):
            for ax in range(3):
                out |= ((int(c[ax]) >> bit) & 1) << (3 * bit + ax)
        return out

    codes = [code(cxyz[i]) for i in perm[:-1]]
    assert codes == sorted(codes)


# ============================================================ per-body skins
def min_image(d, box):
    """Minimum-image separations (periodic in x and y)."""
    d = d.copy()
    d[:, 0] -= box.lx * np.round(d[:, 0] / box.lx)
    d[:, 1] -= box.ly * np.round(d[:, 1] / box.ly)
    return d


def reference_pairs_per_body(x, radius, box, half_skin, skin_large, small_radius):
    """All i < j with minimum-image distance below r_i + r_j + h_i + h_j
    (small-small; h: per-body half skins) or r_i + r_j + skin_large (a pair
    with a large body)."""
    n = len(x)
    small = radius <= small_radius
    out = []
    for i in range(n):
        d = x[i + 1:] - x[i]
        d[:, 0] -= box.lx * np.round(d[:, 0] / box.lx)
        d[:, 1] -= box.ly * np.round(d[:, 1] / box.ly)
        dist2 = np.einsum("ij,ij->i", d, d)
        extra = np.where(small[i] & small[i + 1:], half_skin[i] + half_skin[i + 1:], skin_large)
        rc = radius[i] + radius[i + 1:] + extra
        for j in np.flatnonzero(dist2 < rc * rc):
            out.append((i, i + 1 + j))
    return np.array(sorted(out), dtype=np.int64).reshape(-1, 2)


@pytest.mark.parametrize("seed", [5, 6])
def test_per_body_half_skins(seed):
    """Each small body k has its own half skin h_k: a pair is listed when its
    gap is below h_i + h_j (the large bodies keep skin_large)."""
    rng = np.random.default_rng(seed)
    box = Box(lx=20 * R, ly=18 * R, zlo=0.0, zhi=15 * R)
    x = rng.uniform(0, 1, (700, 3)) * [box.lx, box.ly, box.zhi]
    x = np.concatenate([x, faces_and_edges(box, rng, 20)])
    radius = np.full(len(x), R)
    radius[3] = 3 * R
    skin, skin_large = 0.4 * R, 1.0 * R
    hs = rng.choice([0.01 * R, 0.2 * R], len(x)) * rng.uniform(0.5, 1.0, len(x))
    nl = NeighborList(radius, box, skin, skin_large, quiet_skin=0.02 * R)
    nl.build(x, radius, half_skin=hs)
    assert np.array_equal(nl.half_skin, hs) and np.array_equal(nl.lim2, hs * hs)
    ref = reference_pairs_per_body(x, radius, box, hs, skin_large, 1.5 * R)
    assert len(ref) > 300
    assert as_set(nl.pairs()) == as_set(ref)
    small = radius <= 1.5 * R
    ss = ref[small[ref[:, 0]] & small[ref[:, 1]]]
    assert as_set(brute_force_pairs(x[small], radius[small], box, half_skin=hs[small])) == \
        as_set(np.searchsorted(np.flatnonzero(small), ss))
    # the uniform choice h = skin/2 is the one-skin list
    nl.build(x, radius, half_skin=np.full(len(x), skin / 2))
    assert as_set(nl.pairs()) == as_set(reference_pairs(x, radius, box, skin, skin_large, 1.5 * R))


def _grains_and_large_body(rng):
    """900 bodies placed at random in a 30 x 30 x 20 R box, body 0 a 3R one at
    (5, 5, 15) R: (box, x, radius)."""
    box = Box(lx=30 * R, ly=30 * R, zlo=0.0, zhi=20 * R)
    x = rng.uniform(0, 1, (900, 3)) * [box.lx, box.ly, box.zhi]
    radius = np.full(len(x), R)
    radius[0] = 3 * R
    x[0] = [5 * R, 5 * R, 15 * R]
    return box, x, radius


def _cells_around(nl, x, k, box):
    """Masks of the bodies surely within the 27 cells around body k's, and
    surely outside them."""
    dk = np.abs(min_image(x - x[k], box))
    cell = np.array([nl.cs_x, nl.cs_y, nl.cs_z])
    return np.all(dk < cell, axis=1), np.any(dk > 2 * cell, axis=1)


def test_adaptive_half_skins_follow_the_motion():
    """After a build, the next one gives the full half skin skin/2 to the grains
    within one cell of a grain that moved more than quiet_skin/4, and to those
    near the large body; quiet_skin/2 to the rest.  The list is that of these
    half skins."""
    rng = np.random.default_rng(11)
    box, x, radius = _grains_and_large_body(rng)
    skin, quiet, skin_large = 0.4 * R, 0.02 * R, 1.0 * R
    nl = NeighborList(radius, box, skin, skin_large, quiet_skin=quiet)
    nl.build(x, radius)
    assert np.all(nl.half_skin == skin / 2)        # the first build: no history
    nl.build(x, radius)                            # nothing moved: quiet except near the large body
    d_large = np.linalg.norm(min_image(x - x[0], box), axis=1)
    near_large = d_large < radius + 3 * R + skin_large + 2 * nl.cs_z
    assert np.all(nl.half_skin[near_large] == skin / 2)
    assert np.all(nl.half_skin[~near_large] == quiet / 2)
    # one grain far from the large body moves 0.3 quiet_skin, another 0.2 quiet_skin
    far = np.flatnonzero(~near_large & (x[:, 2] > 3 * R) & (x[:, 2] < 17 * R)
                         & (np.abs(x[:, 0] - 20 * R) < 5 * R) & (np.abs(x[:, 1] - 20 * R) < 5 * R))
    k, k2 = far[0], far[-1]
    x2 = x.copy()
    x2[k, 2] += 0.3 * quiet
    x2[k2, 2] += 0.2 * quiet
    nl.build(x2, radius)
    surely_near, surely_far = _cells_around(nl, x2, k, box)
    assert np.all(nl.half_skin[surely_near] == skin / 2)
    assert surely_near.sum() >= 3
    assert np.all(nl.half_skin[surely_far & ~near_large] == quiet / 2)   # k2 (0.2 < 1/4) is quiet
    assert nl.half_skin[k2] == quiet / 2 or not surely_far[k2]
    ref = reference_pairs_per_body(x2, radius, box, nl.half_skin, skin_large, 1.5 * R)
    assert as_set(nl.pairs()) == as_set(ref)


def test_first_build_told_which_bodies_move():
    """A first build has no displacements to go by: given the velocities, it
    counts the bodies with one as moving and gives the full half skin to the
    grains within one cell of a moving one and near the large body,
    quiet_skin/2 to the rest; the list is that of these half skins.
    Velocities of the wrong shape are refused."""
    rng = np.random.default_rng(12)
    box, x, radius = _grains_and_large_body(rng)
    skin, quiet, skin_large = 0.4 * R, 0.02 * R, 1.0 * R
    d_large = np.linalg.norm(min_image(x - x[0], box), axis=1)
    k = int(np.argmax(np.linalg.norm(min_image(x - [20 * R, 20 * R, 10 * R], box), axis=1) < 3 * R))
    assert k != 0
    v = np.zeros_like(x)
    v[k] = [0.0, 0.0, 1.0]
    nl = NeighborList(radius, box, skin, skin_large, quiet_skin=quiet)
    with pytest.raises(ValueError, match=r"velocity must have shape \(900, 3\)"):
        nl.build(x, radius, velocity=v[:-1])
    nl.build(x, radius, velocity=v)
    near_large = d_large < radius + 3 * R + skin_large + 2 * nl.cs_z
    surely_near, surely_far = _cells_around(nl, x, k, box)
    assert surely_near.sum() >= 3 and np.all(nl.half_skin[surely_near] == skin / 2)
    assert np.all(nl.half_skin[near_large] == skin / 2)
    assert np.all(nl.half_skin[surely_far & ~near_large] == quiet / 2)
    ref = reference_pairs_per_body(x, radius, box, nl.half_skin, skin_large, 1.5 * R)
    assert as_set(nl.pairs()) == as_set(ref)


def test_moving_bodies_listed_ahead_on_their_paths():
    """With velocities and lead > 0 a build lists each small body at
    x + v tau_k, tau_k = min(lead (skin/2) / v_max, lead h_k / |v_k|) (x, y
    wrapped): the fastest body lead h ahead, slower ones in proportion to their
    speed, none further than lead h_k (a fast one given the quiet skin), the
    large body where it is.  x_ref holds these positions and the list is that of
    the half skins at them."""
    rng = np.random.default_rng(13)
    box, x, radius = _grains_and_large_body(rng)
    skin, quiet, skin_large, lead = 0.4 * R, 0.02 * R, 1.0 * R, 0.75
    v = np.zeros_like(x)
    v[0] = [0.0, 0.0, -50.0]                       # the large body: never moved
    fast = int(np.argmin(np.abs(x[:, 0] - 0.01 * R) + 10 * (x[:, 2] < 3 * R) + 10 * (x[:, 2] > 17 * R)))
    v[1:50] = rng.normal(0.0, 1.0, (49, 3))        # slower ones
    v[fast] = [-20.0, 0.0, 0.0]                    # near x = 0, moving out: wraps
    nl = NeighborList(radius, box, skin, skin_large, quiet_skin=quiet, lead=lead)
    nl.build(x, radius, velocity=v)
    h = nl.half_skin
    sp = np.linalg.norm(v, axis=1)
    small = nl.small
    tau = lead * (skin / 2) / sp[small].max()
    t = np.minimum(tau, lead * h / np.where(sp > 0, sp, 1.0))
    expect = x + v * t[:, None]
    expect[~small] = x[~small]
    expect[:, :2] %= [box.lx, box.ly]
    np.testing.assert_allclose(nl.x_ref, expect, rtol=0, atol=1e-12 * R)
    assert h[fast] == skin / 2 and expect[fast, 0] > 29 * R     # lead h behind, wrapped
    np.testing.assert_allclose(np.linalg.norm(min_image(expect[[fast]] - x[[fast]], box)), lead * skin / 2)
    shift = np.linalg.norm(min_image(nl.x_ref - x, box), axis=1)
    assert np.all(shift <= lead * h * (1 + 1e-12))
    ref = reference_pairs_per_body(nl.x_ref, radius, box, h, skin_large, 1.5 * R)
    assert as_set(nl.pairs()) == as_set(ref)
    # imposed half skins: the fast body given the quiet one moves only lead h_k ahead
    hs = np.full(len(x), skin / 2)
    hs[fast] = quiet / 2
    nl.build(x, radius, half_skin=hs, velocity=v)
    np.testing.assert_allclose(np.linalg.norm(min_image(nl.x_ref[[fast]] - x[[fast]], box)),
                               lead * quiet / 2, rtol=1e-9)
    with pytest.raises(ValueError, match="lead"):
        NeighborList(radius, box, skin, skin_large, quiet_skin=quiet, lead=1.0)


def test_quiet_skin_is_validated():
    with pytest.raises(ValueError, match="quiet_skin"):
        NeighborList(np.full(3, R), Box(lx=10 * R, ly=10 * R, zlo=0, zhi=10 * R), 0.15 * R,
                     quiet_skin=0.2 * R)
