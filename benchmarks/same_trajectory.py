"""Are two revisions' trajectories the same bit for bit?

    python benchmarks/same_trajectory.py --out A.json            # this checkout
    (cd OTHER_CHECKOUT && python PATH/same_trajectory.py --out B.json)
    python benchmarks/same_trajectory.py --compare A.json B.json

Runs (1) the benchmark impact (``granmech.bench.bench_state``, ledger on) for
``--steps`` steps and (2) a short full impact through the command line
(target, run file), and records SHA-256 digests of every body array ordered by
id, of the work of every dissipation channel, of the projectile series, the
ledger and every frame.  Uses only interfaces that every revision since the
friction update has.
"""

import argparse
import hashlib
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np


def digest(a) -> str:
    a = np.ascontiguousarray(np.asarray(a))
    return hashlib.sha256(a.tobytes() + str(a.dtype).encode() + str(a.shape).encode()).hexdigest()[:16]


def by_id(state) -> dict:
    o = np.argsort(state.ids)
    return {k: digest(getattr(state, k)[o]) for k in ("x", "v", "omega", "image", "ids", "radius", "mass")}


def bench_run(n: int, steps: int) -> dict:
    from granmech.bench import bench_state
    from granmech.material import Material
    try:
        from granmech.engine import Simulation
    except ImportError:
        from granmech.integrator import Simulation
    mat = Material()
    state, _ = bench_state(mat, phi=0.267, n=n)
    sim = Simulation(state, mat, v_max=60.0)
    sim.run(steps)
    return {"step": int(sim.state.step), **by_id(sim.state), "work": digest(sim.work),
            "builds": int(sim.nlist.stats.builds)}


def impact_run(tmp: Path) -> dict:
    import h5py

    exe = [sys.executable, "-m", "granmech"]
    t, r = tmp / "t.h5", tmp / "r.h5"
    subprocess.run(exe + ["target", "--phi", "0.3", "--side", "16", "--seed", "3", "-o", str(t)],
                   check=True, capture_output=True)
    cfg = tmp / "c.toml"
    cfg.write_text("t_max = 1.5e-6\nframe_every = 0.5e-6\nplateau_window = 0.5e-6\nt_after_stop = 0.2e-6\n")
    subprocess.run(exe + ["impact", str(t), "--v", "8", "-o", str(r), "--config", str(cfg), "-q"],
                   check=True, capture_output=True)
    out = {}
    with h5py.File(r, "r") as f:
        for grp in ("projectile", "ledger"):
            for k in f[grp]:
                out[f"{grp}/{k}"] = digest(f[grp][k][()])
        for name in f["frames"]:
            for k in f["frames"][name]:
                out[f"frames/{name}/{k}"] = digest(f["frames"][name][k][()])
        for k, v in f["result"].attrs.items():
            if k not in ("wall_s", "cpu_s", "__types__"):
                out[f"result@{k}"] = str(v)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", type=Path)
    ap.add_argument("--n", type=int, default=20_000)
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--compare", nargs=2, type=Path)
    a = ap.parse_args()
    if a.compare:
        x, y = (json.loads(p.read_text()) for p in a.compare)
        keys = sorted(set(x) | set(y))
        differ = [k for k in keys if x.get(k) != y.get(k)]
        print(f"{len(keys)} digests, {len(differ)} differ" + ("".join(f"\n  {k}: {x.get(k)} / {y.get(k)}"
                                                                     for k in differ)))
        sys.exit(1 if differ else 0)
    res = {f"bench/{k}": v for k, v in bench_run(a.n, a.steps).items()}
    with tempfile.TemporaryDirectory() as d:
        res.update({f"impact/{k}": v for k, v in impact_run(Path(d)).items()})
    a.out.write_text(json.dumps(res, indent=1, sort_keys=True))
    print(f"{len(res)} digests -> {a.out}")


if __name__ == "__main__":
    main()
