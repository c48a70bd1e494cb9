"""Collision sweeps on the study layer (docs/study.md, "Collision sweeps") and the end rule's
crossing-time window and tolerance (docs/collisions.md, "Run loop and end rule").

Expected values come from definitions: the Wilson interval written out from its formula,
class counts of planted tables, the crossing time (r_0 + r_1) / v of the placed aggregates,
the aggregates of a sweep equal to the builder called directly with the documented seeds.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest

from granmech.aggregate import Aggregate, bam
from granmech.aggregate_collision import AggregateCollision
from granmech.material import Material, ParameterError
from granmech.study import SweepSpec, outcome_table, run_sweep, wilson_interval
from granmech.study.outcomes import CLASSES, outcome_figures

MAT = Material()


def spec(grid=None, fixed=None, meta=None):
    d = {"sweep": {"name": "c", "kind": "collision", **(meta or {})},
         "fixed": {"builder": "bam2", "n": 20, "t_max": 1.5e-6, "window": 0.3e-6, **(fixed or {})},
         "grid": grid or {"v": [1.0, 30.0], "b": [0.0]}}
    return SweepSpec.from_dict(d)


# ------------------------------------------------------------------ spec
def test_collision_points_keys_and_repeats():
    s = spec(grid={"v": [1.0, 5.0], "b": [0.0, 0.5], "repeat": 3})
    pts = s.points()
    assert len(pts) == 2 * 2 * 3 and all(p.kind == "collision" for p in pts)
    assert len({p.key for p in pts}) == len(pts)
    assert len({p.target_key for p in pts}) == 1          # one pair of aggregates for all
    assert sorted({p.collision["seed"] for p in pts}) == [0, 1, 2]
    assert {p.aggregate["builder"] for p in pts} == {"bam2"} and pts[0].aggregate["radius_R"] is None
    assert pts[0].config()["kind"] == "collision"
    # the same file parsed again gives the same keys; another aggregate seed another pair
    assert [p.key for p in spec(grid={"v": [1.0, 5.0], "b": [0.0, 0.5], "repeat": 3}).points()] == \
        [p.key for p in pts]
    other = spec(fixed={"aggregate_seed": 5}).points()
    assert other[0].target_key != pts[0].target_key
    assert s.to_dict()["sweep"]["kind"] == "collision"
    assert "kind" not in SweepSpec.from_dict({"fixed": {"phi": 0.3}, "grid": {"v": [10.0]}}).to_dict()["sweep"]


@pytest.mark.parametrize("fixed, grid, msg", [
    ({"builder": "blob"}, None, "unknown builder"),
    ({"n": None}, None, "needs n"),
    ({"radius_R": 10.0}, None, "not radius_R"),
    ({"builder": "sphere", "n": None, "radius_R": 10.0}, None, "needs phi"),
    ({"builder": "sphere", "n": None, "radius_R": 10.0, "phi": 0.5}, None, "phi must lie in"),
    ({"builder": "sphere", "n": None, "radius_R": 2.0, "phi": 0.2}, None, "radius_R must lie in"),
    ({"n": 2.5}, None, "n must be an integer"),
    ({"builder": "bcca", "n": None, "k": 0}, None, "k must be an integer"),
    ({"aggregate_seed": -1}, None, "aggregate_seed"),
    ({"side_R": 40.0}, None, "unknown parameter(s) ['side_R'] of a collision sweep"),
    (None, {"v": [1.0], "b": [1.5]}, "b must"),
    (None, {"v": [-1.0]}, "v must"),
    ({"gamma": -1.0}, None, "gamma"),
    ({"settle_fraction": 2.0}, None, "settle_fraction"),
])
def test_bad_collision_sweeps_are_refused(fixed, grid, msg):
    with pytest.raises(ParameterError, match=None) as e:
        spec(grid=grid, fixed=fixed).points()
    assert msg in str(e.value)


def test_unknown_kind_is_refused():
    with pytest.raises(ParameterError, match="kind must be one of impact, collision"):
        spec(meta={"kind": "merger"})


# ------------------------------------------------------------ statistics
def test_wilson_interval_from_its_formula():
    # k = 0 of n = 3, z = 1: centre (0 + 1/6) / (4/3) = 1/8, half-width (3/4) sqrt(1/36) = 1/8
    assert wilson_interval(0, 3) == pytest.approx((0.0, 0.25))
    # k = 2 of n = 4, z = 1: p = 1/2, centre 1/2, half (4/5) sqrt(1/16 + 1/64) = (4/5) sqrt(5)/8
    lo, hi = wilson_interval(2, 4)
    assert (lo, hi) == pytest.approx((0.5 - math.sqrt(5) / 10, 0.5 + math.sqrt(5) / 10))
    # z = 1.96, k = n = 10: the upper end is 1, the lower (1 + z^2/20 - z/(1 + z^2/10) z/20) ...
    z, n = 1.96, 10
    centre = (1 + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * math.sqrt(z * z / (4 * n * n))
    assert wilson_interval(n, n, z) == pytest.approx((centre - half, 1.0))
    assert all(math.isnan(x) for x in wilson_interval(0, 0))


def planted_table():
    """Two aggregate kinds x 2 speeds, with known classes (one failed run)."""
    rows = []
    plan = {(0.35, 1.0): ["fusion"] * 3, (0.35, 10.0): ["fragmentation", "sliding", "fragmentation"],
            (0.25, 1.0): ["fusion", "fusion", None], (0.25, 10.0): ["sliding"] * 3}
    for (phi, v), classes in plan.items():
        for i, c in enumerate(classes):
            rows.append({"builder": "sphere", "phi": phi, "radius_R": 10.0, "v": v, "b": 0.5, "seed": i,
                         "collision_class": c, "status": "ran" if c else "failed",
                         "collision_largest_fraction": {"fusion": 1.0, "sliding": 0.5, "fragmentation": 0.2,
                                                        None: None}[c] if c else None,
                         "collision_largest_phi_c": 0.3 + 0.01 * i if c else None,
                         "collision_phi_initial_0": 0.4, "t_end": 1e-6 * (i + 1)})
    return pd.DataFrame(rows)


def test_outcome_table_counts_planted_classes():
    t = outcome_table(planted_table())
    assert list(t.columns[:3]) == ["phi", "b", "v"]          # phi varies, builder and radius do not
    row = t[(t.phi == 0.35) & (t.v == 10.0)].iloc[0]
    assert (row.n, row.n_fragmentation, row.n_sliding, row.n_fusion) == (3, 2, 1, 0)
    assert row.f_fragmentation == pytest.approx(2 / 3)
    assert (row.f_fragmentation_lo, row.f_fragmentation_hi) == pytest.approx(wilson_interval(2, 3))
    assert row.largest_fraction_mean == pytest.approx((0.2 + 0.5 + 0.2) / 3)
    assert row.largest_fraction_sem == pytest.approx(np.std([0.2, 0.5, 0.2], ddof=1) / math.sqrt(3))
    failed = t[(t.phi == 0.25) & (t.v == 1.0)].iloc[0]
    assert (failed.n, failed.n_unclassified, failed.f_fusion) == (2, 1, 1.0)
    assert failed.largest_phi_c_mean == pytest.approx(0.305)
    assert sum(t[f"n_{c}"].sum() for c in CLASSES) == 11


def test_outcome_figures_are_written(tmp_path):
    paths = outcome_figures(planted_table(), tmp_path)
    assert len(paths) == 4 and all((tmp_path / p).stat().st_size > 5000 for p in paths)
    assert pd.read_csv(tmp_path / "outcomes.csv").shape[0] == 4


# ------------------------------------------------------------- a sweep
def test_a_collision_sweep_runs_caches_and_maps(tmp_path):
    s = spec(grid={"v": [1.0, 30.0], "b": [0.0]})
    df = run_sweep(s, tmp_path, executor="serial", progress=False)
    assert list(df["status"]) == ["ran", "ran"] and set(df["collision_class"]) <= set(CLASSES)
    # the aggregates are the builder's, with seeds aggregate_seed and aggregate_seed + 1
    key = s.points()[0].target_key
    for i in (0, 1):
        stored = Aggregate.load(tmp_path / "aggregates" / f"{key}_{i}.h5")
        np.testing.assert_array_equal(stored.positions, bam(20, MAT, seed=i, migrations=2).positions)
    cfg = json.loads((tmp_path / "runs" / df["key"][0] / "config.json").read_text())
    assert cfg["kind"] == "collision" and cfg["collision"]["v"] == 1.0
    assert (tmp_path / "outcomes" / "outcome_map.png").exists()
    again = run_sweep(s, tmp_path, executor="serial", progress=False)
    assert list(again["status"]) == ["cached", "cached"]
    assert list(again["collision_class"]) == list(df["collision_class"])


# --------------------------------------------------------- the end rule
@pytest.fixture(scope="module")
def pair():
    return bam(30, MAT, seed=1, migrations=2), bam(30, MAT, seed=2, migrations=2)


def test_window_in_crossing_times(pair, tmp_path):
    """window_crossings = 1: the run lasts at least one crossing time (r_0 + r_1) / v after the
    first contact, though ``window`` alone is much shorter."""
    v = 2.0
    c = AggregateCollision(*pair, v=v, b_frac=0.0, seed=0, gap_R=0.1, window=0.1e-6, window_crossings=1.0,
                           t_max=20e-6, out=tmp_path / "w.h5")
    res = c.run()
    st = c.experiment.setup
    crossing = (st["r_outer_0"] + st["r_outer_1"]) / v
    assert c.experiment.window == crossing > 10 * 0.1e-6
    assert res["end_reason"] == "settled"
    assert res["t_end"] >= res["t_first_contact"] + crossing - c.experiment.sim.dt


def test_settle_fraction_follows_the_two_largest_only(pair, tmp_path):
    """settle_fraction f: the run ends once largest and second stayed within f N of their values
    at the last change for the window, whatever the number of clusters does."""
    f, window = 0.1, 0.2e-6
    c = AggregateCollision(*pair, v=30.0, b_frac=0.0, seed=0, window=window, settle_fraction=f,
                           sample_every=100, t_max=5e-6, out=tmp_path / "f.h5")
    res = c.run()
    ser = {k: np.asarray(v) for k, v in c.experiment.series.items()}
    n = 60
    assert res["end_reason"] == "settled"
    i = int(np.flatnonzero(ser["t"] == res["t_last_change"])[0])
    after = slice(i, None)
    assert np.all(np.abs(ser["largest"][after] - ser["largest"][i]) <= f * n)
    assert np.all(np.abs(ser["second"][after] - ser["second"][i]) <= f * n)
    assert ser["t"][-1] - ser["t"][i] >= window - c.experiment.sim.dt
    # at each recorded change, one of the two moved by more than f N from the previous reference
    ref = 0
    for j in range(1, i + 1):
        moved = max(abs(ser["largest"][j] - ser["largest"][ref]), abs(ser["second"][j] - ser["second"][ref]))
        if moved > f * n:
            ref = j
    assert ref == i
