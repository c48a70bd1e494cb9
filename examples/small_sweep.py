"""A small sweep from Python: two filling factors x two speeds, run one after the other.

    python examples/small_sweep.py -o sweep-example
    python examples/small_sweep.py --executor dask      # the same on a local Dask cluster

The sweep directory holds every target, run and analysis; running it again only
runs what is missing.  The results table is written as results.csv and .parquet.
"""

import argparse
from pathlib import Path

import granmech as gm


def spec(side_R: float, t_max: float) -> gm.Sweep:
    return gm.Sweep.from_dict({
        "sweep": {"name": "small"},
        "fixed": {"side_R": side_R, "t_max": t_max, "frame_every": t_max / 2},
        "grid": [{"name": "speed", "phi": [0.2, 0.3], "v": [3.0, 10.0]}],
    })


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--side", type=float, default=16.0, help="target side [R]")
    ap.add_argument("--t-max", type=float, default=2e-6, help="simulated time of each run [s]")
    ap.add_argument("--executor", default="serial", choices=["serial", "dask"])
    ap.add_argument("-o", "--out", type=Path, default=Path("sweep-example"), help="sweep directory")
    a = ap.parse_args(argv)

    table = gm.run_sweep(spec(a.side, a.t_max), a.out, executor=a.executor, progress=False)
    cols = ["phi", "v", "status", "n_grains", "projectile_speed_final", "ejecta_yield", "energy_balance_residual"]
    print(table[[c for c in cols if c in table.columns]].to_string(index=False))
    return table


if __name__ == "__main__":
    main()
