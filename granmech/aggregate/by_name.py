"""Every aggregate builder by its name, with its size parameters (the CLI and sweeps use it)."""

from __future__ import annotations

from ..material import Material, ParameterError
from .ballistic import bam, bcca, bpca
from .build import Aggregate
from .sphere import porous_sphere

#: Builder name -> the size parameters it takes (n: grains; k: 2^k grains; radius_R [R], phi [-]).
BUILDER_SIZES = {"sphere": ("radius_R", "phi"), "bpca": ("n",), "bam1": ("n",), "bam2": ("n",), "bcca": ("k",)}


def build_aggregate(builder: str, material: Material, seed: int = 0, *, n: int | None = None,
                    k: int | None = None, radius_R: float | None = None, phi: float | None = None) -> Aggregate:
    """The aggregate of ``builder`` ("sphere", "bpca", "bam1", "bam2", "bcca") with its size
    parameters (:data:`BUILDER_SIZES`; the others must be None) and PCG64 ``seed``."""
    if builder not in BUILDER_SIZES:
        raise ParameterError(f"unknown builder {builder!r}; one of {', '.join(BUILDER_SIZES)}")
    given = {"n": n, "k": k, "radius_R": radius_R, "phi": phi}
    need = BUILDER_SIZES[builder]
    for name, value in given.items():
        if name in need and value is None:
            raise ParameterError(f"builder {builder} needs {name} ({', '.join(need)})")
        if name not in need and value is not None:
            raise ParameterError(f"builder {builder} takes {', '.join(need)}, not {name}")
    if builder == "sphere":
        return porous_sphere(radius_R, phi, material, seed)
    if builder == "bcca":
        return bcca(k, material, seed)
    if builder == "bpca":
        return bpca(n, material, seed)
    return bam(n, material, seed, migrations=1 if builder == "bam1" else 2)
