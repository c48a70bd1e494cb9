"""One impact with its analysis and figures, from Python.

    python examples/impact.py                      # a 24 R target at phi = 0.3, 5 m/s
    python examples/impact.py --side 40 --v 30 --t-max 20e-6 -o my-impact

Writes OUT/target.h5, OUT/run.h5, OUT/analysis.json and OUT/figures/*.png.
"""

import argparse
from pathlib import Path

import granmech as gm


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--phi", type=float, default=0.3, help="filling factor")
    ap.add_argument("--side", type=float, default=24.0, help="target side and height [R]")
    ap.add_argument("--seed", type=int, default=1, help="target seed")
    ap.add_argument("--v", type=float, default=5.0, help="impact speed [m/s]")
    ap.add_argument("--t-max", type=float, default=6e-6, help="largest simulated time [s]")
    ap.add_argument("-o", "--out", type=Path, default=Path("impact-example"), help="output directory")
    a = ap.parse_args(argv)

    a.out.mkdir(parents=True, exist_ok=True)
    target = gm.build_target(gm.Material(), phi=a.phi, side_R=a.side, seed=a.seed)
    target.save(a.out / "target.h5", overwrite=True)
    print(f"target: {target.n} grains, phi = {target.checks['phi_bulk']:.3f}")

    run = gm.Impact(target, v=a.v, out=a.out / "run.h5", overwrite=True, t_max=a.t_max,
                    plateau_window=0.5e-6, t_after_stop=0.5e-6, frame_every=1e-6)
    run.run()
    print(run.summary())

    result = run.analyze(figures=a.out / "figures")
    (a.out / "analysis.json").write_text(result.to_json(indent=1))
    for key in ("penetration_depth_R", "t_stop", "crater_diameter_R", "crater_depth_R", "compaction_max",
                "ejecta_yield", "energy_balance_residual"):
        value = result[key]
        print(f"{key:26s} {value if value is not None else 'not computed: ' + result.reasons.get(key, '')}")
    print(f"{len(result.figures)} figures in {a.out / 'figures'}")
    return result


if __name__ == "__main__":
    main()
