"""The engine: velocity Verlet for translation and rotation of spheres of any radius,
on neighbour lists, with the energy ledger (docs/model.md §2.6, ARCHITECTURE.md;
custom experiments: docs/engine.md).

==========================  ================================================
:mod:`.bundles`             the named bundles the compiled kernels take
:mod:`.simd`                four adjacent values of a row added at once (vector intrinsics)
:mod:`.neighbors`           cell grid, half Verlet lists in body ranges, per-body skins
:mod:`.verlet`              kick and drift of a chunk, booked power per channel
:mod:`.forces`              the force loop (pair law in SIMD lanes), each range's kick
:mod:`.kick`                first half kick and drift, the stepping loop :func:`advance`
:mod:`.energy`              potential energy and contact counts
:mod:`.simulation`          :class:`Simulation`: state, lists, run, energies, restore
==========================  ================================================
"""

from .neighbors import NeighborList
from .simulation import (CHANNELS, FORCE_CHUNKS, LIST_LEAD, QUIET_SKIN_R, RANGE_BODIES, SKIN_R, SORT_EVERY,
                         Simulation, SimulationError, force_ranges)

__all__ = ["NeighborList", "Simulation", "SimulationError", "CHANNELS", "FORCE_CHUNKS", "RANGE_BODIES",
           "force_ranges", "LIST_LEAD", "QUIET_SKIN_R", "SKIN_R", "SORT_EVERY"]
