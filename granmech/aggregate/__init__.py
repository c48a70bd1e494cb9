"""Dust aggregates of equal grains: ballistic builders, a porous sphere, structural checks.

docs/aggregates.md.  Lengths are SI (m) unless the name ends in ``_R`` (units of
the grain radius R).  Modules (each imports only those above it):

* :mod:`.checks`    -- :func:`aggregate_checks`, :func:`fractal_dimension`, exact shell volumes
* :mod:`.build`     -- :class:`Aggregate`, validation, the contact distance 2R - delta_equ
* :mod:`.ballistic` -- :func:`bpca`, :func:`bcca`, :func:`bam`
* :mod:`.ball`      -- compiled growth kernels of the porous sphere
* :mod:`.sphere`    -- :func:`porous_sphere`
* :mod:`.by_name`   -- :func:`build_aggregate`: any builder by its name
"""

from .ballistic import bam, bcca, bpca
from .build import Aggregate, contact_distance
from .by_name import BUILDER_SIZES, build_aggregate
from .checks import CONTACT_TOL_R, aggregate_checks, ball_volume_inside, describe, fractal_dimension, \
    shell_filling_factors
from .sphere import porous_sphere

__all__ = ["Aggregate", "BUILDER_SIZES", "build_aggregate", "CONTACT_TOL_R", "aggregate_checks", "ball_volume_inside", "bam", "bcca", "bpca",
           "contact_distance", "describe", "fractal_dimension", "porous_sphere", "shell_filling_factors"]
