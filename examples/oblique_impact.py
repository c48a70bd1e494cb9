#!/usr/bin/env python3
"""An oblique impact (docs/physics.md, "An oblique impact"): the solid 3 R projectile at 30 m/s
along a path at ANGLE degrees from the normal into the target of the projectile-size series,
the plateau by the drift rule of the small box.

    granmech target --phi 0.267 --side 40 --height 110 --seed 3 -o t40x110.h5
    python3 examples/oblique_impact.py 45            # -> oblique_45deg.h5
    granmech analyze oblique_45deg.h5 --figures figs
"""
import sys

import numpy as np

import granmech as gm
from granmech.paper.preset import drift_plateau_R

TARGET = "t40x110.h5"
angle = float(sys.argv[1])
state, mat, params, checks = gm.io.load_target(TARGET)
n = int(np.count_nonzero(state.types == 1))
plateau = drift_plateau_R(n, 30.0, projectile_radius_R=3.0)
run = gm.Impact(TARGET, v=30.0, incidence_deg=angle, plateau_depth_R=plateau, t_max=25e-6, t_after_stop=1e-6,
                out=f"oblique_{angle:g}deg.h5", overwrite=True)
res = run.run()
print(angle, n, plateau, res["stopped"], res["t_stop"], res["penetration_depth_R"], res["wall_s"], flush=True)
