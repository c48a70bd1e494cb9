r"""Stopping of the projectile: the Poncelet-type drag law, the stop and the depth (docs/model.md §5.1, §5.2, §2.5).

Drag law (Ringl, Bringa & Urbassek, PRE 86, 061313 (2012), Sec. III A)
----------------------------------------------------------------------
The projectile of mass m_p is assumed to feel F = -f |v|^alpha. Integrated
from the speed v_s at time t_s,

    t - t_s = (m_p / f) (1/(alpha-1)) (v^(1-alpha) - v_s^(1-alpha))          (1)

(for alpha = 1: v = v_s exp(-(f/m_p)(t - t_s))). For alpha = 2 (inertial,
"ballistic" drag) 1/v - 1/v_0 grows linearly in t with slope f/m_p.

The fit inverts (1) to v(t) and fits ln v (relative errors, every decade of
speed weighs the same) with ``scipy.optimize.curve_fit`` over the *ballistic
window*; the free parameters are alpha, f and v_s (t_s is the first sample of
the window). The units of f depend on alpha: kg m^(1-alpha) s^(alpha-2)
(kg/m for alpha = 2). With u = 1 - alpha the law is evaluated as
v = v_s exp(log1p(-u (f/m_p)(t - t_s) v_s^(-u)) / u) and (1) as
t - t_s = (m_p/f) v_s^u (-expm1(u ln(v/v_s)))/u, both exact and free of
cancellation for alpha near 1 (u = 0 exactly: the exponential) and regular
at alpha = 2.

Errors. In a porous target v(t) is a staircase (the projectile hits discrete
grains), so the residuals of the fit are strongly correlated in time and the
covariance of ``curve_fit`` (scaled by the reduced chi^2) would be far too
optimistic. It is multiplied by the integrated autocorrelation time of the
residuals, tau_int = 1 + 2 sum_k rho_k (in samples, sum up to the first
rho_k <= 0; ``poncelet_residual_corr_samples``), i.e. the errors count
independent stretches of data, not samples. For white noise tau_int ~ 1. The
error of f is propagated from the covariance.

Ballistic window (documented rule, the same for every run)
----------------------------------------------------------
* start (``window_start="surface"``, default): the first sample where the
  projectile *centre* is ``start_depth_R`` (default 0) R below the original
  surface z_surface -- the projectile's whole cross-section is then inside the
  target, so the drag is fully developed (before, while the cap enters, the
  engaged area and so f grow, and the first grain contact is a single large
  kick). ``"contact"``: the first sample where the leading point reaches the
  surface (centre at z_surface + R_p), i.e. it includes the entry phase.
  ``"peak_deceleration"``: the sample of largest deceleration (-dv/dt smoothed
  over 5 samples) before the stop. v_s is the speed at the start.
* the law must hold where the speed is highest (the drag is then inertial;
  adhesion and the target's strength matter at low speed), so the window is
  *grown* from the start: the first window runs until v first falls below
  ``initial_speed_fraction`` (0.35) v_s (about one unit of ln v: enough
  curvature to see alpha even in jumpy data). The law is fitted and
  extrapolated, and the window is extended to the next speed level, at most a
  factor ``grow_factor`` (0.7) below the speed at its current end, or only up
  to the point where the data depart from the extrapolation (below) if that
  comes first; refit, repeat until it no longer grows. Two extrapolations are
  tried and the one the data follow further wins: the drag law with free alpha
  and its alpha = 2 case, the straight line of 1/v against t (the linearity
  test below). The rigid line extrapolates robustly from a short window with a
  few big collision steps (a three-parameter fit may not), the free law follows
  a curved 1/v(t) where alpha != 2. The window is not a fit of the whole range
  down to the speed fraction: a free-alpha law fitted across the change of
  regime bends to absorb the slow phase (alpha < 1, a law that stops in finite
  time) and the departure would never be seen.
* it never extends past the last sample before v < ``end_speed_fraction``
  (0.1) v_s (one decade of speed), the stop, or the end of the data.
  ``window_end_rule``: ``departure``, ``speed_fraction``, ``stop``,
  ``end_of_data`` or ``explicit``; ``window_growth_steps`` counts the
  extensions. A window in which the speed falls by less than 10 % gives no
  fit (None, with the reason).
* departure from the law (also the *onset of adhesion-enhanced stopping*):
  the smoothed residual r~(t) = running median of ln(v / v_fit) over a centred
  window of ``smooth_grains`` (2) grain-diameter crossing times, T_g = 2R/v_s,
  leaves the band |r~| <= ln(1 + ``departure_tol``) (10 %) and stays outside it
  on the same side for ``persist_grains`` (4) T_g -- or until the end of the
  search range if that comes first and is at least one smoothing window
  away. Both are times, scaled by the time the projectile needs to cross one
  grain at its entry speed (the interval between grain collisions), so no
  number of samples enters and nothing is tuned per run. A single collision
  (a kick and the plateau after it) moves the smoothed residual by about half
  its step (a few %) for about one collision interval, so it does not count;
  late in a decade of speed the intervals are longer than T_g, and there the
  band does the work.
* the onset of adhesion is the first departure of the data from the *final*
  fit (extrapolated past the window), searched from the window start up to
  the stop; ``adhesion_onset_side`` is ``"below"`` (the data stop faster than
  the law: extra resistance, the usual effect of adhesion) or ``"above"``
  (slower decay, creep).

The linearity test fits 1/v - 1/v0 = a + b t by ordinary least squares on the
same window: slope b = f/m_p for alpha = 2, r^2, and the effective
m_p/f = 1/b [m] (a length), used for the ballistic prediction. Its errors get
the same correction for correlated residuals.

Stop (docs/model.md §2.5, §4)
--------------------
* energy criterion ``"E_th"`` (the paper's): the first time the kinetic energy falls below
  E_th (default 1e-16 J; v_th = sqrt(2 E_th/m_p)), interpolated linearly
  between the two samples around the crossing;
* plateau criterion: the first sample t after the projectile touched the
  surface (centre below z_surface + R_p) such that over the preceding window
  [t - ``plateau_window``, t] (default 2 µs) the centre height stayed within a
  range smaller than ``plateau_depth_R`` R (default 0.2 R; a mean speed below
  0.2 R / 2 µs = 0.076 m/s, about 1.7 v_th). The defaults and the convention
  of recording the *end* of the window are those of the run
  (:class:`granmech.config.ImpactConfig`, :mod:`granmech.impact`); the run
  compares only the two ends of the window, this analysis the whole range
  inside it, so it is usually later; its start condition is looser (the tip has
  touched, not the centre below the surface), so for a projectile that stops very
  shallow it can be earlier. The plateau catches the
  creeping projectile whose energy hovers around E_th.

The stop is whichever comes first (``stop_criterion`` says which); the depth is
reported at both. Penetration depth D = (z_surface - z_centre)/R (centre) and
D_tip = (z_surface - (z_centre - R_p))/R (leading point), from the original
surface (the top face of the build volume, docs/model.md §3). Figures use the centre.

Ballistic prediction (docs/model.md §5.2): D_ball = (m_p/f) ln(v0/v_th) with m_p/f from
the linear (alpha = 2) fit; the ratio D/D_ball (< 1 when adhesion helps to stop).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.optimize import curve_fit

from ..material import ParameterError
from ._base import Analysis, fraction, positive, result
from .drag import (ALPHA_BOUNDS, MAX_FIT_SAMPLES, WINDOW_STARTS, autocorr_time, log_model, ols,
                   poncelet_speed, range_extent, running_median)
from .figures import COLORS, US, new_figure, note


class Stopping(Analysis):
    """Drag-law fit, ballistic window, stop and penetration depth of one impact.

    Parameters (SI)
    ---------------
    m_p : projectile mass [kg]
    R : grain radius [m] (lengths are reported in R)
    R_p : projectile radius [m]
    z_surface : height of the original target surface [m]
    E_th : stopping threshold of the kinetic energy [J] (default 1e-16)
    v0 : impact speed [m/s] (default: |v| of the first sample)
    plateau_depth_R, plateau_window : plateau criterion, depth change [R] over window [s]
    window_start : "surface" (default, centre at the surface), "contact" (leading point at the
        surface) or "peak_deceleration"
    start_depth_R : centre depth [R] below the surface where the "surface" window starts
    end_speed_fraction : the window never extends past v < this fraction of the start speed (0.1)
    initial_speed_fraction : the first window runs until v < this fraction of the start speed (0.35)
    grow_factor : each growth step extends the window by at most this factor in speed (0.7)
    departure_tol : the data depart from the law where the smoothed |ln(v/v_fit)| > ln(1 + tol) (0.10)
    smooth_grains, persist_grains : smoothing window and persistence of a departure, in grain
        crossing times 2R/v_s (2 and 4)
    min_points : fewest samples in the window for a fit (default 8)
    window : explicit (t_start, t_end) [s]; overrides the rule (default None)

    ``compute(t, z, v=None, vz=None, ke=None)`` with time t [s], centre height
    z [m], speed |v| [m/s] (default |vz|), kinetic energy [J] (default
    m_p v^2/2). See the module docstring for every definition.
    """

    def __init__(self, m_p: float, R: float, R_p: float, z_surface: float, E_th: float = 1e-16,
                 v0: float | None = None, *, plateau_depth_R: float = 0.2, plateau_window: float = 2e-6,
                 window_start: str = "surface", start_depth_R: float = 0.0, end_speed_fraction: float = 0.1,
                 initial_speed_fraction: float = 0.35, grow_factor: float = 0.7, departure_tol: float = 0.10,
                 smooth_grains: float = 2.0, persist_grains: float = 4.0, min_points: int = 8,
                 window: tuple | None = None) -> None:
        super().__init__()
        self.m_p = positive("m_p", m_p, "kg")
        self.R = positive("R", R, "m")
        self.R_p = positive("R_p", R_p, "m")
        self.z_surface = float(z_surface)
        self.E_th = positive("E_th", E_th, "J")
        self.v0 = None if v0 is None else positive("v0", v0, "m/s")
        self.plateau_depth_R = positive("plateau_depth_R", plateau_depth_R, "R")
        self.plateau_window = positive("plateau_window", plateau_window, "s")
        if window_start not in WINDOW_STARTS:
            raise ParameterError(f"window_start must be one of {WINDOW_STARTS}, got {window_start!r}")
        self.window_start = window_start
        self.start_depth_R = float(start_depth_R)
        self.end_speed_fraction = fraction("end_speed_fraction", end_speed_fraction)
        self.initial_speed_fraction = fraction("initial_speed_fraction", initial_speed_fraction)
        self.grow_factor = fraction("grow_factor", grow_factor)
        self.departure_tol = positive("departure_tol", departure_tol, "dimensionless")
        self.smooth_grains = positive("smooth_grains", smooth_grains, "grain crossing times")
        self.persist_grains = positive("persist_grains", persist_grains, "grain crossing times")
        self.min_points = max(int(min_points), 4)
        if window is not None and not (len(window) == 2 and window[1] > window[0]):
            raise ParameterError(f"window must be (t_start, t_end) in s with t_end > t_start, got {window!r}")
        self.window = window

    # read-only results ------------------------------------------------------------------------
    stopped = result("stopped", "True when the energy or the plateau criterion was met.")
    t_stop = result("t_stop", "Time of the stop [s] (the earlier criterion).")
    stop_criterion = result("stop_criterion", "'E_th' or 'plateau': which criterion ended the stopping phase.")
    penetration_depth_R = result("penetration_depth_R", "Centre depth below the original surface at the stop [R].")
    penetration_depth_tip_R = result("penetration_depth_tip_R", "Leading-point depth at the stop [R].")
    alpha = result("poncelet_alpha", "Fitted exponent alpha of F = -f|v|^alpha.")
    alpha_err = result("poncelet_alpha_err", "Standard error of alpha.")
    f = result("poncelet_f", "Fitted f [kg m^(1-alpha) s^(alpha-2)].")
    m_over_f = result("m_over_f", "Effective m_p/f [m] from the alpha = 2 linear fit.")

    # ------------------------------------------------------------------------------------------
    def compute(self, t, z, v=None, vz=None, ke=None) -> "Stopping":
        self._start()
        t = np.asarray(t, dtype=float).ravel()
        z = np.asarray(z, dtype=float).ravel()
        n = len(t)
        if len(z) != n:
            raise ParameterError(f"t and z must have the same length, got {n} and {len(z)}")
        if v is None:
            if vz is None:
                raise ParameterError("give the speed v or the vertical velocity vz (m/s)")
            v = np.abs(np.asarray(vz, dtype=float).ravel())
        v = np.abs(np.asarray(v, dtype=float).ravel())
        if len(v) != n:
            raise ParameterError(f"v must have the length of t ({n}), got {len(v)}")
        ke = 0.5 * self.m_p * v**2 if ke is None else np.asarray(ke, dtype=float).ravel()
        if n and np.any(np.diff(t) <= 0):
            raise ParameterError("t must increase strictly")
        self._set("t", t, scalar=False)
        self._set("z", z, scalar=False)
        self._set("v", v, scalar=False)
        self._set("depth_R", (self.z_surface - z) / self.R, scalar=False)
        self._set("projectile_samples", n)
        v0 = self.v0 if self.v0 is not None else (float(v[0]) if n else None)
        self._set("v0", v0, "no samples")
        v_th = math.sqrt(2.0 * self.E_th / self.m_p)
        self._set("v_th", v_th)
        if n < 2:
            self._stop_none("fewer than 2 samples in the projectile series")
            self._fit_none("fewer than 2 samples in the projectile series")
            return self
        i_stop = self._stop(t, z, ke)
        self._fit(t, z, v, v0, i_stop)
        self._ballistic(v0, v_th)
        return self

    # -- stop -------------------------------------------------------------------------------------
    _STOP_KEYS = ("t_stop", "stop_criterion", "penetration_depth_R", "penetration_depth_tip_R",
                  "t_stop_eth", "depth_eth_R", "t_stop_plateau", "depth_plateau_R")

    def _stop_none(self, reason: str) -> None:
        self._set("stopped", False)
        self._unset(self._STOP_KEYS, reason)
        self._unset(("depth_final_R", "depth_max_R"), reason)

    def _depth_at(self, t, z, when):
        zc = float(np.interp(when, t, z))
        return (self.z_surface - zc) / self.R

    def _stop(self, t, z, ke) -> int:
        n = len(t)
        depth = (self.z_surface - z) / self.R
        self._set("depth_final_R", float(depth[-1]))
        self._set("depth_max_R", float(depth.max()))
        # energy criterion: first crossing below E_th, linear interpolation
        below = np.flatnonzero(ke < self.E_th)
        t_e = None
        if len(below):
            i = int(below[0])
            if i == 0:
                t_e = float(t[0])
            else:
                e1, e2 = ke[i - 1], ke[i]
                w = (e1 - self.E_th) / (e1 - e2) if e1 != e2 else 1.0
                t_e = float(t[i - 1] + w * (t[i] - t[i - 1]))
        # plateau criterion: a window [t - W, t] after the first touch (centre below
        # z_surface + R_p) within which the centre height stays in a range < threshold
        t_p = None
        touched = np.flatnonzero(z <= self.z_surface + self.R_p)
        if len(touched):
            i0 = int(touched[0])
            end = np.flatnonzero(t >= t[i0] + self.plateau_window)
            if len(end):
                start = np.searchsorted(t, t[end] - self.plateau_window * (1 + 1e-9), side="left")
                ext = range_extent(z, start, end + 1)
                quiet = np.flatnonzero(ext < self.plateau_depth_R * self.R)
                if len(quiet):
                    t_p = float(t[end[quiet[0]]])
        reason_e = (f"kinetic energy never fell below E_th = {self.E_th:g} J "
                    f"(minimum {float(ke.min()):.3g} J)")
        reason_p = (f"centre height never stayed within {self.plateau_depth_R:g} R over "
                    f"{self.plateau_window:g} s after touching the surface")
        self._set("t_stop_eth", t_e, reason_e)
        self._set("depth_eth_R", None if t_e is None else self._depth_at(t, z, t_e), reason_e)
        self._set("depth_tip_eth_R", None if t_e is None else self._depth_at(t, z, t_e) + self.R_p / self.R, reason_e)
        self._set("t_stop_plateau", t_p, reason_p)
        self._set("depth_plateau_R", None if t_p is None else self._depth_at(t, z, t_p), reason_p)
        self._set("depth_tip_plateau_R", None if t_p is None else self._depth_at(t, z, t_p) + self.R_p / self.R,
                  reason_p)
        if t_e is None and t_p is None:
            self._set("stopped", False)
            self._unset(("t_stop", "stop_criterion", "penetration_depth_R", "penetration_depth_tip_R"),
                        f"never stopped: {reason_e}; {reason_p}")
            return n - 1
        if t_p is None or (t_e is not None and t_e <= t_p):
            ts, crit = t_e, "E_th"
        else:
            ts, crit = t_p, "plateau"
        d = self._depth_at(t, z, ts)
        self._set("stopped", True)
        self._set("t_stop", ts)
        self._set("stop_criterion", crit)
        self._set("penetration_depth_R", d)
        self._set("penetration_depth_tip_R", d + self.R_p / self.R)
        return int(np.searchsorted(t, ts, side="right") - 1)

    # -- drag law -------------------------------------------------------------------------------
    _FIT_KEYS = ("window_t_start", "window_t_end", "window_v_start", "window_v_end", "window_n",
                 "window_end_rule", "window_growth_steps", "window_depth_start_R", "window_depth_end_R",
                 "poncelet_alpha", "poncelet_alpha_err", "poncelet_f", "poncelet_f_err",
                 "poncelet_rms_log_residual", "poncelet_residual_corr_samples", "grain_crossing_time",
                 "linear_slope", "linear_slope_err", "linear_r2", "linear_intercept",
                 "m_over_f", "m_over_f_err", "m_over_f_R", "adhesion_onset_t", "adhesion_onset_v",
                 "adhesion_onset_depth_R", "adhesion_onset_side")

    def _fit_none(self, reason: str) -> None:
        self._unset(self._FIT_KEYS, reason)
        for k in ("fit_params", "linear_fit", "residual_smooth"):
            self._set(k, None, reason, scalar=False)

    def _window_start(self, t, z, v, i_lim) -> int | None:
        if self.window is not None:
            i = int(np.searchsorted(t, self.window[0], side="left"))
            return i if i < len(t) else None
        if self.window_start in ("surface", "contact"):
            level = (self.z_surface + self.R_p if self.window_start == "contact"
                     else self.z_surface - self.start_depth_R * self.R)
            idx = np.flatnonzero(z <= level)
            return int(idx[0]) if len(idx) else None
        dv = -np.gradient(v, t)
        k = 5
        dv = np.convolve(dv, np.ones(k) / k, mode="same")
        hi = max(i_lim, 1)
        return int(np.argmax(dv[:hi]))

    def _fit_window(self, t, v, i_s, i_e):
        """curve_fit of ln v on samples i_s..i_e (inclusive); returns dict or raises ValueError/RuntimeError."""
        idx = np.arange(i_s, i_e + 1)
        idx = idx[v[idx] > 0]
        if len(idx) < self.min_points:
            raise ValueError(f"{len(idx)} samples with v > 0 in the window (need {self.min_points})")
        n_all = len(idx)
        if n_all > MAX_FIT_SAMPLES:
            idx = idx[:: int(math.ceil(n_all / MAX_FIT_SAMPLES))]
        tt, vv = t[idx], v[idx]
        t_s = float(t[i_s])
        v_u = float(v[i_s]) if v[i_s] > 0 else float(vv[0])
        tau = float(tt[-1] - t_s) or 1.0
        s = (tt - t_s) / tau
        y = np.log(vv / v_u)
        lin = ols(s, np.exp(-y))
        k0 = lin["slope"] if lin["slope"] > 0 else 1.0
        best = None
        for a0 in (2.0, 1.0, 3.0):  # a few starts; keep the best (the problem is small)
            try:
                popt, pcov = curve_fit(log_model, s, y, p0=[0.0, a0, math.log(k0)],
                                       bounds=([-2.0, ALPHA_BOUNDS[0], -30.0], [2.0, ALPHA_BOUNDS[1], 30.0]),
                                       maxfev=20000)
            except (RuntimeError, ValueError):
                continue
            sse = float(np.sum((y - log_model(s, *popt)) ** 2))
            if best is None or sse < best[0]:
                best = (sse, popt, pcov)
        if best is None:
            raise RuntimeError("curve_fit did not converge")
        _, popt, pcov = best
        lw, alpha, lnk = (float(x) for x in popt)
        for bound in ALPHA_BOUNDS:
            if abs(alpha - bound) < 1e-3:
                raise ValueError(f"the free exponent alpha ran into its bound {bound:g}: the window "
                                 f"holds no drag law F = -f |v|^alpha")
        res = y - log_model(s, *popt)
        tau_int = autocorr_time(res)
        pcov = pcov * tau_int
        k = math.exp(lnk)
        f_over_m = k / (v_u ** (alpha - 1.0) * tau)
        g = np.array([0.0, -math.log(v_u), 1.0])  # d ln(f) / d(lw, alpha, lnk)
        var_lnf = float(g @ pcov @ g)
        # samples per independent stretch, in the original sampling
        corr = tau_int * (n_all / len(idx))
        return {"t_s": t_s, "v_s": v_u * math.exp(lw), "alpha": alpha,
                "alpha_err": math.sqrt(pcov[1, 1]) if np.isfinite(pcov[1, 1]) else math.nan,
                "f_over_m": f_over_m, "lnf_err": math.sqrt(var_lnf) if var_lnf >= 0 else math.nan,
                "rms": float(np.sqrt(np.mean(res**2))), "n": int(n_all), "corr_samples": corr,
                "pcov": pcov}

    def _fit_line(self, t, v, i_s, i_e):
        """1/v = a + b (t - t_s) by OLS on samples i_s..i_e, as an alpha = 2 law (None if b <= 0 or a <= 0)."""
        idx = np.arange(i_s, i_e + 1)
        idx = idx[v[idx] > 0]
        if len(idx) < 3:
            return None
        lin = ols(t[idx] - t[i_s], 1.0 / v[idx])
        a, b = lin["intercept"], lin["slope"]
        if not (a > 0 and b > 0):
            return None
        return {"t_s": float(t[i_s]), "v_s": 1.0 / a, "alpha": 2.0, "f_over_m": b}

    def _log_residual(self, t, v, fit, i0, i1) -> np.ndarray:
        """ln(v / v_fit) on samples i0..i1 in a full-length array (NaN elsewhere and where v = 0)."""
        r = np.full(len(t), np.nan)
        sl = slice(i0, i1 + 1)
        vf = poncelet_speed(t[sl], fit["t_s"], fit["v_s"], fit["alpha"], fit["f_over_m"])
        with np.errstate(divide="ignore", invalid="ignore"):
            rr = np.log(v[sl]) - np.log(vf)
        rr[~(v[sl] > 0)] = np.nan
        r[sl] = rr
        return r

    def _departure(self, t, v, fit, i0, i1, t_g):
        """First persistent departure of the data from the law in samples i0..i1 (see module doc).

        Returns (sample index, side +1 above / -1 below, (indices, smoothed residual)) or
        (None, 0, (indices, smoothed residual)).
        """
        if i1 <= i0:
            return None, 0, (np.array([], dtype=int), np.array([]))
        width = self.smooth_grains * t_g
        persist = self.persist_grains * t_g
        r = self._log_residual(t, v, fit, i0, i1)
        idx, rs = running_median(t, r, width, i0, i1)
        band = math.log1p(self.departure_tol)
        side = np.where(rs > band, 1, np.where(rs < -band, -1, 0))
        tt = t[idx]
        n = len(idx)
        k = 0
        while k < n:
            if side[k] == 0:
                k += 1
                continue
            j = k
            while j + 1 < n and side[j + 1] == side[k]:
                j += 1
            span = tt[j] - tt[k]
            if span >= persist or (j == n - 1 and span >= width):
                return int(idx[k]), int(side[k]), (idx, rs)
            k = j + 1
        return None, 0, (idx, rs)

    def _first_below(self, v, i0, i1, level) -> int | None:
        """Last sample before v first falls below ``level`` in i0..i1 (None if it never does)."""
        slow = np.flatnonzero(v[i0:i1 + 1] < level)
        return None if not len(slow) else max(i0 + int(slow[0]) - 1, i0)

    def _fit(self, t, z, v, v0, i_stop) -> None:
        n = len(t)
        i_lim = min(i_stop, n - 1)
        i_s = self._window_start(t, z, v, i_lim)
        if i_s is None:
            where = ("the leading point never reached the surface" if self.window_start == "contact"
                     else f"{self.start_depth_R:g} R below the original surface")
            self._fit_none(f"the projectile centre never reached the window start ({where})")
            return
        if i_s >= i_lim:
            self._fit_none("the window start lies at or after the stop / end of the data")
            return
        v_s = float(v[i_s])
        if not v_s > 0:
            self._fit_none("the projectile is at rest at the window start")
            return
        t_g = 2.0 * self.R / v_s  # grain crossing time at the entry speed
        self._set("grain_crossing_time", t_g)
        # the bound of the window: speed fraction, stop or end of data
        if self.window is not None:
            i_max, max_rule = int(np.searchsorted(t, self.window[1], side="right") - 1), "explicit"
        else:
            i_max, max_rule = i_lim, ("stop" if i_lim < n - 1 else "end_of_data")
            i_f = self._first_below(v, i_s, i_lim, self.end_speed_fraction * v_s)
            if i_f is not None and i_f < i_max:
                i_max, max_rule = i_f, "speed_fraction"
        steps = 0
        try:
            if self.window is not None:
                i_e, rule = i_max, max_rule
                fit = self._fit_window(t, v, i_s, i_e)
            else:
                i_e = self._first_below(v, i_s, i_max, self.initial_speed_fraction * v_s)
                i_e = i_max if i_e is None else i_e
                i_e = max(i_e, min(i_s + self.min_points - 1, i_max))
                rule = max_rule
                fit = None
                while i_e < i_max:
                    lvl = self._first_below(v, i_e + 1, i_max, self.grow_factor * v[i_e])
                    nxt = i_max if lvl is None else max(lvl, i_e + 1)
                    try:
                        fit = self._fit_window(t, v, i_s, i_e)
                    except (ValueError, RuntimeError):
                        fit = None
                    # how far the data follow the extrapolated law: free alpha or alpha = 2 (the line)
                    reach = -1
                    for g in (fit, self._fit_line(t, v, i_s, i_e)):
                        if g is not None:
                            i_dep = self._departure(t, v, g, i_e, i_lim, t_g)[0]
                            reach = max(reach, nxt if i_dep is None else min(nxt, i_dep - 1))
                    if reach <= i_e:
                        rule = "departure"
                        break
                    i_e, fit = reach, None
                    steps += 1
                if fit is None:
                    fit = self._fit_window(t, v, i_s, i_e)
        except (ValueError, RuntimeError) as exc:
            self._fit_none(f"drag-law fit failed on window [{t[i_s]:.4g}, {t[i_e]:.4g}] s: {exc}")
            return
        if not v[i_e] < 0.9 * v_s:
            self._fit_none(f"the speed falls by less than 10 % in the window [{t[i_s]:.4g}, {t[i_e]:.4g}] s "
                           f"({v_s:.3g} -> {v[i_e]:.3g} m/s): no drag law can be measured")
            return
        self._set("window_t_start", float(t[i_s]))
        self._set("window_t_end", float(t[i_e]))
        self._set("window_v_start", float(v[i_s]))
        self._set("window_v_end", float(v[i_e]))
        self._set("window_depth_start_R", float((self.z_surface - z[i_s]) / self.R))
        self._set("window_depth_end_R", float((self.z_surface - z[i_e]) / self.R))
        self._set("window_n", fit["n"])
        self._set("window_end_rule", rule)
        self._set("window_growth_steps", steps)
        self._set("poncelet_alpha", fit["alpha"])
        self._set("poncelet_alpha_err", fit["alpha_err"], "covariance of the fit is not finite")
        f = self.m_p * fit["f_over_m"]
        self._set("poncelet_f", f)
        self._set("poncelet_f_err", f * fit["lnf_err"], "covariance of the fit is not finite")
        self._set("poncelet_rms_log_residual", fit["rms"])
        self._set("poncelet_residual_corr_samples", fit["corr_samples"])
        self._set("fit_params", fit, scalar=False)
        # linearity test of 1/v - 1/v0 against t (alpha = 2)
        sl = slice(i_s, i_e + 1)
        ok = v[sl] > 0
        tl, yl = t[sl][ok], 1.0 / v[sl][ok] - 1.0 / v0
        lin = ols(tl, yl)
        # the same correction for correlated residuals as for the drag-law fit
        tau_lin = autocorr_time(yl - (lin["intercept"] + lin["slope"] * tl))
        lin["slope_err"] *= math.sqrt(tau_lin)
        lin["intercept_err"] *= math.sqrt(tau_lin)
        lin["corr_samples"] = tau_lin
        self._set("linear_fit", lin, scalar=False)
        self._set("linear_slope", lin["slope"])
        self._set("linear_slope_err", lin["slope_err"], "fewer than 3 points")
        self._set("linear_r2", lin["r2"], "no spread in 1/v")
        self._set("linear_intercept", lin["intercept"])
        if lin["slope"] > 0:
            mof = 1.0 / lin["slope"]
            self._set("m_over_f", mof)
            self._set("m_over_f_err", lin["slope_err"] / lin["slope"] ** 2, "fewer than 3 points")
            self._set("m_over_f_R", mof / self.R)
        else:
            self._unset(("m_over_f", "m_over_f_err", "m_over_f_R"),
                        "1/v does not grow with t in the window (slope <= 0)")
        # onset of adhesion-enhanced stopping: first persistent departure from the final fit
        i_dep, side, (ridx, rs) = self._departure(t, v, fit, i_s, i_lim, t_g)
        self._set("residual_smooth", {"t": t[ridx], "r": rs, "band": math.log1p(self.departure_tol)},
                  scalar=False)
        if i_dep is None:
            reason = (f"the smoothed data never leave the fitted law by more than {self.departure_tol:.0%} "
                      f"for {self.persist_grains:g} grain crossing times before the stop")
            self._unset(("adhesion_onset_t", "adhesion_onset_v", "adhesion_onset_depth_R",
                         "adhesion_onset_side"), reason)
        else:
            self._set("adhesion_onset_t", float(t[i_dep]))
            self._set("adhesion_onset_v", float(v[i_dep]))
            self._set("adhesion_onset_depth_R", float((self.z_surface - z[i_dep]) / self.R))
            self._set("adhesion_onset_side", "above" if side > 0 else "below")

    def _ballistic(self, v0, v_th) -> None:
        mof = self._values.get("m_over_f")
        if mof is None:
            reason = "no effective m_p/f: " + self._reasons.get("m_over_f", "")
            self._unset(("ballistic_depth_R", "depth_ratio_real_over_ballistic"), reason)
            return
        if v0 is None or v0 <= v_th:
            self._unset(("ballistic_depth_R", "depth_ratio_real_over_ballistic"), "v0 <= v_th")
            return
        db = mof * math.log(v0 / v_th) / self.R
        self._set("ballistic_depth_R", db)
        d = self._values.get("penetration_depth_R")
        self._set("depth_ratio_real_over_ballistic", None if d is None else d / db,
                  "no penetration depth: " + self._reasons.get("penetration_depth_R", ""))

    # -- figure ------------------------------------------------------------------------------------
    def figure(self):
        """v(t), (1/v - 1/v0)(t) and the smoothed residual, with the fits, the window, the onset
        and the stop. Returns the Figure."""
        self._get_check()
        fig, (a1, a2, a3) = new_figure(1, 3, width=15, height=4.2)
        t, v = self._get("t"), self._get("v")
        v0 = self._get("v0")
        if len(t) < 2:
            for a in (a1, a2, a3):
                note(a, "no data")
            return fig
        ok = v > 0
        inv = np.full(len(t), np.nan)
        inv[ok] = 1.0 / v[ok] - 1.0 / v0
        a1.plot(t * US, v, ".", color="0.55", ms=1.2, label="data", zorder=1)
        a2.plot(t * US, inv, ".", color="0.55", ms=1.2, label="data", zorder=1)
        fit = self._get("fit_params")
        ts = self._get("t_stop")
        t_end = ts if ts is not None else float(t[-1])
        if fit is None:
            for a in (a1, a2, a3):
                note(a, "no drag-law fit:\n" + self.reasons.get("poncelet_alpha", "")[:80])
        else:
            t0, t1 = self._get("window_t_start"), self._get("window_t_end")
            tf = np.linspace(t0, t_end, 600)
            vf = poncelet_speed(tf, fit["t_s"], fit["v_s"], fit["alpha"], fit["f_over_m"])
            inwin = tf <= t1
            err = self._get("poncelet_alpha_err")
            lab = rf"fit $\alpha$ = {fit['alpha']:.2f}" + (rf" $\pm$ {err:.2f}" if err is not None else "")
            for a, y in ((a1, vf), (a2, np.where(vf > 0, 1.0 / np.where(vf > 0, vf, 1.0) - 1.0 / v0, np.nan))):
                a.plot(tf[inwin] * US, y[inwin], "-", color=COLORS["fit"], lw=1.8, label=lab, zorder=4)
                a.plot(tf[~inwin] * US, y[~inwin], "--", color=COLORS["fit"], lw=1.0, label="law extrapolated",
                       zorder=4)
                a.axvspan(t0 * US, t1 * US, color=COLORS["window"], alpha=0.18,
                          label=f"ballistic window ({self._get('window_end_rule')})")
            lin = self._get("linear_fit")
            tl = np.linspace(t0, t_end, 200)
            yl = lin["intercept"] + lin["slope"] * tl
            inl = tl <= t1
            a2.plot(tl[inl] * US, yl[inl], "-", color=COLORS["fit2"], lw=1.3, zorder=3,
                    label=rf"linear ($\alpha$=2), $r^2$={lin['r2']:.3f}")
            a2.plot(tl[~inl] * US, yl[~inl], ":", color=COLORS["fit2"], lw=1.0, zorder=3)
            # the 1/v panel: the window and the onset region, not the diverging tail
            onset = self._get("adhesion_onset_t")
            x_hi = min(t_end, max(t0 + 2.5 * (t1 - t0), (onset or t1) + 0.5 * (t1 - t0)))
            a2.set_xlim(min(0.0, t0 * US), x_hi * US)
            sel = (t <= x_hi) & np.isfinite(inv)
            if sel.any():
                lo_, hi_ = float(np.nanmin(inv[sel])), float(np.nanmax(inv[sel]))
                pad = 0.05 * (hi_ - lo_ or 1.0)
                a2.set_ylim(min(0.0, lo_) - pad, hi_ + pad)
            rsm = self._get("residual_smooth")
            a3.plot(rsm["t"] * US, rsm["r"], "-", color=COLORS["data"], lw=1.0,
                    label=r"running median of ln(v/v$_{fit}$)")
            band = rsm["band"]
            a3.axhspan(-band, band, color=COLORS["fit"], alpha=0.10,
                       label=rf"$\pm$ln(1+{self.departure_tol:g})")
            a3.axhline(0.0, color=COLORS["fit"], lw=0.8)
            a3.axvspan(t0 * US, t1 * US, color=COLORS["window"], alpha=0.18)
            fin = np.isfinite(rsm["r"])
            if fin.any():
                m = float(np.nanmax(np.abs(rsm["r"][fin])))
                a3.set_ylim(-min(max(m, 2 * band), 3.0) * 1.1, min(max(m, 2 * band), 3.0) * 1.1)
            if onset is not None:
                for a in (a1, a2, a3):
                    a.axvline(onset * US, color=COLORS["onset"], ls=":", lw=1.4,
                              label=f"adhesion onset (data {self._get('adhesion_onset_side')})")
        if ts is not None:
            for a in (a1, a2, a3):
                a.axvline(ts * US, color=COLORS["stop"], ls="--", label=f"stop ({self._get('stop_criterion')})")
        a1.axhline(self._get("v_th"), color="0.5", lw=0.7, ls="-.", label=r"$v_{th}$")
        a1.set_yscale("log")
        a1.set_xlabel("t [µs]")
        a1.set_ylabel("projectile speed v [m/s]")
        a2.set_xlabel("t [µs]")
        a2.set_ylabel(r"$1/v - 1/v_0$ [s/m]")
        a3.set_xlabel("t [µs]")
        a3.set_ylabel(r"smoothed ln(v / v$_{fit}$)")
        for a in (a1, a2, a3):
            if a.get_legend_handles_labels()[0]:
                a.legend(loc="best", fontsize=6.5, framealpha=0.75)
        return fig
