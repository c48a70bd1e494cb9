"""Tests of the porous-target builder (docs/model.md §3, granmech/target/)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

import granmech.target as T
from granmech.target import build as B, geometry as G, queues as Q
from granmech.material import SILICA, ParameterError
from granmech.state import Box, State
from granmech.target import build_target, describe, sphere_fraction_inside, target_checks

R = SILICA.radius
DELTA = SILICA.delta_equ()
DC = 2.0 * R - DELTA
TOL = 1e-12  # m, round-off allowed on a contact distance


def _periodic_kdtree(p, L):
    lz = p[:, 2].max() + 100 * R
    return cKDTree(p, boxsize=[L, L, lz])


def _min_image(d, L):
    d = d.copy()
    d[..., :2] -= L * np.round(d[..., :2] / L)
    return d


@pytest.fixture(scope="module")
def small():
    """A 16 R box at the densest paper filling factor, default options."""
    return build_target(SILICA, 0.347, side_R=16, seed=7)


# ----------------------------------------------------------------- package
def test_public_names():
    """The names the rest of the package imports from granmech.target."""
    for name in ("build_target", "describe", "n_grains_for", "settle_check", "target_checks",
                 "sphere_fraction_inside", "PHI_MAX", "surface_mode", "validate_params", "Target",
                 "MIN_SIDE_R", "SURFACE_CORRECTIONS", "DEFAULT_SURFACE_CORRECTION"):
        assert hasattr(T, name), name
    assert set(T.__all__) <= set(dir(T))
    assert T.PHI_MAX == B.PHI_MAX and T.surface_mode(True) == T.DEFAULT_SURFACE_CORRECTION


def test_module_layering():
    """Modules of granmech.target import only those below them, and no private name."""
    import ast
    from pathlib import Path

    order = ["geometry", "queues", "growth", "checks", "build", "settle"]
    root = Path(T.__file__).parent
    assert sorted(p.stem for p in root.glob("*.py")) == sorted(order + ["__init__"])
    for rank, mod in enumerate(order):
        for node in ast.walk(ast.parse((root / f"{mod}.py").read_text())):
            if isinstance(node, ast.ImportFrom) and node.level == 1:
                assert order.index(node.module) < rank, (mod, node.module)
                assert not any(a.name.startswith("_") for a in node.names), (mod, node.module)


# ----------------------------------------------------------------- geometry
def test_sphere_fraction_inside():
    r, lz = 5.0, 20.0
    assert sphere_fraction_inside(10.0, r, lz) == 1.0
    assert sphere_fraction_inside(5.0, r, lz) == 1.0
    assert sphere_fraction_inside(0.0, r, lz) == pytest.approx(0.5)
    assert sphere_fraction_inside(20.0, r, lz) == pytest.approx(0.5)
    # cap of height h = 4: pi h^2 (3r - h)/3
    assert sphere_fraction_inside(1.0, r, lz) == pytest.approx(1 - math.pi * 16 * 11 / 3 / (4 / 3 * math.pi * 125))
    # compiled scalar version agrees
    for z in (0.3, 1.0, 4.2, 10.0, 17.5):
        assert G.fraction_inside(z, r, lz) == pytest.approx(float(sphere_fraction_inside(z, r, lz)), abs=1e-14)
    # Monte Carlo
    rng = np.random.default_rng(0)
    u = rng.normal(size=(200000, 3))
    u *= (rng.random(200000) ** (1 / 3) / np.linalg.norm(u, axis=1))[:, None] * r
    z0 = 2.0
    mc = np.mean((u[:, 2] + z0 >= 0) & (u[:, 2] + z0 <= lz))
    assert sphere_fraction_inside(z0, r, lz) == pytest.approx(mc, abs=0.005)


# ------------------------------------------------------------ queue kernels
def test_bucket_queue_against_reference():
    """Random insert / increment / remove-min on the bucket queue vs a plain dict."""
    rng = np.random.default_rng(1)
    n, nb = 400, 60
    arr, bpos = np.zeros(n, np.int64), np.full(n, -1, np.int64)
    bstart, meta = np.zeros(nb + 2, np.int64), np.zeros(1, np.int64)
    ref: dict[int, int] = {}
    nxt = 0
    for _ in range(3000):
        op = rng.random()
        if (op < 0.3 or not ref) and nxt < n:
            k = int(rng.integers(1, 30))
            Q.bq_insert(nxt, k, arr, bpos, bstart, meta)
            ref[nxt] = k
            nxt += 1
        elif op < 0.85 and ref:
            x = int(rng.choice(list(ref)))
            if ref[x] < nb - 1:
                Q.bq_increment(x, ref[x], arr, bpos, bstart, meta)
                ref[x] += 1
        elif ref:
            c = Q.bq_min(bstart, meta)
            assert c == min(ref.values())
            members = arr[bstart[c]:bstart[c + 1]]
            assert set(members.tolist()) == {g for g, v in ref.items() if v == c}
            x = int(members[rng.integers(len(members))])
            Q.bq_remove_min(x, c, arr, bpos, bstart)
            del ref[x]
        # invariants: every member sits in the bucket of its key, positions consistent
        top = meta[0]
        for b in range(1, top + 1):
            for idx in range(bstart[b], bstart[b + 1]):
                g = int(arr[idx])
                assert bpos[g] == idx and ref[g] == b
        assert bstart[top + 1] - bstart[1] == len(ref)
    if not ref:
        assert Q.bq_min(bstart, meta) == -1


def test_heap_against_reference():
    rng = np.random.default_rng(2)
    n = 300
    heap, hpos, key = np.zeros(n, np.int64), np.full(n, -1, np.int64), np.zeros(n)
    size = 0
    live = set()
    for i in range(n):
        key[i] = rng.random() * 10
        heap[size] = i
        hpos[i] = size
        size += 1
        Q.hp_sift_up(size - 1, heap, hpos, key)
        live.add(i)
        if rng.random() < 0.5:
            j = int(rng.choice(list(live)))
            key[j] += rng.random() * 3
            Q.hp_sift_down(hpos[j], heap, hpos, key, size)
        if rng.random() < 0.2:
            top = int(heap[0])
            assert top == min(live, key=lambda g: (key[g], g))
            size = Q.hp_pop(heap, hpos, key, size)
            live.remove(top)
        for g in live:
            assert heap[hpos[g]] == g


# ------------------------------------------------------------ the builder
def test_filling_factor_and_size(small):
    n_req = round(0.347 * 16 ** 3 / (4 / 3 * math.pi))
    assert small.n == n_req == small.params["n_requested"]
    c = small.checks
    # achieved phi equals the request to the rounding of N
    assert abs(c["filling_factor"] - 0.347) <= 0.5 * SILICA.grain_volume / (16 * R) ** 3 + 1e-15
    assert small.positions.shape == (n_req, 3)
    assert small.box == Box(lx=16 * R, ly=16 * R, zlo=0.0, zhi=16 * R)
    assert c["n_grains"] == n_req and c["n_blocked"] >= 0
    assert small.build_time_s > 0


def test_geometry_contacts_tree(small):
    p, L = small.positions, small.box.lx
    assert np.all((p[:, :2] >= 0) & (p[:, :2] < L))
    assert p[:, 2].min() >= R and p[:, 2].max() <= 16 * R - R
    c = small.checks
    assert c["max_overlap"] <= DELTA + TOL
    assert c["max_overlap"] == pytest.approx(DELTA, abs=TOL)
    # a tree: N - 1 contacts, connected, coordination 2(N - 1)/N
    assert c["is_tree"] and c["n_contacts"] == small.n - 1 and c["n_components"] == 1
    assert c["coordination_mean"] == pytest.approx(2 * (small.n - 1) / small.n)
    assert c["n_isolated"] == 0
    # every grain but the first has an earlier grain at the contact distance, and
    # no other centre is closer than 2R
    tree = _periodic_kdtree(p, L)
    pairs = tree.query_pairs(2 * R, output_type="ndarray")
    d = np.linalg.norm(_min_image(p[pairs[:, 0]] - p[pairs[:, 1]], L), axis=1)
    close = d < 2 * R
    assert np.all(np.abs(d[close] - DC) <= TOL)
    later = np.maximum(pairs[close, 0], pairs[close, 1])
    assert set(later.tolist()) == set(range(1, small.n))


def test_local_counts_match_bruteforce(small):
    p, L = small.positions, small.box.lx
    tree = _periodic_kdtree(p, L)
    brute = tree.query_ball_point(p, 5 * R, return_length=True)
    assert np.array_equal(small.local_counts, brute)
    assert np.array_equal(small.checks["local_counts"], brute)


def test_mirror_selection_counts_match_bruteforce(small):
    """The default correction counts the images of the centres in z = R and z = Lz - R."""
    assert small.params["surface_correction"] == "mirror"
    p, L, lz = small.positions, small.box.lx, small.box.zhi
    lo = p.copy()
    lo[:, 2] = 2 * R - p[:, 2]
    hi = p.copy()
    hi[:, 2] = 2 * (lz - R) - p[:, 2]
    allp = np.vstack([p, lo, hi])
    allp[:, 2] += 2 * lz
    tree = cKDTree(allp, boxsize=[L, L, 5 * lz])
    q = p.copy()
    q[:, 2] += 2 * lz
    brute = tree.query_ball_point(q, 5 * R, return_length=True)
    assert np.array_equal(small.selection_counts, brute)


@pytest.mark.parametrize("mode", ["none", "fraction", "fraction_volume"])
def test_other_modes_valid(mode):
    t = build_target(SILICA, 0.307, side_R=14, seed=3, surface_correction=mode)
    tree = _periodic_kdtree(t.positions, t.box.lx)
    assert np.array_equal(t.local_counts, tree.query_ball_point(t.positions, 5 * R, return_length=True))
    assert np.array_equal(t.selection_counts, t.local_counts)
    assert t.checks["is_tree"] and t.checks["max_overlap"] <= DELTA + TOL
    assert t.params["surface_correction"] == mode


def test_periodic_attachment_across_faces(small):
    p, L = small.positions, small.box.lx
    tree = _periodic_kdtree(p, L)
    pairs = tree.query_pairs(2 * R, output_type="ndarray")
    raw = p[pairs[:, 0]] - p[pairs[:, 1]]
    across = np.any(np.abs(raw[:, :2]) > L / 2, axis=1)
    assert across.sum() >= 5  # contacts through the x or y faces exist
    d = np.linalg.norm(_min_image(raw[across], L), axis=1)
    assert np.all(np.abs(d - DC) <= TOL)


def test_determinism_and_progress(small, monkeypatch):
    again = build_target(SILICA, 0.347, side_R=16, seed=7)
    assert np.array_equal(again.positions, small.positions)
    other = build_target(SILICA, 0.347, side_R=16, seed=8)
    assert not np.array_equal(other.positions[:50], small.positions[:50])
    # running in chunks (progress reports) does not change the result
    monkeypatch.setattr(B, "PROGRESS_CHUNK", 97)
    seen = []
    chunked = build_target(SILICA, 0.347, side_R=16, seed=7, progress=lambda n, tot: seen.append((n, tot)))
    assert np.array_equal(chunked.positions, small.positions)
    assert seen[-1] == (small.n, small.n) and len(seen) == math.ceil(small.n / 97)
    assert all(a[0] < b[0] for a, b in zip(seen, seen[1:]))


def test_height_and_state():
    t = build_target(SILICA, 0.191, side_R=12, height_R=30, seed=1)
    assert t.box.zhi == pytest.approx(30 * R) and t.box.lx == pytest.approx(12 * R)
    assert t.n == round(0.191 * 12 * 12 * 30 / (4 / 3 * math.pi))
    assert t.positions[:, 2].max() <= 29 * R
    s = t.to_state()
    assert isinstance(s, State) and s.n == t.n
    assert np.array_equal(s.x, t.positions) and np.all(s.radius == R) and np.all(s.v == 0)
    assert s.box == t.box


def test_phi_z_flat_in_interior():
    """Centre-density slabs (3R) of the bulk agree with their mean within 3 Poisson sigma.

    Poisson counting noise is an upper bound: the growth picks the emptiest
    place and makes the packing sub-Poisson (the measured scatter is 0.2-0.7 of
    Poisson, docs/target.md), which is checked too.
    """
    t = build_target(SILICA, 0.267, side_R=30, height_R=60, seed=4)
    c = t.checks
    z, phi = c["z_slab_R"], c["phi_z"]
    inner = (z > 1 + 3 + 5) & (z < 60 - 1 - 3 - 5)
    assert inner.sum() >= 10
    mean = phi[inner].mean()
    thickness = (60 - 2) * R / len(phi)
    n_exp = mean / SILICA.grain_volume * (30 * R) ** 2 * thickness
    sigma = 1 / math.sqrt(n_exp)
    rel = phi[inner] / mean - 1
    assert np.all(np.abs(rel) < 3 * sigma), (rel, sigma)
    assert rel.std() < sigma
    assert abs(c["phi_bulk"] / 0.267 - 1) < 0.03
    # the exact-volume profile integrates to N V_grain
    assert np.sum(c["phi_z_volume"]) * (30 * R) ** 2 * 60 * R / len(c["phi_z_volume"]) == pytest.approx(
        t.n * SILICA.grain_volume, rel=1e-9)


def test_surface_correction_removes_dense_skins():
    """Correction on: both 3R skins within 5 % of the bulk (centre density); off: > +20 %.

    Box 60 x 60 x 30 R at phi = 0.267: about 1200 centres per skin; the scatter
    of a skin between seeds is ~1.3 % (docs/target.md), the systematic
    remainder +2.7 %.
    """
    on = build_target(SILICA, 0.267, side_R=60, height_R=30, seed=5).checks
    off = build_target(SILICA, 0.267, side_R=60, height_R=30, seed=5, surface_correction=False).checks
    assert abs(on["skin_top_rel"]) < 0.05 and abs(on["skin_bottom_rel"]) < 0.05, describe(on)
    assert off["skin_top_rel"] > 0.20 and off["skin_bottom_rel"] > 0.20, describe(off)
    assert on["surface_correction"] == "mirror" and off["surface_correction"] == "none"


# ------------------------------------------------------------ errors
@pytest.mark.parametrize("kwargs, words", [
    (dict(phi=0.0), ["phi", "dimensionless"]),
    (dict(phi=-0.1), ["phi", "dimensionless"]),
    (dict(phi=0.5), ["phi", "dimensionless", "0.36"]),
    (dict(phi=float("nan")), ["phi"]),
    (dict(side_R=11.9), ["side_R", "grain radius R"]),
    (dict(height_R=10), ["height_R", "grain radius R"]),
    (dict(seed=-1), ["seed", "integer"]),
    (dict(seed=1.5), ["seed", "integer"]),
    (dict(max_tries=0), ["max_tries", "directions"]),
    (dict(max_tries=2.5), ["max_tries"]),
    (dict(local_radius_R=0), ["local_radius_R", "grain radius R"]),
    (dict(local_radius_R=9, side_R=16), ["local_radius_R", "grain radius R"]),
    (dict(surface_correction="sideways"), ["surface_correction"]),
])
def test_bad_inputs(kwargs, words):
    args = dict(phi=0.2, side_R=16)
    args.update(kwargs)
    with pytest.raises(ParameterError) as e:
        build_target(SILICA, **args)
    for w in words:
        assert w in str(e.value)


def test_stall_raises():
    with pytest.raises(RuntimeError, match="stalled"):
        build_target(SILICA, 0.36, side_R=12, seed=0, max_tries=1)


def test_violation_raises(monkeypatch):
    real = B.target_checks

    def bad(*a, **k):
        c = real(*a, **k)
        c["max_overlap"] = 2 * DELTA
        return c

    monkeypatch.setattr(B, "target_checks", bad)
    with pytest.raises(RuntimeError, match="overlap"):
        build_target(SILICA, 0.2, side_R=12, seed=0)


# ------------------------------------------------------------ checks on any packing
def test_target_checks_hand_made():
    L = 20 * R
    box = Box(lx=L, ly=L, zlo=0.0, zhi=20 * R)
    # a pair in contact through the x face, one isolated grain, one overlapping pair
    p = np.array([[0.5 * R, 5 * R, 10 * R], [L - 1.5 * R + DELTA, 5 * R, 10 * R],
                  [10 * R, 10 * R, 10 * R],
                  [10 * R, 15 * R, 5 * R], [10 * R, 15 * R - 1.5 * R, 5 * R]])
    c = target_checks(p, box, SILICA)
    assert c["n_grains"] == 5 and c["n_contacts"] == 2 and c["n_isolated"] == 1
    assert c["max_overlap"] == pytest.approx(0.5 * R, rel=1e-9)
    assert c["n_components"] == 3 and not c["is_tree"]
    assert list(c["coordination_hist"]) == [1, 4]
    assert c["filling_factor"] == pytest.approx(5 * SILICA.grain_volume / (L * L * 20 * R))
    assert c["min_z"] == pytest.approx(5 * R) and c["max_z"] == pytest.approx(10 * R)
    assert c["local_counts"].tolist() == [2, 2, 1, 2, 2]
    txt = describe(c)
    assert "coordination" in txt and "filling factor" in txt
