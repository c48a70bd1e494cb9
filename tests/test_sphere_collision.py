"""An aggregate against a solid sphere (docs/collisions.md, "A solid sphere as the partner").

Expected values come from the set-up's definitions (zero momentum with mass weights, the
gap along the line of motion by brute force at the contact distance R + r_s), from the
conservation of momentum and angular momentum (pairwise forces at a common contact point),
from physics (far below the sticking speed of a grain on the sphere it sticks; a fast
graze cannot be held by the few bonds of the contact zone), and from planted frames.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from granmech.aggregate import bam
from granmech.aggregate_collision import AggregateCollision, CollisionRun, SolidSphere, sphere_outcome
from granmech.analysis._geometry import Frame
from granmech.collide import collide
from granmech.material import Material, ParameterError
from granmech.state import GRAIN, PROJECTILE

MAT = Material()
R = MAT.radius
RS = 3.0      # sphere radius [R]: the impact's projectile, whose two-body sticking `collide` gives


@pytest.fixture(scope="module")
def agg():
    return bam(40, MAT, seed=1, migrations=2)


def momenta(s):
    xc = (s.mass[:, None] * s.x).sum(axis=0) / s.mass.sum()
    p = (s.mass[:, None] * s.v).sum(axis=0)
    L = (s.mass[:, None] * np.cross(s.x - xc, s.v)).sum(axis=0) + (s.inertia[:, None] * s.omega).sum(axis=0)
    return p, L


@pytest.mark.parametrize("b", [0.0, 0.5])
def test_set_up_against_a_sphere(agg, b, tmp_path):
    v, gap = 4.0, 0.5
    c = AggregateCollision(agg, SolidSphere(RS), v=v, b_frac=b, seed=2, gap_R=gap, out=tmp_path / "s.h5")
    s, st = c.state, c.experiment.setup
    n0 = agg.n
    assert s.n == n0 + 1 and s.types[n0] == PROJECTILE and np.all(s.types[:n0] == GRAIN)
    assert s.radius[n0] == RS * R and st["partner_radius"] == RS * R
    M0, Ms = s.mass[:n0].sum(), s.mass[n0]
    assert Ms == pytest.approx(MAT.density * 4 / 3 * math.pi * (RS * R) ** 3, rel=1e-14)
    p, _ = momenta(s)
    assert np.abs(p).max() < 1e-13 * M0 * v
    assert s.v[0, 0] - s.v[n0, 0] == pytest.approx(v, rel=1e-13)
    np.testing.assert_allclose(s.v[:n0], np.tile(s.v[0], (n0, 1)), rtol=0, atol=0)
    xc0 = s.x[:n0].mean(axis=0)
    r0 = float(np.linalg.norm(s.x[:n0] - xc0, axis=1).max()) + R
    assert st["r_outer_1"] == RS * R and st["r_outer_0"] == pytest.approx(r0, rel=1e-12)
    assert s.x[n0, 1] - xc0[1] == pytest.approx(b * (r0 + RS * R), abs=1e-15)
    # the gap along x: the sphere moved rigidly along -x first meets a grain after gap_R R
    d = s.x[n0] - s.x[:n0]
    rho2 = d[:, 1] ** 2 + d[:, 2] ** 2
    meet = rho2 < (R + RS * R) ** 2
    assert meet.any()
    first = np.min(d[meet, 0] - np.sqrt((R + RS * R) ** 2 - rho2[meet]))
    assert first == pytest.approx(gap * R, rel=1e-9)


def test_off_centre_against_a_sphere_conserves_momenta_and_closes_the_ledger(agg, tmp_path):
    c = AggregateCollision(agg, SolidSphere(RS), v=10.0, b_frac=0.5, seed=3, gap_R=0.2, window=0.5e-6,
                           ledger_every=500, out=tmp_path / "off.h5")
    p0, L0 = momenta(c.state)
    M0 = c.state.mass[:agg.n].sum()
    res = c.run()
    p1, L1 = momenta(c.state)
    scale_p = M0 * 10.0
    assert np.abs(p1 - p0).max() < 1e-12 * scale_p
    scale_L = scale_p * (c.experiment.setup["r_outer_0"] + RS * R)
    assert np.abs(L1 - L0).max() < 1e-11 * scale_L
    assert np.linalg.norm(L0) > 0.1 * scale_L * 0.5 * 0.5            # off centre: L0 = mu v b (r0 + rs)
    total = np.asarray(c.experiment.ledger["total"])
    assert np.max(np.abs(total - total[0])) < 1e-2 * c.experiment.e_kinetic0
    assert res["t_first_contact"] is not None


def test_slow_aggregate_sticks_to_the_sphere(agg, tmp_path):
    """At 0.1 m/s, well below the speed at which one grain sticks to the 3 R sphere (checked:
    `collide` with the projectile sticks at 0.1 m/s), head on: the aggregate stays on it."""
    assert collide(MAT, 0.1, projectile=True)["stuck"]
    c = AggregateCollision(agg, SolidSphere(RS), v=0.1, b_frac=0.0, seed=1, gap_R=0.1, t_max=6e-6, window=1e-6,
                           out=tmp_path / "slow.h5")
    c.run()
    out = c.analyze(figures=tmp_path / "figs")
    assert out["sphere_collision_class"] == "sticking"
    assert out["sphere_aggregate_on_sphere_fraction"] == 1.0
    assert (tmp_path / "figs" / "collision_before_after.png").stat().st_size > 5000


def test_fast_graze_does_not_stick(agg, tmp_path):
    """At 30 m/s and b = 0.8 each grain of the contact zone arrives with ~14,500 E_break and the
    few bonds there cannot stop the aggregate while it passes: it does not stay on the sphere."""
    c = AggregateCollision(agg, SolidSphere(RS), v=30.0, b_frac=0.8, seed=6, t_max=4e-6, window=0.3e-6,
                           out=tmp_path / "graze.h5")
    c.run()
    out = c.analyze()
    assert out["sphere_collision_class"] in ("bouncing", "fragmentation")
    assert out["sphere_aggregate_on_sphere_fraction"] < 0.5


def test_kill_and_resume_against_a_sphere_bit_identical(agg, tmp_path):
    kw = dict(v=5.0, b_frac=0.3, seed=4, gap_R=0.2, t_max=0.6e-6, window=0.2e-6, checkpoint_every_steps=1500)
    ref = AggregateCollision(agg, SolidSphere(RS), out=tmp_path / "ref.h5", **kw)
    ref.run()
    killed = AggregateCollision(agg, SolidSphere(RS), out=tmp_path / "k.h5", **kw)
    killed.experiment.run(kill_after_steps=1000)
    again = CollisionRun.resume(tmp_path / "k.h5")
    assert again.setup["partner_radius"] == RS * R
    again.run()
    for k in ("x", "v", "omega"):
        assert np.array_equal(getattr(again.state, k), getattr(ref.state, k)), k
    assert again.result["t_end"] == ref.result["t_end"]


def planted(on: int, free: list[int], n0: int = 40):
    """A frame: the sphere (id n0 + 1) at the origin with ``on`` grains in a touching chain from
    its surface, and clusters of the given sizes (chains) far away, the rest monomers."""
    rs = RS * R
    x, vs = [], []
    d = 2 * R - 0.002 * R
    for i in range(on):
        x.append([rs + R - 0.001 * R + i * d, 0.0, 0.0])
        vs.append([0.0, 0.0, 0.0])
    k = 0
    for size in free:
        for i in range(size):
            x.append([100 * R * (k + 1), i * d, 0.0])
            vs.append([1.0, 0.0, 0.0])
        k += 1
    while len(x) < n0:
        x.append([-100 * R * (len(x) + 1), 0.0, 0.0])
        vs.append([0.0, 0.0, 0.0])
    x.append([0.0, 0.0, 0.0])
    vs.append([-0.5, 0.0, 0.0])
    radius = np.append(np.full(n0, R), rs)
    return Frame.coerce({"x": np.array(x), "v": np.array(vs), "radius": radius, "ids": np.arange(1, n0 + 2),
                         "mass": MAT.density * 4 / 3 * math.pi * radius ** 3})


@pytest.mark.parametrize("on, free, cls", [(40, [], "sticking"), (21, [10], "sticking"), (0, [31], "bouncing"),
                                          (3, [31, 2], "bouncing"), (20, [15], "fragmentation"),
                                          (0, [30], "fragmentation"), (0, [], "fragmentation")])
def test_sphere_outcome_on_planted_frames(on, free, cls):
    out = sphere_outcome(planted(on, free), 40, R)
    assert out["sphere_collision_class"] == cls
    assert out["sphere_aggregate_on_sphere_fraction"] == on / 40
    big = max(free) if free else (1 if on < 40 else 0)
    assert out["sphere_aggregate_largest_free_fraction"] == big / 40
    if free:
        assert out["sphere_relative_speed"] == pytest.approx(1.5)


def test_bad_sphere_and_cli(agg, tmp_path):
    from typer.testing import CliRunner

    from granmech.cli import app

    for bad in (0.5, float("nan"), "3", True):
        with pytest.raises(ParameterError, match="radius_R must be a number >= 1"):
            SolidSphere(bad)
    agg.save(tmp_path / "a.h5")
    cli = CliRunner()
    out = tmp_path / "cli.h5"
    r = cli.invoke(app, ["collide-aggregates", str(tmp_path / "a.h5"), "--sphere", "3", "--v", "1", "--t-max", "1e-7",
                         "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    assert "outcome:" in r.output and "on the sphere" in r.output
    r = cli.invoke(app, ["collide-aggregates", str(tmp_path / "a.h5"), str(tmp_path / "a.h5"), "--sphere", "3",
                         "--v", "1", "-o", str(tmp_path / "x.h5")])
    assert r.exit_code == 2 and "not both" in r.output
