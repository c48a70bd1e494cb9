"""The analysis of one impact as one object: every key of `granmech analyze --json`."""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from ..io.values import jsonable
from .runfile import analyze_run


class Analysis(Mapping):
    """Every measurement of one impact run (docs/analysis.md), read like a dict.

    ``a["crater_diameter_R"]`` or ``a.crater_diameter_R``; a quantity that could not
    be computed is None and ``a.reasons[key]`` says why; ``a.figures`` lists the
    files written (empty unless figures were asked for).  Units follow the key
    names: ``_R`` in grain radii, otherwise SI.
    """

    def __init__(self, values: Mapping[str, Any], source: str | None = None):
        self._values = dict(values)
        self.source = source

    @classmethod
    def of_run(cls, path: str | Path, figures: str | Path | None = None) -> "Analysis":
        """Analyse an impact run file; ``figures``: a directory to draw every figure into."""
        return cls(analyze_run(path, figures_dir=figures), source=str(path))

    def __getitem__(self, key: str) -> Any:
        return self._values[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._values)

    def __len__(self) -> int:
        return len(self._values)

    def __getattr__(self, key: str) -> Any:
        try:
            return self.__dict__["_values"][key]
        except KeyError:
            raise AttributeError(f"no analysis result {key!r}") from None

    def __dir__(self):
        return sorted(set(super().__dir__()) | set(self._values))

    @property
    def reasons(self) -> dict:
        """{key: why it is None}."""
        return dict(self._values.get("reasons", {}))

    @property
    def figures(self) -> list:
        """Paths of the figures written."""
        return list(self._values.get("figures", []))

    def to_dict(self) -> dict:
        """The flat dict (what `granmech analyze --json` prints)."""
        return dict(self._values)

    def to_json(self, **kw) -> str:
        return json.dumps(jsonable(self._values), default=str, allow_nan=True, **kw)

    def __repr__(self) -> str:
        keys = ("penetration_depth_R", "t_stop", "crater_diameter_R", "ejecta_yield")
        shown = ", ".join(f"{k}={self._values.get(k)!r}" for k in keys if k in self._values)
        return f"Analysis({shown}, ... {len(self)} keys)"

