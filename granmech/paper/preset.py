"""The reference study as a sweep: :func:`paper_spec` at one of the :data:`SCALES`.

Blocks ``speed``, ``repeats`` and ``gamma`` (docs/model.md §6; the table of
blocks and scales is in docs/study.md, "The reference study"), and the
``drift`` plateau rule of small boxes (docs/study.md, "Stopping in small
boxes: the drift speed").
"""

from __future__ import annotations

import math
from typing import Any

from ..material import Material, ParameterError
from ..study import Block, SweepSpec

__all__ = ["BLOCKS", "PHIS", "GAMMAS", "REPEAT_PHI", "REPEAT_V", "REPEAT_N", "REPEAT_OFFSET_R", "GAMMA_PHI", "GAMMA_V",
           "PLATEAU_DEPTH_R", "PLATEAU_WINDOW", "SCALES", "drift_speed", "drift_plateau_R", "paper_spec"]

#: The study's blocks, in the order of the report's tables.
BLOCKS = ("speed", "repeats", "gamma")
#: The paper's filling factors.
PHIS = (0.191, 0.228, 0.267, 0.307, 0.347)
#: Surface energies of the adhesion study [J/m^2].
GAMMAS = (0.002, 0.005, 0.010, 0.020, 0.050, 0.100, 0.200)
#: phi, speed [m/s], count and offset disc radius [R] of the repeated impacts; phi and speed of the adhesion study.
REPEAT_PHI, REPEAT_V, REPEAT_N, REPEAT_OFFSET_R = 0.267, 30.0, 9, 3.0
GAMMA_PHI, GAMMA_V = 0.307, 30.0

#: Default plateau criterion of ImpactConfig: depth change [R] over the window [s].
PLATEAU_DEPTH_R, PLATEAU_WINDOW = 0.2, 2e-6

#: The scales.  side_R: box side [R]; heights_phi: target height [R] per phi
#: (speed and repeats blocks); heights_gamma: per gamma (adhesion block;
#: missing -> the phi's); impact: ImpactConfig values common to every run (SI);
#: plateau: "drift" applies :func:`drift_plateau_R` (small boxes), "default"
#: keeps ImpactConfig's.
SCALES: dict[str, dict[str, Any]] = {
    "full": {
        "side_R": 93.0,
        "phis": PHIS,
        "speeds": (1.0, 2.0, 4.0, 7.0, 12.0, 20.0, 30.0),
        "heights_phi": {0.191: 110.0, 0.228: 100.0, 0.267: 93.0, 0.307: 93.0, 0.347: 93.0},
        "repeats": REPEAT_N,
        "gammas": GAMMAS,
        "heights_gamma": {0.002: 150.0, 0.005: 130.0, 0.010: 115.0, 0.020: 100.0},
        "impact": {"t_max": 60e-6, "t_after_stop": 2e-6, "frame_every": 5e-6},
        "plateau": "default",
    },
    "reduced": {
        "side_R": 40.0,
        "phis": PHIS,
        "speeds": (1.0, 3.0, 10.0, 30.0),
        "heights_phi": {0.191: 85.0, 0.228: 70.0, 0.267: 58.0, 0.307: 50.0, 0.347: 44.0},
        "repeats": REPEAT_N,
        "gammas": GAMMAS,
        "heights_gamma": {0.002: 80.0, 0.005: 72.0, 0.010: 64.0, 0.020: 58.0, 0.100: 46.0, 0.200: 44.0},
        "impact": {"t_max": 25e-6, "t_after_stop": 1e-6, "frame_every": 5e-6},
        "plateau": "drift",
    },
    "tiny": {
        "side_R": 16.0,
        "phis": (0.191, 0.267, 0.347),
        "speeds": (2.0, 30.0),
        "heights_phi": {0.191: 60.0, 0.267: 40.0, 0.347: 32.0},
        "repeats": 2,
        "gammas": (0.005, 0.050),
        "heights_gamma": {0.005: 50.0},
        "repeat_phi": 0.267,
        "gamma_phi": 0.347,
        "impact": {"t_max": 12e-6, "t_after_stop": 0.5e-6, "frame_every": 2e-6, "plateau_window": 1e-6},
        "plateau": "drift",
    },
}


def drift_speed(n_grains: int, v: float, projectile_radius_R: float = 3.0) -> float:
    """The common speed m_p v / (M + m_p) [m/s] of projectile and free target once all momentum is shared.

    Masses in grain masses (projectile: radius^3); docs/study.md, "Stopping in
    small boxes: the drift speed".
    """
    mp = projectile_radius_R ** 3
    return mp * v / (n_grains + mp)


def drift_plateau_R(n_grains: int, v: float, window: float = PLATEAU_WINDOW,
                    radius: float = Material().radius, projectile_radius_R: float = 3.0) -> float:
    """The plateau depth [R] over ``window`` [s] of the ``"drift"`` rule.

    max(0.2 R per 2 µs = 0.076 m/s, 2 × :func:`drift_speed`) times the window,
    rounded up to 0.01 R (``radius`` [m]); docs/study.md, "Stopping in small
    boxes: the drift speed".
    """
    v_pl = max(PLATEAU_DEPTH_R * radius / PLATEAU_WINDOW, 2.0 * drift_speed(n_grains, v, projectile_radius_R))
    return math.ceil(100.0 * v_pl * window / radius) / 100.0


def paper_spec(scale: str = "reduced") -> SweepSpec:
    """The study as a :class:`~granmech.study.SweepSpec` (blocks ``speed``, ``repeats``, ``gamma``)."""
    from ..target import n_grains_for

    if scale not in SCALES:
        raise ParameterError(f"unknown scale {scale!r}; choose one of {', '.join(SCALES)}")
    sc = SCALES[scale]
    side, imp = sc["side_R"], dict(sc["impact"])
    window = imp.get("plateau_window", PLATEAU_WINDOW)
    mat = Material()

    def run_fixed(phi, height, v):
        f = {"side_R": side, "height_R": height, **imp}
        if sc["plateau"] == "drift":
            f["plateau_depth_R"] = max(imp.get("plateau_depth_R", PLATEAU_DEPTH_R) * window / PLATEAU_WINDOW,
                                       drift_plateau_R(n_grains_for(mat, phi, side, height), v, window))
        return f

    blocks = []
    for phi in sc["phis"]:
        h = sc["heights_phi"][phi]
        for v in sc["speeds"]:
            blocks.append(Block("speed", grid={"phi": [phi], "v": [v]}, fixed=run_fixed(phi, h, v)))
    rphi = sc.get("repeat_phi", REPEAT_PHI)
    blocks.append(Block("repeats", grid={"phi": [rphi], "v": [REPEAT_V], "repeat": [sc["repeats"]]},
                        fixed={**run_fixed(rphi, sc["heights_phi"][rphi], REPEAT_V),
                               "random_offset_R": REPEAT_OFFSET_R}))
    gphi = sc.get("gamma_phi", GAMMA_PHI)
    for g in sc["gammas"]:
        h = sc["heights_gamma"].get(g, sc["heights_phi"].get(gphi))
        blocks.append(Block("gamma", grid={"phi": [gphi], "v": [GAMMA_V], "gamma": [g]},
                            fixed=run_fixed(gphi, h, GAMMA_V)))
    return SweepSpec(blocks=blocks, name=f"paper-{scale}")
