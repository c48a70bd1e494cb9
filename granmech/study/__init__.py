"""Sweeps: many independent impact or collision runs, each stored under the key of its full configuration.

The sweep file, the keys, the layout of a sweep directory, the executors
(Dask or serial), the results table and the outcome maps of collision sweeps are
described in docs/study.md.

Modules, each importing only those above it: :mod:`.keys` (canonical
configurations and keys), :mod:`.params` (known parameters, validation),
:mod:`.spec` (SweepSpec, Block, Point), :mod:`.store` (files of a sweep
directory), :mod:`.table` (results rows and table), :mod:`.tasks` (one point),
:mod:`.executors` (serial, Dask), :mod:`.sweep` (run_sweep), :mod:`.outcomes`
(outcome fractions and figures of a collision sweep's table).
"""

from .executors import EXECUTORS, available_cores, check_executor, local_cluster_size
from .keys import KEY_LENGTH, KEY_VERSION, canonical_json, run_config, run_key, target_config, target_key
from .outcomes import outcome_figures, outcome_table, wilson_interval
from .params import AGGREGATE_DEFAULTS, AGGREGATE_PARAMS, COLLISION_PARAMS, IMPACT_PARAMS, KNOWN_PARAMS, \
    SWEEP_PARAMS, TARGET_DEFAULTS, TARGET_PARAMS, TARGET_UNITS
from .spec import KINDS, Block, Point, SweepSpec
from .store import aggregate_paths, load_record, run_dir, target_path
from .sweep import run_sweep
from .table import record_row, results_table, write_results
from .tasks import ensure_aggregates, ensure_target, run_point

__all__ = [
    "KEY_VERSION", "KEY_LENGTH", "TARGET_PARAMS", "TARGET_DEFAULTS", "TARGET_UNITS", "IMPACT_PARAMS", "SWEEP_PARAMS",
    "KNOWN_PARAMS", "EXECUTORS", "Block", "SweepSpec", "Point", "canonical_json", "target_config", "run_config",
    "target_key", "run_key", "target_path", "run_dir", "ensure_target", "run_point", "load_record",
    "record_row", "run_sweep", "write_results", "results_table", "local_cluster_size", "available_cores",
    "check_executor", "KINDS", "AGGREGATE_PARAMS", "AGGREGATE_DEFAULTS", "COLLISION_PARAMS", "aggregate_paths",
    "ensure_aggregates", "outcome_table", "outcome_figures", "wilson_interval",
]
