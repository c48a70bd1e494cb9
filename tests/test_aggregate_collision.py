"""The aggregate-aggregate collision experiment (docs/collisions.md, "The collision experiment").

Every expected value comes from an equation, a definition written out here, or a
symmetry, never from the code's own earlier output:

* set-up: zero total momentum, relative velocity v, offset b (r_0 + r_1) of the placed
  centres of mass, the gap along the line of motion (the smallest relative displacement
  along x that brings two grains of different aggregates to 2R, by brute force over all
  pairs), the rotations proper and reproducible;
* momentum and angular momentum (sum m x x v + I w, about the centre of mass) are constants
  of the motion of pairwise forces acting at a common contact point: conserved to round-off;
* mirror symmetry: a head-on collision of an aggregate with its mirror image stays mirrored;
* the energy ledger: kinetic + elastic + surface + dissipated work is a constant of the motion;
* outcomes from physics: hit-and-stick far below the grains' sticking speed, a graze at
  30 m/s far too fast for the bonds across the contact zone to stop the bodies;
* resume: a run killed after a checkpoint and resumed ends bit for bit as the uninterrupted one.

Aggregates are BAM2 of 40 grains (compact, phi_c about 0.5, outer radius about 6.5 R); the runs
are 6 000 - 30 000 steps of 80 grains.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from conftest import TIMING, assert_run_files_equal
from granmech import io as gio
from granmech.aggregate import Aggregate, bam
from granmech.aggregate_collision import (KEYS, AggregateCollision, CollisionConfig, CollisionRun,
                                          analyze_collision, orientations, random_rotation, setup_collision)
from granmech.collide import collide
from granmech.material import Material, ParameterError

MAT = Material()
R = MAT.radius
N_AGG = 40
M_GRAIN = MAT.density * 4.0 / 3.0 * math.pi * R ** 3          # docs/model.md §1
#: two-grain sticking velocity of the default silica, docs/physics.md (0.284 m/s)
V_STICK_GRAINS = 0.284


@pytest.fixture(scope="module")
def aggs():
    return bam(N_AGG, MAT, seed=1, migrations=2), bam(N_AGG, MAT, seed=2, migrations=2)


def by_id(state, arr):
    return np.asarray(arr)[np.argsort(state.ids)]


def outer_radius(x):
    """Largest centre distance from the centre of mass, plus R (the definition of r_k)."""
    return float(np.max(np.linalg.norm(x - x.mean(axis=0), axis=1))) + R


def gap_along_x(x0, x1):
    """Smallest displacement of body 1 along -x, rigidly, that brings a pair to centre distance
    2R (brute force over all pairs; None when no pair meets)."""
    d = x1[None, :, :] - x0[:, None, :]
    rho2 = d[..., 1] ** 2 + d[..., 2] ** 2
    meet = rho2 < 4 * R * R
    if not meet.any():
        return None
    return float(np.min((d[..., 0] - np.sqrt(np.maximum(4 * R * R - rho2, 0.0)))[meet]))


def momenta(s):
    """(sum m v, sum m (x - x_cm) x v + I w) [SI]."""
    xc = s.x - (s.mass[:, None] * s.x).sum(axis=0) / s.mass.sum()
    p = (s.mass[:, None] * s.v).sum(axis=0)
    L = (s.mass[:, None] * np.cross(xc, s.v)).sum(axis=0) + (s.inertia[:, None] * s.omega).sum(axis=0)
    return p, L


def kabsch(a, b):
    """The rotation or reflection Q (and rms residual) that best maps centred a onto centred b."""
    a, b = a - a.mean(axis=0), b - b.mean(axis=0)
    u, _, vt = np.linalg.svd(a.T @ b)
    q = (u @ vt).T
    return q, float(np.sqrt(np.mean(np.sum((a @ q.T - b) ** 2, axis=1))))


# =========================================================================
# 1. the set-up
# =========================================================================
@pytest.mark.parametrize("b_frac", [0.0, 0.5, 1.0])
def test_setup_momentum_speed_offset_gap(aggs, b_frac, tmp_path):
    a, b = aggs
    v, gap_R = 3.0, 1.5
    run = setup_collision(a, b, CollisionConfig(v=v, b=b_frac, seed=4, gap_R=gap_R), tmp_path / "r.h5")
    s = run.state
    x, vel = by_id(s, s.x), by_id(s, s.v)
    m = by_id(s, s.mass)
    x0, x1, v0, v1 = x[:N_AGG], x[N_AGG:], vel[:N_AGG], vel[N_AGG:]
    # all grains of radius R, mass rho 4/3 pi R^3, ids 1..N0 then N0+1..N, no spin
    assert np.all(s.radius == R) and np.all(s.types == 1)
    np.testing.assert_allclose(m, M_GRAIN, rtol=1e-14)
    assert np.array_equal(np.sort(s.ids), np.arange(1, 2 * N_AGG + 1))
    assert np.all(s.omega == 0.0)
    assert s.box.periodic == (False, False)
    # total momentum zero to round-off, each aggregate rigid, relative velocity v along x
    p = (m[:, None] * vel).sum(axis=0)
    assert np.all(np.abs(p) <= 1e-14 * N_AGG * M_GRAIN * v)
    assert np.all(v0 == v0[0]) and np.all(v1 == v1[0])
    np.testing.assert_allclose(v0[0] - v1[0], [v, 0.0, 0.0], rtol=1e-14, atol=1e-15 * v)
    # centres of mass: the origin; offset b (r_0 + r_1) in y, none in z, body 1 ahead in x
    c0, c1 = x0.mean(axis=0), x1.mean(axis=0)
    r0, r1 = outer_radius(a.positions), outer_radius(b.positions)      # a rotation keeps them
    assert np.all(np.abs((c0 + c1) / 2) <= 1e-12 * R)
    assert c1[1] - c0[1] == pytest.approx(b_frac * (r0 + r1), rel=1e-12, abs=1e-12 * R)
    assert abs(c1[2] - c0[2]) <= 1e-12 * R and c1[0] > c0[0]
    # no grain overlaps another of the other aggregate
    d = np.linalg.norm(x0[:, None] - x1[None], axis=2)
    assert d.min() > 2 * R
    # the gap along the line of motion, or (bodies that miss) the x extents 2R + gap apart
    g = gap_along_x(x0, x1)
    if g is not None:
        assert g == pytest.approx(gap_R * R, rel=1e-9)
    else:
        assert x1[:, 0].min() - x0[:, 0].max() == pytest.approx(2 * R + gap_R * R, rel=1e-9)
    assert b_frac < 1.0 or g is None        # at b = 1 the bounding spheres only touch
    # t_pass = (gap + 2 (r_0 + r_1)) / v
    assert run.setup["t_pass"] == pytest.approx((gap_R * R + 2 * (r0 + r1)) / v, rel=1e-12)


def test_orientations_reproducible_proper_and_uniform(aggs, tmp_path):
    a, b = aggs

    def placed(seed):
        run = setup_collision(a, b, CollisionConfig(v=1.0, b=0.3, seed=seed), tmp_path / f"s{seed}.h5",
                              overwrite=True)
        return by_id(run.state, run.state.x)

    x5, x5b, x6 = placed(5), placed(5), placed(6)
    assert np.array_equal(x5, x5b)
    for k, agg in ((0, a), (1, b)):
        sl = slice(k * N_AGG, (k + 1) * N_AGG)
        q5, res5 = kabsch(agg.positions, x5[sl])
        q6, res6 = kabsch(agg.positions, x6[sl])
        # each aggregate is moved rigidly, by a rotation (det +1), not a reflection
        assert res5 < 1e-12 * R and res6 < 1e-12 * R
        assert np.linalg.det(q5) == pytest.approx(1.0, abs=1e-12)
        # another seed, another orientation
        assert np.linalg.norm(q5 - q6) > 0.1
    # the sampler: Haar measure on SO(3) has E[tr Q] = 0, E[(tr Q)^2] = 1 and Q e_z uniform
    # on the sphere (E[z] = 0, E[z^2] = 1/3)
    rng = np.random.Generator(np.random.PCG64(123))
    Q = np.array([random_rotation(rng) for _ in range(4000)])
    np.testing.assert_allclose(np.einsum("kij,kjl->kil", Q, Q.transpose(0, 2, 1)), np.eye(3)[None].repeat(4000, 0),
                               atol=1e-12)
    tr = np.trace(Q, axis1=1, axis2=2)
    assert abs(tr.mean()) < 4 * 1.0 / math.sqrt(4000)
    assert abs((tr ** 2).mean() - 1.0) < 0.1
    z = Q[:, :, 2]
    assert np.all(np.abs(z.mean(axis=0)) < 4 * math.sqrt(1 / 3 / 4000))
    assert np.all(np.abs((z ** 2).mean(axis=0) - 1 / 3) < 0.03)
    r0, r1 = orientations(5)
    assert not np.allclose(r0, r1)


# =========================================================================
# 2. an off-centre collision: momenta, energy ledger, kill and resume
# =========================================================================
#: b = 0.5 at 10 m/s: all channels active; ~20 000 steps to "settled"
OFF = dict(v=10.0, b_frac=0.5, seed=3, window=0.3e-6, sample_every=250, ledger_every=500,
           frame_every=0.5e-6, checkpoint_every_steps=4000, checkpoint_every_wall=1e6, t_max=8e-6)
KILL_AFTER = 7000


@pytest.fixture(scope="module")
def off_centre(aggs, tmp_path_factory):
    a, b = aggs
    out = tmp_path_factory.mktemp("collision_off") / "run.h5"
    c = AggregateCollision(a, b, out=out, **OFF)
    first = c.state.copy()
    res = c.run()
    return c, first, res, out


def test_momentum_and_angular_momentum_conserved(off_centre):
    c, first, res, out = off_centre
    assert res["t_first_contact"] is not None and res["steps"] > 10_000
    p0, L0 = momenta(first)
    pscale = float(np.sum(first.mass * np.linalg.norm(first.v, axis=1)))
    Lscale = float(np.linalg.norm(L0))
    # L_0 = mu v b (r_0 + r_1) about the centre of mass (the orbital part; no spin)
    mu = (N_AGG * M_GRAIN) / 2
    assert Lscale == pytest.approx(mu * OFF["v"] * c.experiment.setup["impact_parameter"], rel=1e-10)
    frames = list(gio.iter_frames(out))
    assert len(frames) >= 4
    for fr in frames:
        p, L = momenta(fr)
        assert np.all(np.abs(p - p0) < 1e-12 * pscale), fr.time
        assert np.all(np.abs(L - L0) < 1e-11 * Lscale), fr.time
    # the collision changed the motion: the aggregates' grains spin and moved apart from rigid flight
    last = frames[-1]
    assert np.max(np.abs(last.omega)) > 1e3
    spin = float(np.linalg.norm((last.inertia[:, None] * last.omega).sum(axis=0)))
    assert spin > 1e-4 * Lscale


def test_energy_ledger_closes_with_every_channel_active(off_centre):
    c, first, res, out = off_centre
    mu = (N_AGG * M_GRAIN) / 2
    e_rel = 0.5 * mu * OFF["v"] ** 2                                # kinetic energy of the relative motion
    with gio.open_run(out, kind="collision") as f:
        led = {k: f["ledger"][k][()] for k in f["ledger"]}
        e0 = float(f["result"].attrs["E_kinetic0"])
        assert bool(f.attrs["complete"])
    assert e0 == pytest.approx(e_rel, rel=1e-12)
    for ch in ("w_normal", "w_slide", "w_roll", "w_twist"):
        assert led[ch][-1] - led[ch][0] > 1e-4 * e0, f"{ch} not active"
    drift = np.max(np.abs(led["total"] - led["total"][0]))
    assert drift < c.config.energy_tolerance * e0
    assert drift < 1e-2 * e0
    assert led["t"][-1] == pytest.approx(res["t_end"], rel=1e-12)


def test_end_rule_and_series(off_centre):
    """Ended a window after the first contact (before t_pass), with (n_clusters, largest,
    second) unchanged over the window."""
    c, first, res, out = off_centre
    run = c.experiment
    ser = {k: np.asarray(v) for k, v in run.series.items()}
    assert res["end_reason"] == "settled" and res["settled"]
    t_end, window = res["t_end"], OFF["window"]
    assert t_end >= min(run.setup["t_pass"], res["t_first_contact"]) + window - run.sim.dt
    last = ser["t"] >= t_end - window - 0.5 * run.sim.dt
    for k in ("n_clusters", "largest", "second"):
        assert np.all(ser[k][last] == ser[k][-1]), k
    # the first contact within a sample of the ballistic arrival gap / v
    assert res["t_first_contact"] <= run.setup["gap"] / OFF["v"] + OFF["sample_every"] * run.sim.dt
    # before the first contact: two clusters of 40 and no momentum passed
    before = ser["t"] < res["t_first_contact"]
    assert np.all(ser["n_clusters"][before] == 2) and np.all(ser["largest"][before] == N_AGG)
    assert np.all(ser["p_transfer"][before] < 1e-9 * N_AGG * M_GRAIN * OFF["v"])
    assert ser["p_transfer"][-1] > 1e-3 * N_AGG * M_GRAIN * OFF["v"]


def test_kill_and_resume_bit_identical(off_centre, aggs, tmp_path):
    ref, _, ref_res, ref_out = off_centre
    a, b = aggs
    out = tmp_path / "killed.h5"
    killed = AggregateCollision(a, b, out=out, **OFF)
    killed.experiment.run(kill_after_steps=KILL_AFTER)
    step = killed.state.step
    assert KILL_AFTER <= step < ref_res["steps"]
    del killed
    with gio.open_run(out, kind="collision") as f:
        assert not bool(f.attrs["complete"]) and int(f["checkpoint"].attrs["step"]) == step
    resumed = AggregateCollision.resume(out)
    assert resumed.state.step == step
    res = resumed.run()
    for k, val in ref_res.items():
        if k not in TIMING:
            assert res[k] == val, k
    rs, ss = resumed.state, ref.state
    for name in ("x", "v", "omega", "ids"):
        assert np.array_equal(getattr(rs, name), getattr(ss, name)), name
    assert_run_files_equal(out, ref_out)
    # a finished run is not resumed
    with pytest.raises(ValueError, match="finished"):
        CollisionRun.resume(out)


# =========================================================================
# 3. symmetry and outcomes
# =========================================================================
def test_head_on_collision_with_mirror_image_stays_mirrored(aggs, tmp_path):
    """Aggregate A at -x and its mirror image (x -> -x) at +x, head on (b = 0), as given
    (no rotation), at 1 m/s.  The set-up is symmetric under x -> -x (with grain i of A and
    grain N_0 + i of the image as partners), and so are the equations of motion; the
    integrator adds the same forces in other orders, so the positions stay mirrored up to
    amplified round-off: within 1e-9 R (measured: about 2e-14 R after 25 000 steps)."""
    a, _ = aggs
    mirror = Aggregate.from_positions(a.positions * [-1.0, 1.0, 1.0], MAT, centre=False)
    c = AggregateCollision(a, mirror, v=1.0, b_frac=0.0, rotate=False, gap_R=0.2, t_max=3e-6, window=0.5e-6,
                           out=tmp_path / "mirror.h5")
    flip = np.array([-1.0, 1.0, 1.0])
    x = by_id(c.state, c.state.x)
    assert np.array_equal(x[:N_AGG], x[N_AGG:] * flip)               # exact at the start
    res = c.run()
    assert res["t_first_contact"] is not None
    worst = 0.0
    for fr in gio.iter_frames(c.out):
        x, v = by_id(fr, fr.x), by_id(fr, fr.v)
        worst = max(worst, float(np.max(np.abs(x[:N_AGG] - x[N_AGG:] * flip))))
        assert np.all(np.abs(v[:N_AGG] - v[N_AGG:] * flip) < 1e-9 * 1.0)
    assert worst < 1e-9 * R
    # and the collision did something: the grains are no longer in rigid flight at +-v/2
    v = by_id(c.state, c.state.v)
    assert np.max(np.abs(v[:N_AGG, 0] - 0.5)) > 0.1


def test_slow_head_on_collision_fuses(aggs, tmp_path):
    """At 0.1 m/s, well below the sticking speed of two grains (0.284 m/s, docs/physics.md;
    checked here: a grain pair at 0.1 m/s sticks), head on: the energy of the relative
    motion, mu v^2 / 2 with mu = 20 m, is 3.7e-16 J, less than 5 E_roll (Dominik & Tielens'
    hit-and-stick regime; E_roll = the energy to roll a grain 90 degrees, 3.0e-16 J): the contacts
    formed hold and rolling absorbs the rest, so the two aggregates end as one body -- fusion
    (largest > 1.5 x one aggregate, reachable for two equal aggregates)."""
    a, b = aggs
    v = 0.1
    assert v < V_STICK_GRAINS / 2
    assert collide(MAT, v)["stuck"]
    e_rel = 0.5 * (N_AGG * M_GRAIN / 2) * v ** 2
    assert e_rel < 5 * MAT.E_roll_90()
    c = AggregateCollision(a, b, v=v, b_frac=0.0, seed=1, gap_R=0.1, t_max=6e-6, window=1e-6,
                           out=tmp_path / "slow.h5")
    res = c.run()
    # t_pass is ~190 us: the end rule's clock starts at the first contact instead
    assert res["t_first_contact"] is not None and res["end_reason"] == "settled"
    assert res["t_end"] < res["t_first_contact"] + 5e-6 < c.experiment.setup["t_pass"]
    out = c.analyze(figures=tmp_path / "figs")
    assert out["collision_class"] == "fusion"
    assert out["collision_largest_n_grains"] == 2 * N_AGG
    assert out["collision_relative_speed_initial"] == v
    assert out["collision_phi_initial_0"] == a.checks["phi_c"]
    for name in ("collision_outcome.png", "collision_before_after.png"):
        assert (tmp_path / "figs" / name).stat().st_size > 10_000


def test_fast_grazing_collision_does_not_fuse(aggs, tmp_path):
    """A graze, b = 0.8 (orientation seed 6: at b = 0.9 these compact aggregates miss each
    other for every seed 0-19), at 30 m/s.  To fuse, the bonds across the thin contact zone
    would have to stop the relative motion while the bodies cross, t ~ 2 (r_0 + r_1) / v: a
    force mu v^2 / (2 (r_0 + r_1)) of about 14 f_adh (f_adh = 4 pi R_red gamma, the pull-off
    force of one contact), carried by the few grains of the zone.  And each of those grains
    arrives with m (v/2)^2 / 2 = 4e-13 J, 3600 times the energy E_break that breaks a contact.
    So the bodies tear through and part: sliding or fragmentation, never fusion."""
    a, b = aggs
    v = 30.0
    c = AggregateCollision(a, b, v=v, b_frac=0.8, seed=6, t_max=5e-6, window=0.3e-6, out=tmp_path / "graze.h5")
    st = c.experiment.setup
    mu = N_AGG * M_GRAIN / 2
    f_adh = 4 * math.pi * (R / 2) * MAT.gamma
    assert mu * v ** 2 / (2 * (st["r_outer_0"] + st["r_outer_1"])) > 10 * f_adh
    assert 0.5 * M_GRAIN * (v / 2) ** 2 > 1000 * MAT.E_break()
    res = c.run()
    assert res["t_first_contact"] is not None, "the bodies must touch (else the test says nothing)"
    led = c.experiment.ledger
    assert sum(led[k][-1] for k in ("w_normal", "w_slide", "w_roll", "w_twist")) > 1e-3 * c.experiment.e_kinetic0
    out = analyze_collision(c.out)
    assert out["collision_class"] in ("sliding", "fragmentation")
    assert out["collision_largest_n_grains"] < 1.5 * N_AGG


# =========================================================================
# 4. bad parameters
# =========================================================================
@pytest.mark.parametrize("key,value", [
    ("v", 0.0), ("v", -1.0), ("v", "fast"), ("b", 1.2), ("b", -0.1), ("gap_R", -1.0), ("dt", -1e-10),
    ("t_max", 0.0), ("window", 0.0), ("sample_every", 0), ("sample_every", 2.5), ("ledger_every", 0),
    ("frame_every", 0.0), ("checkpoint_every_steps", 0), ("checkpoint_every_wall", -1.0),
    ("energy_tolerance", 0.0), ("contact_gap_R", -0.01), ("skin_R", 3.0), ("seed", -1),
    ("quiet_skin_R", 1.0), ("rotate", "yes"),
])
def test_bad_parameters_name_the_parameter_and_unit(key, value):
    with pytest.raises(ParameterError) as e:
        CollisionConfig(**{key: value})
    msg = str(e.value)
    assert key in msg and KEYS[key][0] in msg, msg


def test_bad_inputs_refused_before_computing(aggs, tmp_path):
    a, b = aggs
    with pytest.raises(ParameterError, match="unknown configuration key"):
        CollisionConfig.from_dict({"speed": 1.0})
    with pytest.raises(ParameterError, match="unknown material key"):
        CollisionConfig(material={"hardness": 1.0})
    with pytest.raises(ParameterError, match=r"gamma.*J/m\^2"):
        AggregateCollision(a, b, v=1.0, material={"gamma": 0.1}, out=tmp_path / "g.h5")
    with pytest.raises(ParameterError, match=r"v \[m/s\]"):
        AggregateCollision(a, b, out=tmp_path / "n.h5")
    other = bam(N_AGG, Material(gamma=0.1), seed=1, migrations=2)
    with pytest.raises(ParameterError, match="gamma"):
        AggregateCollision(a, other, v=1.0, out=tmp_path / "m.h5")
    with pytest.raises(TypeError, match="Aggregate"):
        AggregateCollision(a, np.zeros((3, 3)), v=1.0, out=tmp_path / "t.h5")
    (tmp_path / "exists.h5").write_bytes(b"")
    with pytest.raises(FileExistsError):
        AggregateCollision(a, b, v=1.0, out=tmp_path / "exists.h5")
    with pytest.raises(FileNotFoundError):
        AggregateCollision(a, b, v=1.0, out=tmp_path / "no" / "dir.h5")
    # an impact file is not a collision file, and vice versa
    with pytest.raises(ValueError):
        CollisionRun.resume(tmp_path / "exists.h5")


def test_config_round_trip_and_aggregate_files(aggs, tmp_path):
    a, b = aggs
    cfg = CollisionConfig(v=2.5, b=0.25, seed=9, t_max=1e-6, material={"A": 2e-10})
    assert CollisionConfig.from_dict(cfg.to_dict()) == cfg
    (tmp_path / "c.toml").write_text("v = 2.5\nb = 0.25\nseed = 9\nt_max = 1e-6\n[material]\nA = 2e-10\n")
    assert CollisionConfig.from_toml(tmp_path / "c.toml") == cfg
    for k in KEYS:
        assert f"{k} [" in CollisionConfig.__doc__
    pa, pb = a.save(tmp_path / "a.h5"), b.save(tmp_path / "b.h5")
    run = setup_collision(pa, pb, cfg, tmp_path / "run.h5")
    assert run.material.A == 2e-10
    assert run.meta["source_0"] == str(pa) and run.meta["checks_1"]["phi_c"] == b.checks["phi_c"]


def test_cli_collides_two_aggregate_files_and_analyze_reads_the_outcome(tmp_path):
    from typer.testing import CliRunner

    from granmech.cli import app

    cli = CliRunner()
    for name, seed in (("a.h5", 1), ("b.h5", 2)):
        r = cli.invoke(app, ["aggregate", "bcca", "--k", "5", "--seed", str(seed), "-o", str(tmp_path / name)])
        assert r.exit_code == 0, r.output
    out = tmp_path / "run.h5"
    r = cli.invoke(app, ["collide-aggregates", str(tmp_path / "a.h5"), str(tmp_path / "b.h5"), "--v", "1",
                         "--b", "0.3", "--t-max", "1e-7", "-o", str(out), "-q"])
    assert r.exit_code == 0, r.output
    assert "outcome:" in r.output and str(out) in r.output
    r = cli.invoke(app, ["analyze", str(out), "--json"])
    assert r.exit_code == 0, r.output
    res = json.loads(r.output)
    assert res["collision_n_grains"] == 64 and res["end_reason"] == "t_max"
    r = cli.invoke(app, ["collide-aggregates", str(tmp_path / "a.h5"), "-o", str(out)])
    assert r.exit_code == 2 and "two aggregate files" in r.output
    # a resumed collision keeps its configuration: flags that would change it are refused
    for flags in (["--v", "2"], ["--b", "0.5"], ["--seed", "0"], ["--window", "1e-6"], ["--settle-fraction", "0.1"]):
        r = cli.invoke(app, ["collide-aggregates", "--resume", str(out), *flags])
        assert r.exit_code == 2 and flags[0] in r.output and "as it was configured" in r.output
