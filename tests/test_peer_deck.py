"""The LAMMPS side of the peer benchmark (benchmarks/lammps_deck.py, benchmarks/peer_benchmark.py).

Fast and without LAMMPS: the tuned deck's text, the data file read back, the
bodies of a run file's checkpoint as the benchmark hands them to LAMMPS, the
log parser on a stored log.  One test runs LAMMPS itself and is skipped where
its virtual environment (benchmarks/lammps_setup.sh) is missing.  No numba
kernel is compiled here: the run file is written from arrays made up here.
"""

from __future__ import annotations

import math
import os
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
sys.path.insert(0, str(BENCH))
import lammps_deck  # noqa: E402
import peer_benchmark  # noqa: E402

from granmech.config import ImpactConfig  # noqa: E402
from granmech.io.runs import Checkpoint, RunRecord, write_run  # noqa: E402
from granmech.material import Material  # noqa: E402
from granmech.state import Box, State  # noqa: E402

MAT = Material()
R = MAT.radius
HAVE_LAMMPS = os.path.exists(os.path.join(lammps_deck.VENV, "bin", "lmp"))


def made_up_state(n_grains: int = 40, seed: int = 3) -> tuple[State, np.ndarray]:
    """Grains (type 1) on a loose lattice in a periodic 12 R box, moving and spinning,
    the lowest layer held, and the radius-3R projectile (type 2) above them; some
    centres outside [0, L) in x, y, so that the writer has to wrap them."""
    rng = np.random.default_rng(seed)
    L = 12.0 * R
    k = np.arange(n_grains)
    x = np.stack([(k % 4) * 3 * R + 1.5 * R, (k // 4 % 4) * 3 * R + 1.5 * R, (k // 16) * 2.2 * R + R], axis=1)
    x[::7, 0] += L                                   # images: wrapped by the writer
    x = np.vstack([x, [[0.5 * L, 0.5 * L, x[:, 2].max() + 4.5 * R]]])
    radius = np.r_[np.full(n_grains, R), 3 * R]
    types = np.r_[np.ones(n_grains, np.int32), 2]
    m = MAT.density * 4.0 / 3.0 * math.pi * radius**3
    v = rng.normal(0.0, 0.3, (n_grains + 1, 3))
    v[-1] = (0.0, 0.0, -30.0)
    omega = rng.normal(0.0, 1e6, (n_grains + 1, 3))
    held = np.r_[x[:n_grains, 2] < 1.5 * R, False]
    v[held], omega[held] = 0.0, 0.0
    st = State(x=x, v=v, omega=omega, radius=radius, mass=m, inertia=0.4 * m * radius**2,
               ids=np.arange(1, n_grains + 2), types=types, box=Box(L, L, 0.0, 8 * R),
               time=6e-8, step=600)
    return st, held


@pytest.fixture(scope="module")
def run_file(tmp_path_factory) -> tuple[Path, State, np.ndarray]:
    """An impact run file whose /checkpoint holds :func:`made_up_state`."""
    st, held = made_up_state()
    n = st.n
    ck = Checkpoint(state=st.copy(), F=np.zeros((n, 3)), T=np.zeros((n, 3)), D=np.zeros((n, 12)),
                    held=held, work=np.zeros(5), x_ref=st.x.copy(), half_skin=np.full(n, 0.2 * R),
                    x_large_build=st.x.copy(), builds=3, large_builds=2, d_small_at_large_build=0.0,
                    e0=1e-12, next_frame_t=1e-6, e_projectile0=1e-11, z_bottom=R)
    cfg = ImpactConfig(v=30.0, dt=1e-10, hold_bottom_R=0.5, gravity=-9.81)
    rec = RunRecord(config_json=cfg.to_json(), material=MAT, box=st.box, dt=1e-10, z_surface=8 * R,
                    timestep_report={}, target_meta={"source": "made up"}, series={}, ledger={},
                    result={"steps": 600}, extras={"projectile_radius": 3 * R}, checkpoint=ck)
    path = tmp_path_factory.mktemp("peer") / "phase_0.06us.h5"
    write_run(path, rec, [])
    return path, st, held


@pytest.fixture(scope="module")
def workload(run_file):
    return peer_benchmark.run_file_workload(str(run_file[0]), threads=None)


# ------------------------------------------------------------------ the deck
def deck_text(tmp_path, **kw) -> str:
    st, held = made_up_state()
    info = lammps_deck.write_deck(str(tmp_path), st.x, st.radius, st.mass, st.types, st.v, st.box.lx,
                                  st.box.ly, st.box.zlo, st.box.zhi, steps=100, omega=st.omega, held=held, **kw)
    assert info["n_held"] == int(held.sum()) > 0
    return (tmp_path / lammps_deck.INPUT_FILE).read_text()


def test_tuned_deck_has_multi_neighbor_grid_held_group(tmp_path):
    text = deck_text(tmp_path, skin=0.4 * R)
    lines = text.splitlines()
    assert f"neighbor {0.4 * R:.17g} multi" in lines
    assert "neigh_modify every 1 delay 0 check yes collection/type 2 1 2" in lines
    assert "comm_modify mode multi vel yes" in lines
    assert "processors * * 1" in lines
    assert lines.index("processors * * 1") < next(i for i, ln in enumerate(lines) if ln.startswith("read_data"))
    n_held = int(made_up_state()[1].sum())
    assert f"group held id 1:{n_held}" in lines and "fix integ mobile nve/sphere" in lines
    assert "boundary p p f" in lines and "run 100" in lines
    # 3 pair_coeff lines for 2 types; both kinetic energies printed in full
    assert sum(ln.startswith("pair_coeff") for ln in lines) == 3
    assert "thermo_style custom step atoms ke c_erot cpu" in lines


def test_bin_deck_and_lammps_default_grid(tmp_path):
    lines = deck_text(tmp_path, neighbor_style="bin", processors=None, gravity=-9.81).splitlines()
    assert not any(ln.startswith("processors") for ln in lines)
    assert not any("collection" in ln or "mode multi" in ln for ln in lines)
    assert any(ln.startswith("neighbor ") and ln.endswith(" bin") for ln in lines)
    assert "fix grav mobile gravity 9.8100000000000005 vector 0 0 -1" in lines


def test_collections_group_equal_radii():
    # granmech types 1 (grains), 2 (projectile), 3 (projectile grains, radius R)
    kinds = lammps_deck.type_kinds([R, 3 * R, R, R], [1.0, 27.0, 1.0, 1.0], [1, 2, 3, 1])
    assert lammps_deck.radius_collections(kinds) == [[1, 3], [2]]
    assert lammps_deck.neighbor_lines("multi", 1e-7, [[1, 3], [2]])[1].endswith("collection/type 2 1,3 2")
    # types without bodies are dropped: granmech 1, 3 -> LAMMPS 1, 2
    present, lt = lammps_deck.lammps_types([3, 1, 3])
    assert present.tolist() == [1, 3] and lt.tolist() == [2, 1, 2]


def test_command_binds_ranks():
    cmd = lammps_deck.lammps_command(2)
    i = cmd.index("-bind-to")
    assert cmd[i + 1] == "core" and cmd[cmd.index("-np") + 1] == "2" and cmd[0].endswith("mpirun")
    assert "-bind-to" not in lammps_deck.lammps_command(2, bind="none")


def test_grids_and_variants():
    assert peer_benchmark.parse_grids("* * 1,2 1 1, 1 2 1 ,* * *,auto") == ["* * 1", "2 1 1", "1 2 1", "* * *",
                                                                           "auto"]
    with pytest.raises(ValueError):
        peer_benchmark.parse_grids("2 1")
    vs = peer_benchmark.lammps_variants("bin,multi", "0.4,0.7", "* * 1,2 1 1")
    assert len(vs) == 8 and len({v.slug for v in vs}) == 8


# ------------------------------------------------------------- the data file
def test_data_file_round_trips_bodies(tmp_path):
    st, held = made_up_state()
    path = str(tmp_path / "data")
    info = lammps_deck.write_data(path, st.x, st.radius, st.mass, st.types, st.v, st.box.lx, st.box.ly,
                                  st.box.zlo, st.box.zhi, omega=st.omega, held=held)
    back = lammps_deck.read_data(path)
    order = info["order"]
    assert sorted(order) == list(range(st.n)) and held[order[:info["n_held"]]].all()
    assert not held[order[info["n_held"]:]].any()
    wrapped = st.x.copy()
    wrapped[:, :2] = np.mod(wrapped[:, :2], st.box.lx)
    np.testing.assert_array_equal(back["x"], wrapped[order])
    np.testing.assert_array_equal(back["v"], st.v[order])
    np.testing.assert_array_equal(back["omega"], st.omega[order])
    np.testing.assert_array_equal(back["diameter"], 2 * st.radius[order])
    np.testing.assert_allclose(back["density"], MAT.density, rtol=1e-14)
    np.testing.assert_array_equal(back["types"], st.types[order])
    (xlo, xhi), _, (zlo, zhi) = back["bounds"]
    assert (xlo, xhi) == (0.0, st.box.lx)
    assert zlo <= (st.x[:, 2] - st.radius).min() and zhi >= (st.x[:, 2] + st.radius).max()


# ------------------------------------------------------------ --from-run
def test_from_run_loader_gives_the_checkpoint_bodies(run_file, workload):
    _, st, held = run_file
    b = workload.bodies
    for key, ref in (("positions", st.x), ("velocities", st.v), ("omega", st.omega), ("radii", st.radius),
                     ("masses", st.mass), ("types", st.types)):
        np.testing.assert_array_equal(b[key], ref, err_msg=key)
    np.testing.assert_array_equal(b["held"], held)
    assert (b["lx"], b["ly"], b["zlo"], b["zhi"], b["periodic"]) == (st.box.lx, st.box.ly, st.box.zlo,
                                                                      st.box.zhi, (True, True))
    assert b["gravity"] == -9.81 and workload.dt == 1e-10
    assert (workload.t_s, workload.step, workload.meta["held"]) == (st.time, st.step, int(held.sum()))


def test_from_run_deck_is_the_checkpoint(tmp_path, run_file, workload):
    """What LAMMPS reads (data file and deck of one variant) is the checkpoint's state."""
    _, st, held = run_file
    data = peer_benchmark.write_state_data(workload, str(tmp_path))
    v = peer_benchmark.Variant("multi", 0.4, "* * 1")
    deck = peer_benchmark.write_variant_input(workload, data, v, 50, str(tmp_path))
    back = lammps_deck.read_data(str(tmp_path / lammps_deck.DATA_FILE))
    order = data["order"]
    np.testing.assert_array_equal(back["v"], st.v[order])
    np.testing.assert_array_equal(back["omega"], st.omega[order])
    assert deck["n_held"] == int(held.sum()) and deck["collections"] == [[1], [2]]
    text = (tmp_path / v.slug / lammps_deck.INPUT_FILE).read_text()
    assert "timestep 1.0000000000000000e-10" in text or "timestep 1e-10" in text
    assert "fix grav mobile gravity" in text and "run 50" in text
    ke = peer_benchmark.kinetic_energies(workload.bodies)
    assert ke["ke"] == pytest.approx(0.5 * np.sum(st.mass * (st.v**2).sum(1)), rel=1e-14)
    assert ke["erot"] == pytest.approx(0.5 * np.sum(st.inertia * (st.omega**2).sum(1)), rel=1e-14)


# ------------------------------------------------------------------ statistics
def test_median_iqr():
    s = peer_benchmark.median_iqr([4.0, 1.0, 3.0, 2.0, None])
    assert (s["median"], s["q1"], s["q3"], s["count"]) == (2.5, 1.75, 3.25, 4)
    assert peer_benchmark.median_iqr([])["median"] is None


# ------------------------------------------------------------------ the log
LOG = """LAMMPS (22 Jul 2025 - Update 4)
read_data data.granmech
  1 by 2 by 1 MPI processor grid
Neighbor list info ...
  update: every = 1 steps, delay = 0 steps, check = yes
  master list distance cutoff = 4.674e-06
  ghost atom cutoff = 4.674e-06
  binsize = 8.17e-07, bins = 23 23 85
  (1) pair granular, perpetual
      attributes: half, newton on, size, history
      pair build: half/size/multi/atomonly/newton
      stencil: half/multi/3d
      bin: multi
Per MPI rank memory allocation (min/avg/max) = 14.93 | 14.93 | 14.94 Mbytes
   Step        Atoms        KinEng         c_erot          CPU
         0        1001   4.468231400000001e-11   1e-15   0
       100        1001   4.468238300000002e-11   2e-15   0.059649209
Loop time of 0.0597187 on 2 procs for 100 steps with 1001 atoms

92.2% CPU use with 2 MPI tasks x 1 OpenMP threads

MPI task timing breakdown:
Section |  min time  |  avg time  |  max time  |%varavg| %total
---------------------------------------------------------------
Pair    | 0.011278   | 0.01804    | 0.024801   |   5.0 | 30.21
Neigh   | 0.0010153  | 0.0014227  | 0.0018302  |   1.1 |  2.38
Comm    | 0.030271   | 0.036905   | 0.043539   |   3.5 | 61.80
Output  | 4.0416e-05 | 6.4736e-05 | 8.9057e-05 |   0.0 |  0.11
Modify  | 0.0012799  | 0.0016357  | 0.0019915  |   0.9 |  2.74
Other   |            | 0.001651   |            |       |  2.76

Nlocal:          500.5 ave         662 max         339 min
Total # of neighbors = 1689
Ave neighs/atom = 1.6873127
Neighbor list builds = 5
Dangerous builds = 0
"""


def test_parse_log():
    r = lammps_deck.parse_log(LOG)
    assert r["lammps_version"] == "22 Jul 2025 - Update 4" and r["processor_grid"] == [1, 2, 1]
    ni = r["neighbor_info"]
    assert (ni["bin"], ni["stencil"], ni["pair_build"]) == ("multi", "half/multi/3d", "half/size/multi/atomonly/newton")
    assert ni["binsize_m"] == 8.17e-07 and ni["master_cutoff_m"] == 4.674e-06
    assert r["time_split"]["Comm"]["percent"] == 61.80 and r["time_split"]["Other"]["avg_s"] == 0.001651
    assert (r["total_neighbors"], r["neighbor_builds"], r["dangerous_builds"]) == (1689, 5, 0)
    assert r["ke_final"] == 4.468238300000002e-11 and r["thermo_first"]["c_erot"] == 1e-15
    assert r["grain_steps_per_s"] == pytest.approx(1001 * 100 / 0.0597187)
    assert r["cpu_use_percent"] == 92.2


# ------------------------------------------------------------ LAMMPS itself
@pytest.mark.skipif(not HAVE_LAMMPS, reason="no LAMMPS venv (bash benchmarks/lammps_setup.sh)")
def test_lammps_reads_the_bodies(tmp_path, workload):
    """LAMMPS' step-0 kinetic energies are granmech's (velocities, omega, masses,
    radii arrived), the multi bins are used, and the held bodies do not move."""
    data = lammps_deck.write_data(str(tmp_path / lammps_deck.DATA_FILE), **{
        k: workload.bodies[k] for k in ("positions", "radii", "masses", "types", "velocities", "lx", "ly",
                                        "zlo", "zhi", "omega", "held", "periodic")})
    b = workload.bodies
    lammps_deck.write_input(str(tmp_path / lammps_deck.INPUT_FILE), lammps_deck.DATA_FILE,
                            lammps_deck.default_material(), b["radii"], b["masses"], b["types"], 20,
                            n_held=data["n_held"], gravity=b["gravity"], final_dump="final.txt")
    res = lammps_deck.run_deck(str(tmp_path), np_ranks=1, timeout=120)
    tc = peer_benchmark.transfer_check(workload, res)
    assert tc["atoms"] == workload.n
    assert tc["rel_diff"]["ke"] < 1e-13 and tc["rel_diff"]["erot"] < 1e-13
    assert res["neighbor_info"]["bin"] == "multi"
    rows = (tmp_path / "final.txt").read_text().split("ITEM: ATOMS")[1].splitlines()[1:]
    final = np.array([[float(w) for w in row.split()] for row in rows])
    start = lammps_deck.read_data(str(tmp_path / lammps_deck.DATA_FILE))
    n_held = data["n_held"]
    np.testing.assert_array_equal(final[:n_held, 1:4], start["x"][:n_held])       # held: not moved
    assert np.all(np.any(final[n_held:, 1:4] != start["x"][n_held:], axis=1))     # the rest moved


def test_code_under_test_names_the_checkout():
    code = peer_benchmark.code_under_test()
    assert {"granmech_path", "numba_version", "git_head", "git_dirty", "granmech_is_this_checkout"} <= set(code)
    if code["git_head"] is not None:           # the package is the granmech/ of a checkout
        assert len(code["git_head"]) == 40 and isinstance(code["git_dirty"], bool)
        assert all(p == p.strip() for p in code["git_dirty_paths"])      # whole paths, relative


def test_cpu_model_reads_name_family_and_model():
    text = ("processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 25\nmodel\t\t: 1\n"
            "model name\t: AMD EPYC\n\nprocessor\t: 1\ncpu family\t: 25\nmodel\t\t: 1\n"
            "model name\t: AMD EPYC\n")
    assert peer_benchmark.cpu_model(text) == "AMD EPYC (family 25, model 1)"
    assert peer_benchmark.cpu_model("processor\t: 0\n") is None
    assert "cpu_model" in peer_benchmark.code_under_test()


def test_result_json_is_written_atomically(tmp_path):
    """numpy scalars become plain numbers; a result that cannot be written leaves the
    previous file as it was and no temporary file behind."""
    import json

    path = tmp_path / "r.json"
    peer_benchmark.write_json(str(path), {"rate": np.float64(2.5), "builds": np.int64(3)})
    assert json.loads(path.read_text()) == {"rate": 2.5, "builds": 3}
    with pytest.raises(TypeError):
        peer_benchmark.write_json(str(path), {"bad": object()})
    assert json.loads(path.read_text()) == {"rate": 2.5, "builds": 3}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.json"]
