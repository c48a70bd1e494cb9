"""granmech: mechanics of adhesive micrometre grains, and the experiments built on it.

Build a porous target, shoot a projectile into it, analyse the stop, the crater,
the compaction and the ejecta; or set up any spheres and run the engine.  All
quantities are SI (m, kg, s, N, J); names ending in ``_R`` are in grain radii.
The model: docs/model.md; the analyses: docs/analysis.md.

    >>> import granmech as gm
    >>> target = gm.build_target(gm.Material(), phi=0.3, side_R=16, seed=1)
    >>> run = gm.Impact(target, v=5.0, t_max=2e-6)
    >>> run.run()                                  # doctest: +SKIP
    >>> a = run.analyze(); a.penetration_depth_R   # doctest: +SKIP

Public names
------------
Material          the grains' material (silica defaults) and its derived quantities
ParameterError    raised for a bad parameter; the message gives the unit
Box               the simulation volume: periodic in x and y, open in z
State             every body as arrays (x, v, omega, radius, mass, ...); State.from_spheres
Simulation        the engine: velocity Verlet on neighbour lists, the energy ledger
SimulationError   raised when a run cannot go on (unstable step, NaN)
default_timestep  the default time step for a material and largest speed [s]
Target            a built porous target; Target.save / Target.load
build_target      grow a porous target of filling factor phi
Aggregate         a dust aggregate of equal grains; Aggregate.save / Aggregate.load
aggregate         the aggregate builders (bpca, bcca, bam, porous_sphere) and their checks
CollisionConfig   every parameter of an aggregate collision, validated
AggregateCollision  two aggregates (or an aggregate and a SolidSphere) collided at speed v,
                  impact parameter b: run, resume, analyse
SolidSphere       a solid sphere of radius radius_R R as the second body of a collision
ImpactConfig      every parameter of an impact run, validated
Impact            one impact experiment (a solid or an aggregate projectile, normal or
                  oblique): run, resume, analyse
ImpactRun         the impact's engine-level object (series, ledger, checkpoints)
Analysis          every measurement of one run, read like a dict
analyze           the Analysis of an impact run file
Sweep             a sweep over targets and impacts, or over aggregate collisions (a TOML file or a dict)
run_sweep         run a sweep's missing points, serially or on Dask; the results table
outcome_table     the outcome classes of a collision sweep's table, with binomial intervals
outcome_figures   the outcome map and the figures of a collision sweep
io                the file format: targets, runs, frames, LAMMPS dumps
analysis          the analyses as objects (Stopping, Creep, Crater, Compaction, Ejecta, ...)
collide           two-body collisions: restitution, contact time, sticking velocity
"""

import importlib as _importlib
import os as _os

# Threads of numba's OpenMP layer (libgomp) spin briefly after a parallel
# region, then sleep: a short spin bridges the three regions of a step, and
# sleeping afterwards leaves the cores to other work (benchmarks/README.md).
# A user's own settings are kept.
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
_os.environ.setdefault("GOMP_SPINCOUNT", "30000")

__version__ = "0.1.0"

#: public name -> module that defines it (imported on first use, so that the
#: command line starts without compiling anything)
_PUBLIC = {
    "Material": ("material", "Material"), "ParameterError": ("material", "ParameterError"),
    "Box": ("state", "Box"), "State": ("state", "State"),
    "Simulation": ("engine", "Simulation"), "SimulationError": ("engine", "SimulationError"),
    "default_timestep": ("timestep", "default_timestep"),
    "Target": ("target", "Target"), "build_target": ("target", "build_target"),
    "Aggregate": ("aggregate", "Aggregate"),
    "CollisionConfig": ("aggregate_collision", "CollisionConfig"),
    "AggregateCollision": ("aggregate_collision", "AggregateCollision"),
    "SolidSphere": ("aggregate_collision", "SolidSphere"),
    "ImpactConfig": ("config", "ImpactConfig"),
    "ImpactRun": ("impact", "ImpactRun"),
    "Impact": ("experiments", "Impact"), "analyze": ("experiments", "analyze"),
    "Analysis": ("analysis.result", "Analysis"),
    "Sweep": ("study", "SweepSpec"), "run_sweep": ("study", "run_sweep"),
    "outcome_table": ("study", "outcome_table"), "outcome_figures": ("study", "outcome_figures"),
}
_MODULES = ("io", "analysis", "collide", "aggregate")

__all__ = [*_PUBLIC, *_MODULES, "__version__"]


def __getattr__(name: str):
    if name in _PUBLIC:
        module, attr = _PUBLIC[name]
        value = getattr(_importlib.import_module(f".{module}", __name__), attr)
    elif name in _MODULES:
        value = _importlib.import_module(f".{name}", __name__)
    else:
        raise AttributeError(f"module 'granmech' has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))
