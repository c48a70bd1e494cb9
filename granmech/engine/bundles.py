"""Named bundles of the arrays the compiled kernels take (numba namedtuples: a field
is read at compile time, so a bundle costs nothing inside the kernels)."""

from collections import namedtuple

#: columns of a body's row (:attr:`granmech.engine.Simulation.rows`): position
#: [m], velocity [m/s], angular velocity [rad/s] (3 each) and S: radius [m] and
#: the inertia shares Z/m [1/kg], Z/I [1/(kg m^2)] of the friction update
ROW_X, ROW_V, ROW_W, ROW_S, ROW_WIDTH = 0, 3, 6, 9, 12

#: columns of a body's row of the accumulator A (:attr:`granmech.engine.Simulation.A`)
#: that the force loop adds into: force [A_F, A_F+3), torque [A_T, A_T+3) and
#: contact count A_C = A_T + 3 (the pair's results add 4 adjacent columns at
#: once: the force with the unused column A_F + 3, the torque with the count);
#: one row of 64 bytes (one cache line) per body
A_F, A_T, A_C = 0, 4, 7
N_ACC = 8
#: dissipative components per body kept for the energy ledger
#: (:func:`granmech.engine.forces._add_i`)
N_LEDGER = 12
#: their columns in a body's row of :attr:`granmech.engine.Simulation.D` (and
#: of the run files' checkpoints): normal damping force [N], sliding force [N],
#: sliding torque, rolling torque [N m], three each
D_DAMP, D_SLIDE, D_STORQUE, D_ROLL = 0, 3, 6, 9
#: their columns in the force loop's sums (each range's scratch, the large
#: bodies' sums): the rolling torque before the sliding torque, so that two of
#: a pair's three groups of four are its two bodies' shares negated
#: (:data:`granmech.engine.forces.G_D0`)
S_DAMP, S_SLIDE, S_ROLL, S_STORQUE = 0, 3, 6, 9

#: every per-body array of a step (SI): positions, velocities, angular velocities,
#: the accumulator A (per body: force, torque, contact count of the last force
#: evaluation of a run; columns A_F, A_T, A_C above), radius and inertia shares
#: (N, 3), inverse masses and inertias (0 for a held body), the small-body mask,
#: the periodic images, the bodies' rows, of which x, v, w and S are views (the
#: force loop and the kick pass read the rows), and D, the 12 dissipative parts
#: per body of the last force evaluation that kept them ((N, 0) without the ledger)
Bodies = namedtuple("Bodies", ["x", "v", "w", "A", "S", "inv_m", "inv_I", "small", "image", "rows", "D"])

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

#: the second half kick of a force evaluation (:func:`granmech.engine.verlet.kick_chunk`):
#: whether the force ranges make it (``on``), whether the next step's first half
#: kick and drift follow (``then_drift``), the bodies' positions at the last list
#: build [m] and their squared half skins [m^2]
SecondKick = namedtuple("SecondKick", ["on", "then_drift", "x_ref", "lim2"])

#: what a step accumulates: the work per channel [J], per-chunk power sums, the
#: per-chunk largest displacements and non-finite flags
Workspace = namedtuple("Workspace", ["work", "acc", "dmax", "bad"])
