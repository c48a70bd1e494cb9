"""The package granmech.paper: the report's wall-time table and the package's layout.

The table is checked on a small hand-made results table whose sums are worked
out here by hand; the layout on the source (``ast``), without importing it.
"""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import granmech.paper
from granmech.paper import write_report
from granmech.paper.tables import cost_rows

PAPER = Path(granmech.paper.__file__).resolve().parent
#: the modules of granmech.paper in import order: each may import only those before it
ORDER = ("preset", "table", "runfiles", "figures", "tables", "report", "run")

NAN = float("nan")


def results_table() -> pd.DataFrame:
    """Six points: one shared by two blocks, one without run_cpu_s (an older run), one failed."""
    rows = [
        # blocks,       status,    run_wall_s, run_cpu_s, n_grains, run_steps
        ("speed", "ran", 10.0, 9.0, 100, 1000),
        ("speed;gamma", "cached", 20.5, NAN, 200, 500),
        ("repeats", "ran", 5.5, 5.0, 100, 2000),
        ("repeats", "cached", 4.0, 3.5, 100, 2000),
        ("gamma", "failed", NAN, NAN, NAN, NAN),
        ("speed", "resumed", 1.5, 1.2, 150, 1000),
    ]
    df = pd.DataFrame(rows, columns=["blocks", "status", "run_wall_s", "run_cpu_s", "n_grains", "run_steps"])
    df["block"] = df["blocks"].str.split(";").str[0]
    df["key"] = [f"k{i}" for i in range(len(df))]
    df["phi"] = [0.2, 0.3, 0.3, 0.3, 0.2, 0.3]
    df["v"] = [3.0, 30.0, 30.0, 30.0, 30.0, 3.0]
    df["gamma"] = [0.05, 0.05, 0.05, 0.05, 0.01, 0.05]
    df["repeat"] = [0, 0, 0, 1, 0, 0]
    df["projectile_radius_R"] = 3.0
    df["plateau_depth_R"] = 0.2
    df["plateau_window"] = 2e-6
    df["task_wall_s"] = 999.0          # the last invocation's task times: not what the study cost
    df["task_cpu_s"] = 999.0
    return df


# by hand, from the table above (row numbers 1-6)
SPEED = {"points": 3, "ran": 1, "cached": 1, "other": {"resumed": 1},               # rows 1, 2, 6
         "wall": 10.0 + 20.5 + 1.5, "wall_missing": 0, "cpu": 9.0 + 1.2, "cpu_missing": 1,
         "steps": 100 * 1000 + 200 * 500 + 150 * 1000, "steps_missing": 0}
REPEATS = {"points": 2, "ran": 1, "cached": 1, "other": {},                         # rows 3, 4
           "wall": 5.5 + 4.0, "wall_missing": 0, "cpu": 5.0 + 3.5, "cpu_missing": 0,
           "steps": 100 * 2000 + 100 * 2000, "steps_missing": 0}
GAMMA = {"points": 2, "ran": 0, "cached": 1, "other": {"failed": 1},                # rows 2, 5
         "wall": 20.5, "wall_missing": 1, "cpu": None, "cpu_missing": 2,
         "steps": 200 * 500, "steps_missing": 1}
TOTAL = {"points": 6, "ran": 2, "cached": 2, "other": {"failed": 1, "resumed": 1},  # each row once
         "wall": 10.0 + 20.5 + 5.5 + 4.0 + 1.5, "wall_missing": 1, "cpu": 9.0 + 5.0 + 3.5 + 1.2, "cpu_missing": 2,
         "steps": 100 * 1000 + 200 * 500 + 100 * 2000 + 100 * 2000 + 150 * 1000, "steps_missing": 1}


def test_cost_rows_sum_the_runs_own_times_per_block_and_in_total():
    got = {r["block"]: r for r in cost_rows(results_table())}
    assert list(got) == ["speed", "repeats", "gamma", "total"]
    for name, want in (("speed", SPEED), ("repeats", REPEATS), ("gamma", GAMMA), ("total", TOTAL)):
        r = got[name]
        assert (r["points"], r["ran"], r["cached"], r["other"]) == \
            (want["points"], want["ran"], want["cached"], want["other"]), name
        assert r["run_wall_s"] == pytest.approx(want["wall"]) and r["run_wall_missing"] == want["wall_missing"]
        if want["cpu"] is None:
            assert r["run_cpu_s"] is None, name          # no row has it: no number
        else:
            assert r["run_cpu_s"] == pytest.approx(want["cpu"]), name
        assert r["run_cpu_missing"] == want["cpu_missing"], name
        assert r["grain_steps"] == pytest.approx(want["steps"]) and r["grain_steps_missing"] == want["steps_missing"]


def test_cost_rows_without_blocks_or_times():
    """A table from before run_cpu_s (and without blocks): only a total, every CPU time missing."""
    df = pd.DataFrame({"status": ["cached", "cached"], "run_wall_s": [1.0, 2.0]})
    (total,) = cost_rows(df)
    assert total["block"] == "total" and total["cached"] == 2 and total["run_wall_s"] == pytest.approx(3.0)
    assert total["run_cpu_s"] is None and total["run_cpu_missing"] == 2


def wall_time_section(text: str) -> tuple[dict[str, list[str]], list[str]]:
    """The report's wall-time table as {first cell: cells}, and the section's other lines."""
    sec = text.split("## Wall time", 1)[1].split("\n## ", 1)[0]
    table, other = {}, []
    for ln in sec.strip().splitlines():
        if ln.startswith("|") and not ln.startswith("|---"):
            cells = [c.strip() for c in ln.strip("|").split("|")]
            table[cells[0]] = cells
        elif ln.strip():
            other.append(ln)
    return table, other


def test_report_wall_time_table(tmp_path):
    path = write_report(results_table(), tmp_path, {}, {"sweep_wall_s": 1.3, "figures_wall_s": 0.5,
                                                        "wall_s": 1.8, "cluster": "2 × 1"})
    table, other = wall_time_section(path.read_text())
    assert table["block"] == ["block", "points", "ran", "cached", "other", "run wall time", "run CPU time",
                              "grain-steps"]
    assert table["speed"] == ["speed", "3", "1", "1", "1 resumed", "32.0 s",
                              "10.2 s (1 of 3 rows lack `run_cpu_s`)", "3.5e+05"]
    assert table["repeats"] == ["repeats", "2", "1", "1", "—", "9.5 s", "8.5 s", "4e+05"]
    assert table["gamma"] == ["gamma", "2", "0", "1", "1 failed", "20.5 s (1 of 2 rows lack `run_wall_s`)",
                              "— (2 of 2 rows lack `run_cpu_s`)", "1e+05 (1 of 2 rows lack it)"]
    assert table["**total**"] == ["**total**", "6", "2", "2", "1 failed, 1 resumed",
                                  "41.5 s (1 of 6 rows lack `run_wall_s`)", "18.7 s (2 of 6 rows lack `run_cpu_s`)",
                                  "7.5e+05 (1 of 6 rows lack it)"]
    assert "999" not in " ".join(" ".join(c) for c in table.values())      # not the tasks' times
    assert other[-1] == "This invocation: 1.8 s wall (sweep 1.3 s, figures 0.5 s); workers × numba threads: 2 × 1."


def test_report_keeps_the_old_timing_call(tmp_path):
    """write_report(df, out, figures, timing) with the three wall times only, as before."""
    path = write_report(results_table(), tmp_path, {}, {"sweep_wall_s": 1.0, "figures_wall_s": 1.0, "wall_s": 2.0})
    _, other = wall_time_section(path.read_text())
    assert other[-1] == "This invocation: 2.0 s wall (sweep 1.0 s, figures 1.0 s)."
    text = path.read_text()
    assert "## Stopping" in text and "## Fitted constants" in text and "## Runs" in text


# ---------------------------------------------------------------- the package's layout
def paper_imports(path: Path):
    """(module of granmech.paper or None, top-level package of an absolute import, names) per import."""
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            for a in node.names:
                yield None, a.name, []
        elif isinstance(node, ast.ImportFrom):
            names = [a.name for a in node.names]
            if node.level == 1:
                yield (node.module or "").split(".")[0], None, names
            elif node.level == 0:
                yield None, node.module or "", names
            else:
                yield None, "granmech." + (node.module or ""), names


def test_the_modules_are_the_documented_ones():
    assert sorted(p.stem for p in PAPER.glob("*.py")) == sorted((*ORDER, "__init__"))
    assert not (PAPER.parent / "paper.py").exists()


@pytest.mark.parametrize("name", [n for n in ORDER if n != "figures"] + ["__init__"])
def test_only_figures_draws(name):
    for _, absolute, names in paper_imports(PAPER / f"{name}.py"):
        mods = [absolute or ""] + ([f"{absolute}.{n}" for n in names] if absolute else [])
        assert not any(m.split(".")[0] == "matplotlib" for m in mods), f"paper/{name}.py imports matplotlib"
        assert not any(m.startswith("granmech.analysis.figures") for m in mods), \
            f"paper/{name}.py imports granmech.analysis.figures"


@pytest.mark.parametrize("name", ORDER)
def test_imports_only_downwards_and_no_private_names(name):
    for own, absolute, names in paper_imports(PAPER / f"{name}.py"):
        if own is not None:
            assert own in ORDER[:ORDER.index(name)], f"paper/{name}.py imports paper/{own}.py"
        if own is not None or (absolute or "").startswith("granmech"):
            assert not [n for n in names if n.startswith("_")], f"paper/{name}.py imports private {names}"


def test_public_names():
    from granmech.paper import (drift_plateau_R, drift_speed, fitted_constants, make_figures, paper_spec,
                                pooled_ejecta, run_paper, write_report)

    assert all(map(callable, (fitted_constants, make_figures, paper_spec, pooled_ejecta, run_paper, write_report)))
    for n in granmech.paper.__all__:
        assert getattr(granmech.paper, n) is not None, n
    assert drift_speed(973, 30.0) == pytest.approx(27 * 30.0 / 1000)
    assert np.isclose(drift_plateau_R(10 ** 6, 1.0), 0.2)     # a large target: the default plateau
