"""granmech: mechanics of adhesive micrometre grains and the impact workflow built on it.

All quantities are SI inside the code (m, kg, s, N, J). Lengths in results are
also reported in units of the grain radius R where the name says ``_R``.
"""

import os as _os

# Threads of numba's OpenMP layer (libgomp) spin briefly after a parallel
# region, then sleep.  A step has three regions back to back: a short spin
# (GOMP_SPINCOUNT, which overrides the PASSIVE policy's zero) bridges them,
# and sleeping afterwards leaves the cores to other work (Dask workers, the
# Python side).  On the 2-core reference machine, 50,000 grains: 1.72e7
# grain-steps/s with no spin, 1.88e7 with 30,000 spins.  The default policy
# (spin, then yield) was measured earlier at 260-420 us per region launch.
# A user's own settings are kept.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
_os.environ.setdefault("GOMP_SPINCOUNT", "30000")

__version__ = "0.1.0"
