"""A sweep: blocks of cartesian products of parameters, expanded into validated points.

:class:`SweepSpec` reads the sweep file (TOML; its format is in docs/study.md,
"Sweep files") or is built in Python (as :mod:`granmech.paper` does);
:meth:`SweepSpec.points` checks everything before anything runs.
"""

from __future__ import annotations

import itertools
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..material import ParameterError
from .keys import aggregate_key, collision_key, collision_run_config, run_config, run_key, target_key
from .params import AGGREGATE_PARAMS, TARGET_PARAMS, as_list, check_names, validate_aggregate, validate_collision, \
    validate_impact, validate_target

#: The kinds of sweep: an impact into a target, or a collision of two aggregates; per kind
#: (the parameters of the bodies, their validation, the run's validation, the bodies' key,
#: the run's key).
KIND_RULES = {
    "impact": (TARGET_PARAMS, validate_target, validate_impact, target_key, run_key),
    "collision": (AGGREGATE_PARAMS, validate_aggregate, validate_collision, aggregate_key, collision_key),
}
KINDS = tuple(KIND_RULES)


@dataclass
class Block:
    """One cartesian product: ``grid`` (name -> list of values) and ``fixed`` values."""

    name: str
    grid: dict[str, list]
    fixed: dict[str, Any] = field(default_factory=dict)


@dataclass
class Point:
    """One run of a sweep: the bodies' parameters, the run's configuration, keys, labels.

    Of an impact (``kind`` "impact"): ``target`` holds every target parameter
    (defaults filled in; height_R resolved) and ``impact`` ``ImpactConfig.to_dict()``.
    Of a collision (``kind`` "collision"): ``target`` holds the aggregate parameters
    (also as ``aggregate``) and ``impact`` ``CollisionConfig.to_dict()`` (also as
    ``collision``).  ``key`` / ``target_key``: the keys of :mod:`granmech.study.keys`
    (of a collision, ``target_key`` names its pair of aggregates); ``block``: the name
    of the first block that produced it (``blocks``: all of them, when two blocks give
    the same configuration); ``repeat``: the repeat index (0 when not repeated).
    """

    key: str
    target_key: str
    block: str
    repeat: int
    target: dict
    impact: dict
    blocks: tuple = ()
    kind: str = "impact"

    @property
    def aggregate(self) -> dict:
        """The aggregate parameters of a collision point."""
        return self.target

    @property
    def collision(self) -> dict:
        """``CollisionConfig.to_dict()`` of a collision point."""
        return self.impact

    def config(self) -> dict:
        """The full configuration whose hash is the key."""
        if self.kind == "collision":
            return collision_run_config(self.target, self.impact)
        return run_config(self.target, self.impact)

    def columns(self) -> dict:
        """The configuration columns of the results table."""
        cols: dict[str, Any] = {"key": self.key, "target_key": self.target_key, "block": self.block,
                                "blocks": ";".join(self.blocks or (self.block,)), "repeat": self.repeat}
        cols.update(self.target)
        for k, v in self.impact.items():
            if k == "offset_R":
                cols["offset_x_R"], cols["offset_y_R"] = float(v[0]), float(v[1])
            elif k == "material":
                for mk, mv in sorted(v.items()):
                    cols[f"material_{mk}"] = mv
            else:
                cols[k] = v
        return cols


@dataclass
class SweepSpec:
    """A sweep: blocks of cartesian products (docs/study.md, "Sweep files").

    name : a label (the results table and the report use it)
    run_figures : write every run's analysis figures into ``runs/<key>/figures``
    source : the sweep file it was read from, if any (for messages)
    kind : "impact" (default) or "collision" (two aggregates, docs/study.md "Collision sweeps")
    """

    blocks: list[Block]
    name: str = "sweep"
    run_figures: bool = False
    source: str | None = None
    kind: str = "impact"

    # ---------------------------------------------------------------- parsing
    @classmethod
    def from_dict(cls, d: Mapping[str, Any], source: str | None = None) -> "SweepSpec":
        """Parse the TOML structure (``sweep``, ``fixed``, ``grid`` tables)."""
        where = source or "sweep"
        unknown_top = sorted(set(d) - {"sweep", "fixed", "grid"})
        if unknown_top:
            raise ParameterError(f"{where}: unknown table(s) {unknown_top}; a sweep file has [sweep], "
                                 f"[fixed] and [grid] (or [[grid]] blocks)")
        meta = d.get("sweep", {})
        if not isinstance(meta, Mapping):
            raise ParameterError(f"{where}: [sweep] must be a table")
        bad_meta = sorted(set(meta) - {"name", "run_figures", "kind"})
        if bad_meta:
            raise ParameterError(f"{where}: unknown [sweep] key(s) {bad_meta}; known: name, run_figures, kind")
        kind = meta.get("kind", "impact")
        if kind not in KINDS:
            raise ParameterError(f"{where}: [sweep] kind must be one of {', '.join(KINDS)}, got {kind!r}")
        fixed = d.get("fixed", {})
        if not isinstance(fixed, Mapping):
            raise ParameterError(f"{where}: [fixed] must be a table of parameter = value")
        check_names(fixed, f"{where} [fixed]", grid=False, kind=kind)
        raw = d.get("grid")
        if raw is None:
            raise ParameterError(f"{where}: no [grid] table: the grid is empty (give at least one parameter "
                                 f"with its list of values)")
        tables = [raw] if isinstance(raw, Mapping) else list(raw)
        if not tables:
            raise ParameterError(f"{where}: [[grid]] holds no block: the grid is empty")
        blocks = [_parse_block(tb, i, len(tables), fixed, where, kind) for i, tb in enumerate(tables)]
        return cls(blocks=blocks, name=str(meta.get("name", Path(source).stem if source else "sweep")),
                   run_figures=bool(meta.get("run_figures", False)), source=source, kind=kind)

    @classmethod
    def from_toml(cls, path: str | os.PathLike) -> "SweepSpec":
        """Read a sweep file (TOML); nothing is validated beyond the layout until :meth:`points`."""
        from ..config import read_toml

        return cls.from_dict(read_toml(path, "sweep file"), source=str(path))

    @classmethod
    def load(cls, spec: "SweepSpec | str | os.PathLike | Mapping") -> "SweepSpec":
        """A SweepSpec as is, the TOML structure as a dict, or the path of a sweep file."""
        if isinstance(spec, SweepSpec):
            return spec
        if isinstance(spec, Mapping):
            return cls.from_dict(spec)
        return cls.from_toml(spec)

    def to_dict(self) -> dict:
        """The TOML structure back (``[[grid]]`` blocks with their own ``fixed``)."""
        meta = {"name": self.name, "run_figures": self.run_figures}
        if self.kind != "impact":
            meta["kind"] = self.kind
        return {"sweep": meta,
                "grid": [{"name": b.name, **b.grid, "fixed": dict(b.fixed)} for b in self.blocks]}

    # ----------------------------------------------------------------- points
    def points(self) -> list[Point]:
        """Every point of the sweep, validated, in block and grid order, without duplicates.

        Raises :class:`ParameterError` before anything is computed when any
        point is invalid (the message names the block and the parameter).
        """
        if self.kind not in KINDS:
            raise ParameterError(f"{self.source or self.name}: kind must be one of {', '.join(KINDS)}, "
                                 f"got {self.kind!r}")
        out: dict[str, Point] = {}
        for block in self.blocks:
            names = list(block.grid)
            for combo in itertools.product(*(block.grid[k] for k in names)):
                values = {**block.fixed, **dict(zip(names, combo))}
                for p in _expand(values, block.name, self.source or self.name, self.kind):
                    if p.key in out:
                        old = out[p.key]
                        if block.name not in old.blocks:
                            old.blocks = old.blocks + (block.name,)
                    else:
                        out[p.key] = p
        if not out:
            raise ParameterError(f"{self.source or self.name}: the sweep has no point")
        return list(out.values())


def _parse_block(tb: Any, i: int, n: int, fixed: Mapping[str, Any], where: str, kind: str) -> Block:
    """Grid table number ``i`` of ``n`` -> a Block (its ``fixed`` merged over the file's)."""
    if not isinstance(tb, Mapping):
        raise ParameterError(f"{where}: grid block {i} must be a table")
    tb = dict(tb)
    name = str(tb.pop("name", "main" if n == 1 else f"block{i}"))
    bfixed = tb.pop("fixed", {})
    if not isinstance(bfixed, Mapping):
        raise ParameterError(f"{where}: [grid.fixed] of block '{name}' must be a table")
    bw = f"{where} [grid '{name}']"
    if not tb:
        raise ParameterError(f"{bw}: the grid is empty (no parameter with a list of values)")
    check_names(tb, bw, grid=True, kind=kind)
    check_names(bfixed, f"{bw} fixed", grid=False, kind=kind)
    both = sorted(set(tb) & (set(bfixed) | set(fixed)))
    if both:
        raise ParameterError(f"{bw}: parameter(s) {both} given both in the grid and as fixed values")
    return Block(name=name, grid={k: as_list(k, v, bw) for k, v in tb.items()}, fixed={**fixed, **bfixed})


def _expand(values: dict, block: str, where: str, kind: str = "impact") -> list[Point]:
    """One grid combination -> its points (one per repeat), validated."""
    bw = f"{where} [grid '{block}']"
    values = dict(values)
    repeat = values.pop("repeat", None)
    if repeat is None:
        seeds = [None]
    else:
        if isinstance(repeat, bool) or not isinstance(repeat, int) or repeat < 1:
            raise ParameterError(f"{bw}: repeat must be an integer >= 1 (number of repeated {kind}s), "
                                 f"got {repeat!r}")
        if "seed" in values:
            raise ParameterError(f"{bw}: give either repeat (seeds 0 .. repeat-1) or seed, not both")
        seeds = list(range(repeat))
    names, check_bodies, check_run, bodies_key, key_of = KIND_RULES[kind]
    bodies = check_bodies({k: values.pop(k) for k in names if k in values}, bw)
    points = []
    for i, seed in enumerate(seeds):
        run = dict(values)
        if seed is not None:
            run["seed"] = seed
        cfg = check_run(run, bodies, bw)
        points.append(Point(key=key_of(bodies, cfg), target_key=bodies_key(bodies), block=block, repeat=i,
                            target=bodies, impact=cfg, blocks=(block,), kind=kind))
    return points
