"""The Poncelet-type drag law F = -f |v|^alpha of a stopping projectile, and the
fits across runs (docs/analysis.md §1; Ringl, Bringa & Urbassek, PRE 86, 061313
(2012), Sec. III A)."""

from __future__ import annotations

import math
import warnings

import numpy as np

WINDOW_STARTS = ("surface", "contact", "peak_deceleration")

#: the range of the free drag exponent (alpha = 0 is a constant force, inside it); a
#: fit that ends on a bound is refused: the window then holds no drag law
ALPHA_BOUNDS = (-2.0, 6.0)
#: the fit uses at most this many samples of the window (evenly strided; the
#: correlation correction of the errors makes the result independent of it)
MAX_FIT_SAMPLES = 20000
#: the running median is evaluated on at most this many grid times
MAX_SMOOTH_POINTS = 20000


def _log1p_over(u: float, y: np.ndarray) -> np.ndarray:
    """log1p(y)/u with y = -u x; the law has stopped where 1 + y <= 0 (floored at ln 1e-30)."""
    y = np.asarray(y, dtype=float)
    big = y <= -0.5
    out = np.log1p(np.where(big, 0.0, y))
    out = np.where(big, np.log(np.maximum(1.0 + y, 1e-30)), out)
    return out / u


def poncelet_speed(t: np.ndarray, t_s: float, v_s: float, alpha: float, f_over_m: float) -> np.ndarray:
    """v(t) [m/s] of the law m dv/dt = -f v^alpha from v_s at t_s (inverse of Eq. 1).

    ``f_over_m`` in m^(1-alpha) s^(alpha-2); returns 0 where the law (alpha < 1) has stopped.
    Exact near alpha = 1 (no cancellation) and at alpha = 1 (exponential).
    """
    s = np.asarray(t, dtype=float) - t_s
    u = 1.0 - alpha
    x = f_over_m * s
    if u == 0.0:
        return v_s * np.exp(-x)
    y = -u * x * v_s ** (-u)
    out = v_s * np.exp(_log1p_over(u, y))
    return np.where(1.0 + y > 0, out, 0.0)


def poncelet_time(v: np.ndarray, v0: float, alpha: float, m_over_f: float) -> np.ndarray:
    """t(v) [s] of Eq. (1): (m_p/f)(1/(alpha-1))(v^(1-alpha) - v0^(1-alpha)), exact near alpha = 1."""
    v = np.asarray(v, dtype=float)
    u = 1.0 - alpha
    lr = np.log(v / v0)
    if u == 0.0:
        return -m_over_f * lr
    return m_over_f * v0**u * (-np.expm1(u * lr)) / u


def log_model(s, lw, alpha, lnk):
    """ln(v/v_u) of the law in scaled variables s = (t-t_s)/tau, lw = ln(v_s/v_u), k = exp(lnk)."""
    u = 1.0 - alpha
    x = math.exp(lnk) * np.asarray(s, dtype=float)
    if u == 0.0:
        return lw - x
    return lw + _log1p_over(u, -u * x * math.exp(-u * lw))


def autocorr_time(r: np.ndarray) -> float:
    """Integrated autocorrelation time of a series [samples]: 1 + 2 sum rho_k up to the first rho_k <= 0."""
    n = len(r)
    if n < 3:
        return 1.0
    x = r - r.mean()
    var = float(x @ x)
    if var <= 0:
        return 1.0
    fx = np.fft.rfft(x, 2 * n)
    ac = np.fft.irfft(fx * np.conj(fx))[:n] / var
    neg = np.flatnonzero(ac[1:] <= 0)
    m = int(neg[0]) + 1 if len(neg) else n
    return max(1.0, 1.0 + 2.0 * float(ac[1:m].sum()))


def ols(x: np.ndarray, y: np.ndarray) -> dict:
    """Ordinary least squares y = a + b x: slope, intercept, their errors and r^2."""
    n = len(x)
    xm, ym = x.mean(), y.mean()
    sxx = float(np.sum((x - xm) ** 2))
    b = float(np.sum((x - xm) * (y - ym)) / sxx)
    a = ym - b * xm
    res = y - (a + b * x)
    sse = float(np.sum(res**2))
    sst = float(np.sum((y - ym) ** 2))
    s2 = sse / (n - 2) if n > 2 else math.nan
    return {"slope": b, "intercept": float(a), "slope_err": math.sqrt(s2 / sxx) if n > 2 else math.nan,
            "intercept_err": math.sqrt(s2 * (1.0 / n + xm**2 / sxx)) if n > 2 else math.nan,
            "r2": 1.0 - sse / sst if sst > 0 else math.nan}


def range_extent(z: np.ndarray, start: np.ndarray, stop: np.ndarray) -> np.ndarray:
    """max - min of z[start[i]:stop[i]] for every i (sparse table, O(n log n))."""
    n = len(z)
    mx, mn = [z], [z]
    k = 1
    while 2**k <= n:
        h = 2 ** (k - 1)
        mx.append(np.maximum(mx[-1][:-h], mx[-1][h:]))
        mn.append(np.minimum(mn[-1][:-h], mn[-1][h:]))
        k += 1
    length = np.maximum(stop - start, 1)
    lev = np.floor(np.log2(length)).astype(int)
    out = np.empty(len(start))
    for L in np.unique(lev):
        sel = lev == L
        i, j = start[sel], stop[sel] - 2**L
        out[sel] = np.maximum(mx[L][i], mx[L][j]) - np.minimum(mn[L][i], mn[L][j])
    return out


def running_median(t: np.ndarray, r: np.ndarray, width: float, i0: int, i1: int,
                   per_window: int = 33, max_points: int = MAX_SMOOTH_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Running median of r over a centred time window of ``width`` [s], restricted to samples i0..i1.

    r is read on a uniform time grid (the sample at or after each grid time) with ``per_window``
    points per window (fewer when the range would need more than ``max_points``); the median of
    each window is taken over the grid points inside it (NaNs ignored; windows are cut at the ends
    of the range). Returns (sample index of each grid point, median).
    """
    t0, t1 = float(t[i0]), float(t[i1])
    span = t1 - t0
    if not span > 0 or not width > 0:
        return np.array([i0]), np.array([r[i0]], dtype=float)
    h = max(width / (per_window - 1), span / (max_points - 1))
    grid = t0 + h * np.arange(int(math.floor(span / h)) + 1)
    j = np.clip(np.searchsorted(t, grid, side="left"), i0, i1)
    half = max(int(round(0.5 * width / h)), 1)
    win = np.lib.stride_tricks.sliding_window_view(np.pad(r[j], half, constant_values=np.nan), 2 * half + 1)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows give NaN
        med = np.nanmedian(win, axis=1)
    return j, med


# --- study-level fits across runs (docs/model.md §5.2) ------------------------------------------------------
def fit_depth_log_speed(v, D) -> dict:
    """Fit D = a + b ln(v / (1 m/s)) across runs (docs/model.md §5.2); D in any unit (R).

    Returns slope b, intercept a, their errors and r^2; None values with a reason
    for fewer than 3 runs.
    """
    v = np.asarray(v, dtype=float)
    D = np.asarray(D, dtype=float)
    ok = np.isfinite(v) & np.isfinite(D) & (v > 0)
    if ok.sum() < 3:
        return {"slope": None, "intercept": None, "slope_err": None, "intercept_err": None, "r2": None,
                "n": int(ok.sum()), "reason": "fewer than 3 runs with a depth"}
    out = ols(np.log(v[ok]), D[ok])
    out["n"] = int(ok.sum())
    return out


def fit_depth_inverse_phi(phi, D) -> dict:
    """Test D proportional to 1/phi across runs (docs/model.md §5.2).

    Fits D = c/phi (least squares through the origin in 1/phi) and the free
    power law D = A phi^(-p) (OLS in logs). Returns c, c_err, r2 of the 1/phi
    law, p and p_err.
    """
    phi = np.asarray(phi, dtype=float)
    D = np.asarray(D, dtype=float)
    ok = np.isfinite(phi) & np.isfinite(D) & (phi > 0) & (D > 0)
    n = int(ok.sum())
    if n < 3:
        return {"c": None, "c_err": None, "r2": None, "p": None, "p_err": None, "n": n,
                "reason": "fewer than 3 runs with a positive depth"}
    x, y = 1.0 / phi[ok], D[ok]
    c = float(np.sum(x * y) / np.sum(x * x))
    res = y - c * x
    s2 = float(np.sum(res**2)) / (n - 1)
    sst = float(np.sum((y - y.mean()) ** 2))
    pl = ols(np.log(phi[ok]), np.log(D[ok]))
    r2 = 1.0 - float(np.sum(res**2)) / sst if sst > 0 else None
    return {"c": c, "c_err": math.sqrt(s2 / np.sum(x * x)), "r2": r2, "p": -pl["slope"], "p_err": pl["slope_err"],
            "n": n}
