"""A custom experiment on the engine: one grain dropped onto a small porous target.

    python examples/grain_on_target.py --v 0.5     # below the sticking speed: it stays
    python examples/grain_on_target.py --v 20      # it digs in or bounces off

Builds the bodies with State.from_spheres, runs a Simulation with the energy
ledger and prints the grain's height and speed, and where the energy went.
"""

import argparse

import numpy as np

import granmech as gm


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--v", type=float, default=2.0, help="speed of the falling grain [m/s]")
    ap.add_argument("--side", type=float, default=14.0, help="target side [R]")
    ap.add_argument("--steps", type=int, default=20_000, help="time steps")
    a = ap.parse_args(argv)

    mat = gm.Material()
    R = mat.radius
    target = gm.build_target(mat, phi=0.3, side_R=a.side, seed=2)
    grains = target.to_state()
    # the new grain: 1 R above the highest grain, above the box centre, moving down
    top = grains.x[:, 2].max() + R
    drop = np.array([[grains.box.lx / 2, grains.box.ly / 2, top + 2 * R]])
    bodies = gm.State.from_spheres(np.vstack([grains.x, drop]), R, mat, grains.box,
                                   v=np.vstack([np.zeros_like(grains.x), [[0.0, 0.0, -a.v]]]))
    dropped_id = bodies.ids[-1]

    sim = gm.Simulation(bodies, mat)              # default time step, energy ledger on
    e0 = sim.energies()
    for _ in range(10):
        sim.run(a.steps // 10)
        k = int(np.flatnonzero(sim.state.ids == dropped_id)[0])   # bodies are reordered: follow the id
        z = (sim.state.x[k, 2] - top) / R
        speed = float(np.linalg.norm(sim.state.v[k]))
        print(f"t = {sim.state.time * 1e9:8.1f} ns   height above the surface {z:6.2f} R   speed {speed:.3g} m/s")
    e = sim.energies()
    moved = {key: e[key] - e0[key] for key in ("ke_trans", "ke_rot", "e_elastic", "e_adhesive",
                                               "w_normal", "w_slide", "w_roll", "w_twist")}
    ke0 = 0.5 * bodies.mass[0] * a.v**2
    print("energy, as a fraction of the grain's kinetic energy at the start:")
    for key, val in moved.items():
        print(f"  {key:11s} {val / ke0:+.4f}")
    print(f"  balance     {(e['total'] - e0['total']) / ke0:+.2e}")
    return sim


if __name__ == "__main__":
    main()
