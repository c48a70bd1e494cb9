"""Porous target builder: tree growth at the lowest local filling factor (docs/model.md §3;
Ringl, Bringa & Urbassek, PRE 86, 061313 (2012), Sec. II C).

Algorithm, surface-correction modes, checks and measurements: docs/target.md.
Modules (each imports only those above it):

* :mod:`.geometry` -- sphere-slab fractions, periodic wrap, cell grid helpers
* :mod:`.queues`   -- compiled bucket queue and indexed heap
* :mod:`.growth`   -- compiled growth kernels (free-site test, local counts, grow loop)
* :mod:`.checks`   -- :func:`target_checks`, :func:`describe`
* :mod:`.build`    -- :class:`Target`, parameter validation, :func:`build_target`
* :mod:`.settle`   -- :func:`settle_check`

The names below are re-exported; module-level settings such as ``PHI_MAX`` or
``PROGRESS_CHUNK`` are read from :mod:`granmech.target.build`, so patch them there.
"""

from .build import (DEFAULT_SURFACE_CORRECTION, MIN_SIDE_R, OVERLAP_TOL, PHI_MAX, PROGRESS_CHUNK,
                    SURFACE_CORRECTIONS, Target, build_target, n_grains_for, surface_mode, validate_params)
from .checks import describe, target_checks
from .geometry import sphere_fraction_inside
from .settle import settle_check

__all__ = ["DEFAULT_SURFACE_CORRECTION", "MIN_SIDE_R", "OVERLAP_TOL", "PHI_MAX", "PROGRESS_CHUNK",
           "SURFACE_CORRECTIONS", "Target", "build_target", "describe", "n_grains_for", "settle_check",
           "sphere_fraction_inside", "surface_mode", "target_checks", "validate_params"]
