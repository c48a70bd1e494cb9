#!/usr/bin/env python3
"""An aggregate projectile (docs/physics.md, "An aggregate projectile"): a porous sphere of
27 grains (radius 4.76 R, phi = 0.25: the mass of the solid 3 R projectile) at 30 m/s into
the target of the projectile-size series, the plateau by the drift rule of the small box.

    granmech target --phi 0.267 --side 40 --height 110 --seed 3 -o t40x110.h5
    python3 examples/aggregate_projectile.py [ANGLE_DEG]      # -> aggregate_projectile.h5
    granmech analyze aggregate_projectile.h5 --figures figs
"""
import sys
from pathlib import Path

import numpy as np

import granmech as gm
from granmech.aggregate import porous_sphere
from granmech.paper.preset import drift_plateau_R

TARGET = "t40x110.h5"
PROJECTILE = Path("porous_sphere_27.h5")
angle = float(sys.argv[1]) if len(sys.argv) > 1 else 0.0
state, mat, params, checks = gm.io.load_target(TARGET)
if not PROJECTILE.exists():
    porous_sphere(4.76, 0.25, mat, seed=1).save(PROJECTILE)
n = int(np.count_nonzero(state.types == 1))
plateau = drift_plateau_R(n, 30.0, projectile_radius_R=3.0)     # the solid projectile of the same mass
out = "aggregate_projectile.h5" if angle == 0 else f"aggregate_projectile_{angle:g}deg.h5"
run = gm.Impact(TARGET, v=30.0, projectile_file=str(PROJECTILE), incidence_deg=angle, seed=0,
                plateau_depth_R=plateau, t_max=25e-6, t_after_stop=1e-6, out=out, overwrite=True)
res = run.run()
print(n, plateau, res["stopped"], res["t_stop"], res["penetration_depth_R"], res["wall_s"], flush=True)
