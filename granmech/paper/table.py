"""Reading the results table of :func:`granmech.study.run_sweep`: a block's rows, columns as floats.

Columns are those of docs/study.md, "Keys, files, exactly once", and
docs/analysis.md, "6. The summary"; a null value stays NaN here, with its
reason in the row's ``reasons``.
"""

from __future__ import annotations

import json
import math

import numpy as np

__all__ = ["in_block", "ok_rows", "numeric", "mean_sd", "fmt", "missing_note", "series_by", "unstopped", "pick"]


def in_block(df, name: str) -> np.ndarray:
    """Boolean mask of the rows that belong to block ``name`` (column ``blocks``, ";"-separated)."""
    if "blocks" not in df:
        return np.zeros(len(df), dtype=bool)
    return df["blocks"].astype(str).str.split(";").apply(lambda b: name in b).to_numpy()


def ok_rows(df):
    """The rows whose ``status`` is not ``failed``."""
    return df[df["status"] != "failed"] if "status" in df else df


def numeric(df, col: str) -> np.ndarray:
    """A column as float (None/missing -> NaN); a missing column is all NaN."""
    if col not in df:
        return np.full(len(df), np.nan)
    vals = []
    for v in df[col].tolist():
        try:
            f = float(v) if v is not None and not isinstance(v, str) else float("nan")
        except (TypeError, ValueError):
            f = float("nan")
        vals.append(f)
    return np.asarray(vals, dtype=float)


def mean_sd(x) -> tuple[float | None, float | None, int]:
    """(mean, sample sd, count) of the finite values; None where undefined."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return None, None, 0
    return float(x.mean()), (float(x.std(ddof=1)) if len(x) > 1 else None), len(x)


def fmt(v, sd=None, digits=3) -> str:
    """``v`` to ``digits`` significant digits, "± sd" when given; a dash for None/NaN."""
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "—"
    s = f"{v:.{digits}g}"
    if sd is not None and math.isfinite(sd):
        s += f" ± {sd:.2g}"
    return s


def missing_note(df, col: str, what: str) -> str | None:
    """"what: n of N runs have no value (reasons)" for a column with nulls, else None."""
    vals = numeric(df, col)
    n_miss = int(np.sum(~np.isfinite(vals)))
    if not n_miss:
        return None
    reasons = set()
    if "reasons" in df:
        for r, v in zip(df["reasons"].tolist(), vals):
            if not np.isfinite(v) and isinstance(r, str):
                with_reason = json.loads(r).get(col)
                if with_reason:
                    reasons.add(with_reason.split(";")[0][:90])
    extra = f" ({'; '.join(sorted(reasons)[:2])})" if reasons else ""
    return f"{what}: {n_miss} of {len(vals)} runs have no value{extra}"


def series_by(df, group: str, x: str, y: str) -> dict:
    """{group value: (x array, y array)} sorted by x, rows with NaN y dropped (counted)."""
    out = {}
    gv = numeric(df, group)
    xv, yv = numeric(df, x), numeric(df, y)
    for val in sorted(set(gv[np.isfinite(gv)].tolist())):
        m = (gv == val) & np.isfinite(xv) & np.isfinite(yv)
        o = np.argsort(xv[m])
        out[val] = (xv[m][o], yv[m][o])
    return out


def unstopped(df, group: str, x: str) -> dict:
    """{group value: (x, depth at the end of the run [R])} for the runs without a stop (no D)."""
    d = df[~np.isfinite(numeric(df, "penetration_depth_R"))]
    return series_by(d, group, x, "depth_final_R")


def pick(df, block: str, phi=None, v=None, prefer_repeat0=True) -> dict | None:
    """The first non-failed row of a block (closest phi / v [m/s] when given), as a dict."""
    sub = ok_rows(df)[in_block(ok_rows(df), block)]
    if len(sub) == 0:
        return None
    score = np.zeros(len(sub))
    if phi is not None:
        score += np.abs(numeric(sub, "phi") - phi) * 100
    if v is not None:
        score += np.abs(np.log(numeric(sub, "v") / v))
    if prefer_repeat0:
        score += numeric(sub, "repeat") * 1e-3
    return sub.iloc[int(np.argmin(score))].to_dict()
