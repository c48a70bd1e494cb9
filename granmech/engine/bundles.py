"""Named bundles of the arrays the compiled kernels take (numba namedtuples: a field
is read at compile time, so a bundle costs nothing inside the kernels)."""

from collections import namedtuple

#: every per-body array of a step (SI): positions, velocities, angular velocities,
#: the accumulator A of the force loop (per body: force, torque, contact count and,
#: with the ledger, the 12 dissipative parts; columns in
#: :mod:`granmech.engine.forces`, A_F ...), radius and inertia shares (N, 3),
#: inverse masses and inertias (0 for a held body), the small-body mask and the
#: periodic images
Bodies = namedtuple("Bodies", ["x", "v", "w", "A", "S", "inv_m", "inv_I", "small", "image"])

#: the scalars of a step: dt [s], gravity [m/s^2], the box periods lx, ly [m]
#: (0 for an open direction: :attr:`granmech.state.Box.periods`), the
#: large bodies' skin [m] and the small bodies' largest displacement since the
#: large bodies' last list build [m]
Step = namedtuple("Step", ["dt", "gz", "lx", "ly", "skin_large", "d_small_at_large_build"])

#: the half Verlet list in body ranges (see NeighborList._flatten_pairs)
PairLists = namedtuple("PairLists", ["own_i", "own_j", "own_start", "cross_i", "cross_j", "cross_i_start",
                                     "cross_by_j", "cross_j_start"])

#: the large bodies' candidate lists and their positions at the last build
LargeLists = namedtuple("LargeLists", ["ids", "start", "index", "x_ref"])

#: what a step accumulates: the work per channel [J], per-chunk power sums, the
#: per-chunk largest displacements and non-finite flags
Workspace = namedtuple("Workspace", ["work", "acc", "dmax", "bad"])
