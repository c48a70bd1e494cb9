"""Tests of granmech.io: HDF5 run files, atomic writing, LAMMPS dump export."""

from __future__ import annotations

import json
import math
import os

import h5py
import numpy as np
import pytest

from granmech import __version__
from granmech import io
from granmech.material import Material
from granmech.state import Box, State

MAT = Material()
R = MAT.radius


def make_state(n: int = 200, seed: int = 0, L: float = 20 * R) -> State:
    """Random bodies with random velocities, spins, images, a projectile, time and step."""
    rng = np.random.default_rng(seed)
    box = Box(lx=L, ly=1.5 * L, zlo=0.0, zhi=L)
    x = rng.uniform(0, 1, (n, 3)) * [box.lx, box.ly, box.zhi]
    types = np.ones(n, np.int32)
    types[-1] = 2
    radius = np.full(n, R)
    radius[-1] = 3 * R
    st = State.from_positions(x, box, MAT, radius=radius, types=types)
    st.v = rng.normal(size=(n, 3))
    st.omega = rng.normal(size=(n, 3)) * 1e5
    st.image = rng.integers(-3, 4, size=(n, 2)).astype(np.int32)
    st.ids = rng.permutation(n) + 1
    st.time = float(rng.uniform(0, 1e-5))
    st.step = int(rng.integers(0, 10**6))
    return st


def assert_states_identical(a: State, b: State) -> None:
    for name in ("x", "v", "omega", "radius", "mass", "inertia", "ids", "types", "image"):
        xa, xb = getattr(a, name), getattr(b, name)
        assert xa.dtype == xb.dtype, name
        assert xa.shape == xb.shape, name
        assert np.array_equal(xa, xb), name  # bit for bit (no NaN in states)
    assert a.box == b.box
    assert a.time == b.time and type(b.time) is float
    assert a.step == b.step and type(b.step) is int


def same(a, b) -> bool:
    """Equal in value and type, recursively; arrays equal in dtype, shape and bits."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
    if isinstance(a, (float, np.floating)):
        return (a == b) or (math.isnan(a) and math.isnan(b))
    return a == b


# ------------------------------------------------------------------ frames

def test_frame_round_trip_bit_for_bit(tmp_path):
    st = make_state()
    path = tmp_path / "run.h5"
    with io.atomic_h5(path) as f:
        io.write_header(f, "impact")
        assert io.write_frame(f, st) == "/frames/000000"
        st2 = make_state(seed=1)
        st2.box = st.box
        assert io.write_frame(f, st2) == "/frames/000001"
    back = io.read_frame(path, 0)
    assert_states_identical(st, back)
    assert_states_identical(st2, io.read_frame(path))          # "last"
    assert_states_identical(st2, io.read_frame(path, -1))
    assert_states_identical(st, io.read_frame(path, -2))
    assert io.n_frames(path) == 2
    assert np.array_equal(io.frame_times(path), [st.time, st2.time])
    assert [s.step for s in io.iter_frames(path)] == [st.step, st2.step]
    with pytest.raises(IndexError, match="2 frame"):
        io.read_frame(path, 2)
    with h5py.File(path, "r") as f:
        g = f["frames/000000"]
        assert g["x"].dtype == np.float64 and g["ids"].dtype == np.int64
        assert g["types"].dtype == np.int32 and g["image"].shape == (st.n, 2)
        assert {k: g[k].attrs["unit"] for k in g} == io.FRAME_UNITS
        assert f["box"].attrs["boundary"] == "pp pp ff"


def test_frame_refuses_other_box_and_duplicate_index(tmp_path):
    st = make_state()
    with io.atomic_h5(tmp_path / "a.h5") as f:
        io.write_header(f, "impact")
        io.write_frame(f, st, index=3)
        with pytest.raises(ValueError, match="already exists"):
            io.write_frame(f, st, index=3)
        assert io.write_frame(f, st) == "/frames/000004"
        other = make_state(L=30 * R)
        with pytest.raises(ValueError, match="box"):
            io.write_frame(f, other)


def test_empty_state_frame(tmp_path):
    box = Box(10 * R, 10 * R, 0.0, 10 * R)
    st = State.from_positions(np.zeros((0, 3)), box, MAT)
    with io.atomic_h5(tmp_path / "e.h5") as f:
        io.write_header(f, "target")
        io.write_frame(f, st)
    assert_states_identical(st, io.read_frame(tmp_path / "e.h5"))


# ------------------------------------------------------------ dict attrs

NESTED = {
    "int": 3, "neg": -2**63, "big": 2**70, "float": 0.1, "tiny": 5e-324, "nan": float("nan"),
    "inf": -float("inf"), "true": True, "false": False, "none": None,
    "str": "granmech µm", "empty_str": "",
    "np_f32": np.float32(1.5), "np_i16": np.int16(-7), "np_bool": np.bool_(True),
    "arr_f8": np.random.default_rng(0).normal(size=(4, 3)), "arr_i4": np.arange(5, dtype=np.int32),
    "arr_bool": np.array([True, False, True]), "arr_empty": np.zeros((0, 3)),
    "arr_str": np.array(["a", "bcd"]), "arr_0d": np.array(2.5),
    "list_f": [0.1, 0.2, 1e300], "list_i": [1, 2, 3], "list_b": [True, False], "list_2d": [[1, 2], [3, 4]],
    "list_empty": [], "list_mixed": [1, 2.5, "x", None, True], "list_str": ["a", "b"],
    "tuple_i": (1, 2), "tuple_mixed": (1, "a"), "ragged": [[1], [2, 3]],
    "sub": {"a": 1.0, "deeper": {"b": None, "c": np.arange(3), "d": {"e": "f"}}, "empty": {}},
}


def test_dict_attrs_round_trip_exact(tmp_path):
    path = tmp_path / "d.h5"
    with h5py.File(path, "w") as f:
        io.write_dict_attrs(f.create_group("g"), NESTED)
    with h5py.File(path, "r") as f:
        back = io.read_dict_attrs(f["g"])
        assert f["g"].attrs["none"] == io.values.NULL_MARKER         # the JSON null marker
        assert isinstance(f["g/sub"], h5py.Group)             # nested dict -> subgroup
        assert isinstance(f["g/arr_f8"], h5py.Dataset)        # arrays -> datasets
        assert isinstance(f["g/list_f"], h5py.Dataset)
    for k in NESTED:
        assert same(NESTED[k], back[k]), k
    assert same(NESTED, back)


def test_dict_attrs_json_mode_and_update(tmp_path):
    with h5py.File(tmp_path / "j.h5", "w") as f:
        g = f.create_group("g")
        io.write_dict_attrs(g, {"a": {"x": 1, "y": [1.0, None]}, "b": 1}, nested="json")
        assert isinstance(g.attrs["a"], str) and json.loads(g.attrs["a"]) == {"x": 1, "y": [1.0, None]}
        io.write_dict_attrs(g, {"l": [0.1, 0.2], "t": (1, 2)}, nested="json")
        assert isinstance(g.attrs["l"], str) and "l" not in g and "t" not in g
        back = io.read_dict_attrs(g)
        assert same(back, {"a": {"x": 1, "y": [1.0, None]}, "b": 1, "l": [0.1, 0.2], "t": (1, 2)})
        io.write_dict_attrs(g, {"b": "replaced", "c": np.ones(2)}, nested="json")
        back = io.read_dict_attrs(g)
        assert same(back, {"a": {"x": 1, "y": [1.0, None]}, "b": "replaced", "l": [0.1, 0.2], "t": (1, 2),
                           "c": np.ones(2)})
        with pytest.raises(TypeError):
            io.write_dict_attrs(g, {1: 2})
        with pytest.raises(ValueError):
            io.write_dict_attrs(g, {"a/b": 2})
        before = io.read_dict_attrs(g)
        with pytest.raises(TypeError):
            io.write_dict_attrs(g, {"b": 5, "obj": object()})
        with pytest.raises(TypeError):
            io.write_dict_attrs(g, {"l": [object()]})
        assert same(io.read_dict_attrs(g), before)  # a refused dict changes nothing


# ---------------------------------------------------------- atomic write

def test_atomic_write_exception_leaves_nothing(tmp_path):
    path = tmp_path / "t.h5"
    with pytest.raises(RuntimeError, match="boom"):
        with io.atomic_h5(path) as f:
            io.write_header(f, "target")
            io.write_frame(f, make_state())
            raise RuntimeError("boom")
    assert list(tmp_path.iterdir()) == []
    with pytest.raises(RuntimeError):
        with io.atomic_output(path) as tmp:
            tmp.write_text("partial")
            raise RuntimeError("interrupted")
    assert list(tmp_path.iterdir()) == []


def test_stale_temporaries_of_dead_writers_removed(tmp_path):
    """A writer killed mid-write (SIGKILL) leaves its temporary file; the next
    atomic write of the same file removes it if its process is gone, and keeps
    those of live processes and of other hosts."""
    import subprocess
    import sys
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)
    dead_pid = int(dead.stdout)
    path = tmp_path / "run.h5"
    stale = tmp_path / f".run.h5.tmp-{io.atomic._HOST}-{dead_pid}-abcd1234"
    live = tmp_path / f".run.h5.tmp-{io.atomic._HOST}-{os.getppid()}-abcd1234"
    other = tmp_path / f".run.h5.tmp-otherhost-{dead_pid}-abcd1234"
    unrelated = tmp_path / f".other.h5.tmp-{io.atomic._HOST}-{dead_pid}-abcd1234"
    for p in (stale, live, other, unrelated):
        p.write_text("partial")
    with io.atomic_output(path) as tmp:
        tmp.write_text("complete")
    assert path.read_text() == "complete"
    assert not stale.exists()
    assert live.exists() and other.exists() and unrelated.exists()


def test_atomic_write_exception_keeps_old_file(tmp_path):
    path = tmp_path / "t.txt"
    path.write_text("old")
    with pytest.raises(KeyboardInterrupt):
        with io.atomic_output(path, overwrite=True) as tmp:
            assert tmp.parent == path.parent and tmp.name.startswith(".t.txt.tmp-")
            tmp.write_text("new")
            raise KeyboardInterrupt
    assert path.read_text() == "old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.txt"]
    with io.atomic_output(path, overwrite=True) as tmp:
        tmp.write_text("new")
    assert path.read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.txt"]


def test_existing_file_without_overwrite(tmp_path):
    st = make_state()
    path = tmp_path / "t.h5"
    io.save_target(path, st, MAT, {}, {})
    before = path.read_bytes()
    with pytest.raises(FileExistsError, match="--overwrite"):
        io.save_target(path, st, MAT, {}, {})
    with pytest.raises(FileExistsError, match="--overwrite"):
        io.export_lammps_dump(st, path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t.h5"]
    st.step += 1
    io.save_target(path, st, MAT, {}, {}, overwrite=True)
    assert io.load_target(path)[0].step == st.step


def test_missing_directory(tmp_path):
    with pytest.raises(FileNotFoundError, match="does not exist"):
        with io.atomic_output(tmp_path / "nope" / "a.h5"):
            pass


# -------------------------------------------------------------- targets

def test_target_round_trip_and_info(tmp_path):
    st = make_state()
    mat = MAT.replace(gamma=0.002)
    params = {"phi": 0.307, "side_R": 93.0, "seed": 7, "surface_correction": True,
              "retries": {"directions": 50}, "note": None, "phis": [0.191, 0.228]}
    checks = {"n_grains": st.n - 1, "filling_factor": 0.3071, "max_overlap": 1.2e-9,
              "n_blocked": 0, "phi_z": np.linspace(0.2, 0.3, 31), "hist": {"edges": np.arange(4.0), "ok": True}}
    io.save_target(tmp_path / "t.h5", st, mat, params, checks)
    st2, mat2, params2, checks2 = io.load_target(tmp_path / "t.h5")
    assert_states_identical(st, st2)
    assert mat2 == mat
    assert same(params2, params)
    assert same(checks2, checks)

    info = io.file_info(tmp_path / "t.h5")
    text = json.dumps(info)  # JSON-serialisable
    assert json.loads(text)["kind"] == "target"
    assert info["format"] == "granmech" and info["format_version"] == io.FORMAT_VERSION
    assert info["code_version"] == __version__
    assert info["n_frames"] == 1 and info["n_bodies"] == st.n
    assert info["n_by_type"] == {"grain": st.n - 1, "projectile": 1}
    assert info["frame_times"] == [st.time]
    assert info["material"]["gamma"] == 0.002 and info["material_units"]["gamma"] == "J/m^2"
    assert info["box"]["lx"] == st.box.lx and info["box"]["boundary"] == "pp pp ff"
    assert info["params"]["retries"] == {"directions": 50}
    assert info["checks"]["filling_factor"] == 0.3071 and info["checks"]["n_blocked"] == 0
    assert info["checks"]["hist"] == {"ok": True}
    assert info["check_arrays"]["phi_z"]["shape"] == [31]
    assert "hist/edges" in info["check_arrays"]


def test_load_target_errors_name_the_file(tmp_path):
    missing = tmp_path / "missing.h5"
    with pytest.raises(FileNotFoundError, match="missing.h5.*target"):
        io.load_target(missing)
    text = tmp_path / "notes.txt"
    text.write_text("not a target\n")
    with pytest.raises(ValueError, match="notes.txt.*not an HDF5 file.*target"):
        io.load_target(text)
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = np.arange(3)
    with pytest.raises(ValueError, match="foreign.h5.*not a granmech file.*target"):
        io.load_target(foreign)
    impact = tmp_path / "impact.h5"
    with io.atomic_h5(impact) as f:
        io.write_header(f, "impact")
    with pytest.raises(ValueError, match="impact.h5.*'impact' file, not a 'target'"):
        io.load_target(impact)
    newer = tmp_path / "newer.h5"
    with io.atomic_h5(newer) as f:
        io.write_header(f, "target")
        f.attrs["format_version"] = io.FORMAT_VERSION + 1
    with pytest.raises(ValueError, match="newer.h5.*version"):
        io.load_target(newer)
    with pytest.raises(ValueError, match="directory"):
        io.load_target(tmp_path)
    with pytest.raises(ValueError, match="not an HDF5"):
        io.file_info(text)


# ---------------------------------------------------------- LAMMPS dump

def test_dump_round_trip_exact(tmp_path):
    st = make_state()
    st.x[0, 2] = -0.5 * R          # below zlo: z bounds must widen
    path = tmp_path / "a.dump"
    io.export_lammps_dump(st, path, timestep=42)
    lines = path.read_text().splitlines()
    assert lines[:5] == ["ITEM: TIMESTEP", "42", "ITEM: NUMBER OF ATOMS", str(st.n), "ITEM: BOX BOUNDS pp pp ff"]
    assert lines[8] == "ITEM: ATOMS id type radius x y z vx vy vz omegax omegay omegaz"
    (fr,) = io.read_lammps_dump(path)
    assert fr["timestep"] == 42 and fr["n_atoms"] == st.n
    assert fr["boundary"] == ["pp", "pp", "ff"]
    zlo = min(st.box.zlo, float(np.min(st.x[:, 2] - st.radius)))
    zhi = max(st.box.zhi, float(np.max(st.x[:, 2] + st.radius)))
    assert np.array_equal(fr["box_bounds"], [[0.0, st.box.lx], [0.0, st.box.ly], [zlo, zhi]])
    c = fr["columns"]
    assert list(c) == list(io.DUMP_COLUMNS)
    assert np.array_equal(c["id"], st.ids) and np.array_equal(c["type"], st.types)
    assert np.array_equal(c["radius"], st.radius)
    assert np.array_equal(np.column_stack([c["x"], c["y"], c["z"]]), st.x)
    assert np.array_equal(np.column_stack([c["vx"], c["vy"], c["vz"]]), st.v)
    assert np.array_equal(np.column_stack([c["omegax"], c["omegay"], c["omegaz"]]), st.omega)


def test_dump_frames_extra_and_from_run(tmp_path):
    a, b = make_state(seed=3), make_state(seed=4)
    b.box = a.box
    dphi = np.linspace(-0.1, 0.1, a.n)
    n = io.export_lammps_dump_frames([a, b], tmp_path / "m.dump", extra=[{"dphi": dphi}, None])
    assert n == 2
    fr = io.read_lammps_dump(tmp_path / "m.dump")
    assert [f["timestep"] for f in fr] == [a.step, b.step]
    assert np.array_equal(fr[0]["columns"]["dphi"], dphi) and "dphi" not in fr[1]["columns"]
    assert np.array_equal(fr[1]["columns"]["x"], b.x[:, 0])

    with io.atomic_h5(tmp_path / "run.h5") as f:
        io.write_header(f, "impact")
        io.write_frame(f, a)
        io.write_frame(f, b)
    assert io.export_run_to_lammps(tmp_path / "run.h5", tmp_path / "r.dump") == 2
    fr2 = io.read_lammps_dump(tmp_path / "r.dump")
    assert np.array_equal(fr2[1]["columns"]["vz"], b.v[:, 2])
    assert io.export_run_to_lammps(tmp_path / "run.h5", tmp_path / "last.dump", frames="last") == 1
    assert io.read_lammps_dump(tmp_path / "last.dump")[0]["timestep"] == b.step
    assert not [p for p in os.listdir(tmp_path) if ".tmp-" in p]
