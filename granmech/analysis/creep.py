r"""The creep stage of the stop: where the projectile's deceleration collapses.

After the ballistic stage and the adhesion-enhanced stop, a projectile in a
porous target may go on sinking slowly for many microseconds (docs/analysis.md,
"The creep stage").  The stage is found in the projectile's downward speed
*relative to the target's centre of mass*, s(t), from its position series:

* frame.  A free target (no gravity, nothing held) takes up the momentum the
  projectile loses, so its centre of mass moves at V(t) = m_p (v_0 - v_p(t))/M
  (M the target's mass, at rest at first); integrated,
  z_com(t) - z_com(0) = (m_p/M) (v_0z t - (z_p(t) - z_p(0))).  The relative
  height z_rel = z_p - z_com is exact from the projectile's series alone.
  Without a target mass the lab frame is used (a held or gravitating target).
* speed.  s(t) = -(z_rel(t + w/2) - z_rel(t - w/2))/w, a centred difference
  over ``smooth`` = w (default 0.5 µs, many grain collisions at creep speeds).
* stages.  Between the start (the adhesion onset of
  :class:`~granmech.analysis.stopping.Stopping`) and the end (the stop, or
  the end of the data) ln s(t) is fitted by two straight lines joined at a
  break t_b (a hinge, least squares, t_b scanned over the range): the decay
  rates before and after the break are k_1 = -slope_1 and k_2 = -slope_2.
  The break is a creep onset when the decay slows at least ``min_ratio``
  (default 3) times there (k_2 < k_1 / min_ratio) and the speed does not
  grow faster than that afterwards (k_2 >= -k_1 / min_ratio); otherwise
  there is no creep stage and the results are None with the reason.

Results: ``creep_onset_t`` [s], ``creep_onset_v`` [m/s] (the fitted speed at
the break), ``creep_onset_depth_R`` [R], ``creep_depth_gain_R`` (the depth
gained from the break to the end) [R], ``creep_duration`` [s],
``creep_mean_speed`` [m/s] (gain over duration), ``creep_efold_before`` and
``creep_efold_after`` (1/k_1, 1/k_2) [s], ``creep_log_rms`` (rms of the fit
of ln s), ``creep_frame`` ("target centre of mass" or "lab").
"""

from __future__ import annotations

import math

import numpy as np

from ..material import ParameterError
from ._base import Analysis, positive, result
from .figures import COLORS, US, new_figure, note

#: candidate break times scanned between the ends of the fitted range
N_BREAKS = 400
#: the fitted range must hold at least this many speed samples on each side of the break
MIN_SIDE = 5

CREEP_KEYS = ("creep_onset_t", "creep_onset_v", "creep_onset_depth_R", "creep_depth_gain_R",
              "creep_duration", "creep_mean_speed", "creep_efold_before", "creep_efold_after")


def relative_height(t: np.ndarray, z: np.ndarray, v0z: float, m_p: float, target_mass: float | None) -> np.ndarray:
    """Projectile height relative to the target's centre of mass [m], up to a constant.

    ``v0z`` [m/s] the projectile's initial vertical velocity (negative: downward);
    ``target_mass`` [kg] None: the lab frame (z itself)."""
    z = np.asarray(z, dtype=float)
    if target_mass is None:
        return z.copy()
    t = np.asarray(t, dtype=float)
    z_com = (m_p / target_mass) * (v0z * (t - t[0]) - (z - z[0]))
    return z - z_com


def centred_speed(t: np.ndarray, h: np.ndarray, width: float) -> np.ndarray:
    """Downward speed -(h(t + w/2) - h(t - w/2))/w [m/s] at the samples t (linear
    interpolation of h; NaN where the window leaves the data)."""
    t = np.asarray(t, dtype=float)
    a, b = t - 0.5 * width, t + 0.5 * width
    s = -(np.interp(b, t, h) - np.interp(a, t, h)) / width
    s[(a < t[0]) | (b > t[-1])] = np.nan
    return s


def hinge_fit(t: np.ndarray, y: np.ndarray, breaks: np.ndarray) -> dict | None:
    """Least-squares y = c + s_1 (t - t_b) + (s_2 - s_1) max(0, t - t_b), the best t_b of ``breaks``.

    Returns the break, the intercept c = y(t_b), the two slopes and the rms residual;
    None when no candidate leaves MIN_SIDE samples on each side."""
    best = None
    for tb in breaks:
        right = t > tb
        nr = int(right.sum())
        if nr < MIN_SIDE or len(t) - nr < MIN_SIDE:
            continue
        X = np.column_stack([np.ones_like(t), t - tb, np.where(right, t - tb, 0.0)])
        coef, *_ = np.linalg.lstsq(X, y, rcond=None)
        sse = float(np.sum((X @ coef - y) ** 2))
        if best is None or sse < best[0]:
            best = (sse, float(tb), coef)
    if best is None:
        return None
    sse, tb, (c, s1, ds) = best
    return {"t_break": tb, "y_break": float(c), "slope_before": float(s1), "slope_after": float(s1 + ds),
            "rms": math.sqrt(sse / len(t))}


class Creep(Analysis):
    """The creep stage of the stop (module docstring).

    Parameters: ``m_p`` projectile mass [kg], ``R`` grain radius [m],
    ``z_surface`` original surface [m], ``target_mass`` [kg] (None: lab frame),
    ``smooth`` speed window [s], ``min_ratio`` the slow-down of the decay rate
    that makes a creep stage [-].
    """

    onset_t = result("creep_onset_t", "start of the creep stage [s]")
    onset_v = result("creep_onset_v", "fitted relative speed at the start [m/s]")
    depth_gain_R = result("creep_depth_gain_R", "depth gained in the creep stage [R]")

    def __init__(self, m_p: float, R: float, z_surface: float, target_mass: float | None = None,
                 smooth: float = 0.5e-6, min_ratio: float = 3.0) -> None:
        super().__init__()
        self.m_p = positive("m_p", m_p, "kg")
        self.R = positive("R", R, "m")
        try:
            self.z_surface = float(z_surface)
        except (TypeError, ValueError):
            raise ParameterError(f"z_surface must be a number in m, got {z_surface!r}") from None
        self.target_mass = None if target_mass is None else positive("target_mass", target_mass, "kg")
        self.smooth = positive("smooth", smooth, "s")
        self.min_ratio = positive("min_ratio", min_ratio, "dimensionless")
        if not self.min_ratio > 1.0:
            raise ParameterError(f"min_ratio must be > 1 (a slow-down of the decay rate), got {self.min_ratio:g}")

    def compute(self, t, z, v0z: float, t_start: float | None, t_end: float | None = None) -> "Creep":
        """Find the creep stage in the series ``t`` [s], ``z`` [m] (projectile centre)
        between ``t_start`` (the adhesion onset) and ``t_end`` (the stop; None: end of data).

        ``v0z`` [m/s] is the projectile's initial vertical velocity (< 0)."""
        self._start()
        t = np.asarray(t, dtype=float)
        z = np.asarray(z, dtype=float)
        if t.shape != z.shape or t.ndim != 1:
            raise ParameterError(f"t and z must be 1-d arrays of one length, got {t.shape} and {z.shape}")
        self._set("creep_frame", "target centre of mass" if self.target_mass is not None else "lab")
        self._set("fit", None, "no fit", scalar=False)
        self._set("range", None, "no range", scalar=False)
        if t_start is None:
            self._unset(CREEP_KEYS, "no adhesion onset: no range to search for a creep stage")
            return self
        t_end = float(t[-1]) if t_end is None else min(float(t_end), float(t[-1]))
        h = relative_height(t, z, float(v0z), self.m_p, self.target_mass)
        s = centred_speed(t, h, self.smooth)
        self._set("t", t, scalar=False)
        self._set("speed", s, scalar=False)
        self._set("range", (float(t_start), t_end), scalar=False)
        sel = (t >= t_start) & (t <= t_end) & np.isfinite(s)
        pos = sel & (s > 0)
        if sel.sum() < 4 * MIN_SIDE:
            self._unset(CREEP_KEYS, f"{int(sel.sum())} speed samples between the adhesion onset and the end "
                                    f"(smoothing {self.smooth:g} s): too few")
            return self
        if pos.sum() < 0.8 * sel.sum():
            self._unset(CREEP_KEYS, f"the relative speed is <= 0 (moving up) in {int(sel.sum() - pos.sum())} of "
                                    f"{int(sel.sum())} samples: no monotone stop to split")
            return self
        tt, yy = t[pos], np.log(s[pos])
        # breaks at least half a smoothing window inside the range: a break at its
        # very ends would fit the smoothing, not the motion
        lo, hi = tt[0] + 0.5 * self.smooth, tt[-1] - 0.5 * self.smooth
        fit = hinge_fit(tt, yy, np.linspace(lo, hi, N_BREAKS)) if hi > lo else None
        if fit is None:
            self._unset(CREEP_KEYS, "the range from the adhesion onset to the end is shorter than the smoothing")
            return self
        self._set("fit", fit, scalar=False)
        k1, k2 = -fit["slope_before"], -fit["slope_after"]
        if not (k1 > 0 and k2 < k1 / self.min_ratio and k2 >= -k1 / self.min_ratio):
            self._unset(CREEP_KEYS, f"no creep stage: the speed's decay rate goes from {k1:.3g} to {k2:.3g} 1/s "
                                    f"at the best break, not slower by {self.min_ratio:g}x")
            return self
        tb = fit["t_break"]
        hb, he = np.interp(tb, t, h), np.interp(t_end, t, h)
        depth = (self.z_surface - np.interp(tb, t, z)) / self.R
        self._set("creep_onset_t", tb)
        self._set("creep_onset_v", math.exp(fit["y_break"]))
        self._set("creep_onset_depth_R", depth)
        self._set("creep_depth_gain_R", (hb - he) / self.R)
        self._set("creep_duration", t_end - tb)
        self._set("creep_mean_speed", (hb - he) / (t_end - tb) if t_end > tb else None,
                  "the creep stage has no duration")
        self._set("creep_efold_before", 1.0 / k1)
        self._set("creep_efold_after", 1.0 / k2 if k2 > 0 else None,
                  "the relative speed does not decay after the break (constant or growing)")
        self._set("creep_log_rms", fit["rms"])
        return self

    def figure(self):
        """The relative speed s(t) (log scale) from the adhesion onset on, the
        two-line fit of ln s, the creep onset and the end of the range."""
        self._get_check()
        fig, ax = new_figure(1, 1, width=6.5, height=4.2)
        rng = self._get("range")
        if rng is None:
            note(ax, "no range: " + self.reasons.get("creep_onset_t", "")[:80])
            return fig
        t, s = self._get("t"), self._get("speed")
        t0, t1 = rng
        show = (t >= t0 - 1e-6) & np.isfinite(s) & (s > 0)
        ax.semilogy(t[show] * US, s[show], ".", color="0.55", ms=1.2, label=f"relative speed ({self._get('creep_frame')})")
        fit = self._get("fit")
        if fit is not None:
            tb = fit["t_break"]
            tf = np.linspace(t0, t1, 400)
            ln = fit["y_break"] + np.where(tf < tb, fit["slope_before"], fit["slope_after"]) * (tf - tb)
            ax.semilogy(tf * US, np.exp(ln), "-", color=COLORS["fit"], lw=1.6, label="two-line fit of ln s")
            on = self._get("creep_onset_t")
            if on is not None:
                ax.axvline(on * US, color=COLORS["onset"], ls="--", lw=1.0,
                           label=f"creep onset {on * US:.3g} µs, {self._get('creep_onset_v'):.3g} m/s")
            else:
                ax.set_title(self.reasons.get("creep_onset_t", "")[:90], fontsize=7.5)
        ax.axvline(t0 * US, color=COLORS["window"], ls=":", lw=1.0, label="adhesion onset")
        ax.axvline(t1 * US, color=COLORS["stop"], ls=":", lw=1.0, label="end (stop or data)")
        ax.set_xlabel("t [µs]")
        ax.set_ylabel(f"downward speed, {self.smooth * US:g} µs window [m/s]")
        ax.legend(loc="upper right")
        return fig
