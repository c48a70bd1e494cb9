r"""Ejecta: selection, yield, distributions, fits and clusters (docs/model.md §5.5).

Selection: a body is ejected when it is a grain (type 1), its centre lies
above the original surface (z > z_surface) and it moves upward (v_z > 0)
(Ringl, Bringa & Urbassek, PRE 86, 061313 (2012), Sec. VI). The yield Y is
their number.

Per ejected grain: kinetic energy E = m v^2 / 2 [J] (translational; m from the
frame or rho (4/3) pi r^3), speed |v| [m/s] and |v|/v0, ejection angle to the
surface normal theta = arccos(v_z/|v|) in [0, 90 deg), and depth of origin
(z_surface - z_initial)/R of the same grain (matched by id) in the first frame.

Raw samples are kept in an :class:`EjectaSample`; samples of several runs are
pooled with :meth:`EjectaSample.pooled` and analysed with
:class:`EjectaDistributions` -- which is what :class:`Ejecta` does for one run.

Distributions (all work for 0, 1 or a few grains: empty or one-bin histograms,
fits None with a reason below ``min_fit_samples``)
----------------------------------------------------------------------------
* energy: histogram in logarithmic bins, ``bins_per_decade`` (default 5)
  aligned to the decades (10^(k/5) J) so runs share bin edges; density =
  counts / (n dE) [1/J].
* Thompson law f(E) = c E/(E+U)^3 (Thompson, Phil. Mag. 18, 377 (1968)):
  - maximum likelihood with the normalised pdf p(E) = 2U E/(E+U)^3 (CDF
    (E/(E+U))^2): the root of n/U = 3 sum 1/(E_i+U) (unique); error from the
    observed Fisher information. Robust for small samples; the value reported
    as ``ejecta_thompson_U`` (n >= ``min_fit_samples``, default 5);
  - least squares of ln(density) over the non-empty log bins, weights
    sqrt(counts), c and U free (``ejecta_thompson_U_lsq``; n >= ``min_lsq_samples``,
    default 20, and >= 3 non-empty bins).
* Maxwellian in energy f(E) ∝ sqrt(E) exp(-E/kT) (normalised: Gamma(3/2, kT)):
  maximum likelihood kT = (2/3) mean(E), error kT sqrt(2/(3n)); T = kT/k_B [K]
  (``ejecta_maxwell_T``); and least squares on the log bins (``_lsq``).
* speed: linear bins of |v|/v0 (of |v| if v0 is unknown), ceil(sqrt(n)) bins
  (1..30) from 0 to the maximum; ``ejecta_max_speed_over_v0``.
* depth of origin: bins of ``depth_bin_R`` (default 1 R); max and mean.
* angle: bins of ``angle_bin_deg`` (default 10 deg) on [0, 90); the plotted
  distribution is N(theta)/(2 pi sin theta), evaluated per bin as
  dN/dOmega = N_k / (n 2 pi (cos theta_k - cos theta_k+1)) [1/sr] (the exact
  solid angle of the bin). ``ejecta_angle_peak_deg``: centre of the bin where
  dN/dOmega is largest; ``ejecta_angle_mode_deg``: where N(theta) per degree
  is largest; also the median angle.
* clusters: grains in contact (centre distance < r_i + r_j + ``contact_tol``,
  periodic in x, y) among the ejecta, connected components
  (``scipy.sparse.csgraph.connected_components``); fraction of ejected grains
  in clusters of size >= 2, size histogram, largest cluster.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.constants import k as K_B
from scipy.optimize import brentq, curve_fit
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from ..material import SILICA, ParameterError
from ._base import Analysis, positive, result
from ._geometry import Frame, contact_pairs, match_ids
from .figures import COLORS, new_figure, note

# --- distributions --------------------------------------------------------------------------------


def thompson_pdf(E, U: float) -> np.ndarray:
    """Normalised Thompson energy distribution p(E) = 2U E/(E+U)^3 [1/J], E, U in J."""
    E = np.asarray(E, dtype=float)
    return 2.0 * U * E / (E + U) ** 3


def thompson_cdf(E, U: float) -> np.ndarray:
    """Cumulative Thompson distribution (E/(E+U))^2."""
    E = np.asarray(E, dtype=float)
    return (E / (E + U)) ** 2


def sample_thompson(n: int, U: float, rng: np.random.Generator) -> np.ndarray:
    """n energies [J] from p(E) = 2U E/(E+U)^3 by inverse-CDF sampling: E = U s/(1-s), s = sqrt(q)."""
    s = np.sqrt(rng.random(n))
    return U * s / (1.0 - s)


def maxwell_energy_pdf(E, kT: float) -> np.ndarray:
    """Normalised Maxwellian in energy 2 sqrt(E/pi) (kT)^(-3/2) exp(-E/kT) [1/J]."""
    E = np.asarray(E, dtype=float)
    return 2.0 * np.sqrt(E / math.pi) * kT**-1.5 * np.exp(-E / kT)


def sample_maxwell_energy(n: int, kT: float, rng: np.random.Generator) -> np.ndarray:
    """n energies [J] from the Maxwellian in energy (a Gamma(3/2, kT) distribution)."""
    return rng.gamma(1.5, kT, n)


def log_histogram(values, bins_per_decade: int = 5):
    """Histogram in log bins aligned to the decades: (edges, counts, density [1/unit]).

    Works for any sample size: no values -> empty arrays; one value (or all
    equal) -> the one aligned bin that holds it. Non-positive values are dropped.
    """
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v) & (v > 0)]
    if len(v) == 0:
        return np.zeros(0), np.zeros(0, dtype=np.int64), np.zeros(0)
    b = float(bins_per_decade)
    lo = math.floor(math.log10(v.min()) * b)
    hi = math.floor(math.log10(v.max()) * b) + 1
    edges = 10.0 ** (np.arange(lo, hi + 1) / b)
    counts, _ = np.histogram(v, bins=edges)
    counts[-1] += int(np.sum(v > edges[-1]))  # floating-point rounding at the outer edges
    counts[0] += int(np.sum(v < edges[0]))
    density = counts / (len(v) * np.diff(edges))
    return edges, counts.astype(np.int64), density


def _none_fit(keys, reason):
    out = {k: None for k in keys}
    out["reason"] = reason
    return out


def fit_thompson_mle(E, min_samples: int = 5) -> dict:
    """Maximum-likelihood U [J] of p(E) = 2U E/(E+U)^3; dict U, U_err, n (and reason if None)."""
    E = np.asarray(E, dtype=float)
    E = E[np.isfinite(E) & (E > 0)]
    n = len(E)
    if n < max(min_samples, 1):
        return {**_none_fit(("U", "U_err"), f"{n} energies, need >= {min_samples} for the Thompson MLE"), "n": n}
    scale = float(np.median(E))
    e = E / scale

    def g(lu):
        u = math.exp(lu)
        return n - 3.0 * float(np.sum(u / (e + u)))

    lo, hi = math.log(e.min()) - 15.0, math.log(e.max()) + 15.0
    u = math.exp(brentq(g, lo, hi, xtol=1e-12))
    info = n / u**2 - 3.0 * float(np.sum(1.0 / (e + u) ** 2))
    err = 1.0 / math.sqrt(info) if info > 0 else u * math.sqrt(2.0 / n)
    return {"U": u * scale, "U_err": err * scale, "n": n}


def fit_maxwell_mle(E, min_samples: int = 5) -> dict:
    """Maximum-likelihood kT = (2/3) mean(E) [J] of the Maxwellian in energy; also T [K]."""
    E = np.asarray(E, dtype=float)
    E = E[np.isfinite(E) & (E >= 0)]
    n = len(E)
    if n < max(min_samples, 1):
        return {**_none_fit(("kT", "kT_err", "T", "T_err"), f"{n} energies, need >= {min_samples} for the Maxwell MLE"),
                "n": n}
    kT = 2.0 / 3.0 * float(E.mean())
    err = kT * math.sqrt(2.0 / (3.0 * n))
    return {"kT": kT, "kT_err": err, "T": kT / K_B, "T_err": err / K_B, "n": n}


def _lsq_log_bins(E, bins_per_decade, min_samples, model, p0):
    E = np.asarray(E, dtype=float)
    E = E[np.isfinite(E) & (E > 0)]
    n = len(E)
    if n < min_samples:
        return None, f"{n} energies, need >= {min_samples} for a histogram fit"
    edges, counts, dens = log_histogram(E, bins_per_decade)
    ok = counts > 0
    if ok.sum() < 3:
        return None, f"{int(ok.sum())} non-empty bins, need >= 3 for a histogram fit"
    centres = np.sqrt(edges[1:] * edges[:-1])[ok]
    scale = float(np.median(E))
    try:
        popt, pcov = curve_fit(model, centres / scale, np.log(dens[ok] * scale), p0=p0(E / scale),
                               sigma=1.0 / np.sqrt(counts[ok]), maxfev=20000)
    except (RuntimeError, ValueError) as exc:
        return None, f"histogram fit failed: {exc}"
    return (popt, pcov, scale), None


def _thompson_log(e, lnc, lnu):
    return lnc + np.log(e) - 3.0 * np.log(e + np.exp(lnu))


def _maxwell_log(e, lna, lnkt):
    return lna + 0.5 * np.log(e) - e / np.exp(lnkt)


def fit_thompson_lsq(E, bins_per_decade: int = 5, min_samples: int = 20) -> dict:
    """Least squares of f(E) = c E/(E+U)^3 on the log-binned density; U [J], c [J]."""
    def p0(e):
        u = float(np.median(e)) / 2.414  # median of the Thompson pdf is (1+sqrt 2) U
        return [math.log(2 * u), math.log(u)]

    fit, why = _lsq_log_bins(E, bins_per_decade, min_samples, _thompson_log, p0)
    if fit is None:
        return _none_fit(("U", "U_err", "c", "c_err"), why)
    (lnc, lnu), pcov, s = fit
    c, u = math.exp(lnc), math.exp(lnu)
    # density*scale = c' e/(e+u')^3 with e = E/s: c = c' s, U = u' s
    return {"U": u * s, "U_err": u * s * math.sqrt(pcov[1, 1]), "c": c * s, "c_err": c * s * math.sqrt(pcov[0, 0])}


def fit_thompson_lsq_linear(E, min_samples: int = 20) -> dict:
    """Least squares of f(E) = c E/(E+U)^3 on the density in ceil(sqrt(n)) linear bins from 0
    to the 90th percentile of the energies (weights sqrt(counts), empty bins included; linear
    bins up to the largest energy of a law with an E^-2 tail would put nearly every energy
    into the first); U [J]."""
    E = np.asarray(E, dtype=float)
    E = E[np.isfinite(E) & (E > 0)]
    n = len(E)
    if n < min_samples:
        return _none_fit(("U", "U_err"), f"{n} energies, need >= {min_samples} for a histogram fit")
    scale = float(np.median(E))
    counts, edges = np.histogram(E / scale, bins=int(math.ceil(math.sqrt(n))),
                                 range=(0.0, float(np.quantile(E, 0.9)) / scale))
    centres, width = 0.5 * (edges[1:] + edges[:-1]), edges[1] - edges[0]
    dens = counts / (n * width)

    def model(e, c, u):
        return c * e / (e + u) ** 3

    u0 = 1.0 / 2.414
    try:
        popt, pcov = curve_fit(model, centres, dens, p0=[2.0 * u0, u0], sigma=1.0 / np.sqrt(np.maximum(counts, 1)),
                               bounds=([0.0, 1e-6], [np.inf, np.inf]), maxfev=20000)
    except (RuntimeError, ValueError) as exc:
        return _none_fit(("U", "U_err"), f"histogram fit failed: {exc}")
    if not 1e-3 < popt[1] < 1e3:
        return _none_fit(("U", "U_err"), f"the fit ran to U = {popt[1]:.2g} x the median energy: the linear "
                                         f"bins ({len(counts)} for {n} energies) hold no Thompson law")
    return {"U": float(popt[1] * scale), "U_err": float(math.sqrt(pcov[1, 1]) * scale)}


def thompson_ks(E, U: float | None) -> dict:
    """Kolmogorov-Smirnov distance D and p-value of the energies against the Thompson law of
    this U [J].  With U fitted to the same energies the p-value is optimistic (larger than for
    a U given in advance)."""
    from scipy.stats import kstest

    E = np.asarray(E, dtype=float)
    E = E[np.isfinite(E) & (E > 0)]
    if U is None or len(E) < 5:
        return {"D": None, "p": None, "reason": "no Thompson fit" if U is None else f"{len(E)} energies, need >= 5"}
    res = kstest(E, lambda e: thompson_cdf(e, U))
    return {"D": float(res.statistic), "p": float(res.pvalue)}


def fit_maxwell_lsq(E, bins_per_decade: int = 5, min_samples: int = 20) -> dict:
    """Least squares of f(E) = A sqrt(E) exp(-E/kT) on the log-binned density; kT [J], T [K]."""
    def p0(e):
        kt = 2.0 / 3.0 * float(np.mean(e))
        return [math.log(2.0 / math.sqrt(math.pi) * kt**-1.5), math.log(kt)]

    fit, why = _lsq_log_bins(E, bins_per_decade, min_samples, _maxwell_log, p0)
    if fit is None:
        return _none_fit(("kT", "kT_err", "T", "T_err"), why)
    (_, lnkt), pcov, s = fit
    kt = math.exp(lnkt) * s
    err = kt * math.sqrt(pcov[1, 1])
    return {"kT": kt, "kT_err": err, "T": kt / K_B, "T_err": err / K_B}


def fit_yield_linear(v, Y) -> dict:
    """Fit Y = alpha v through the origin across runs (docs/model.md §5.5): alpha [s/m], error, r^2."""
    v = np.asarray(v, dtype=float)
    Y = np.asarray(Y, dtype=float)
    ok = np.isfinite(v) & np.isfinite(Y)
    v, Y = v[ok], Y[ok]
    n = len(v)
    if n < 2 or not np.any(v != 0):
        return {"alpha": None, "alpha_err": None, "r2": None, "n": n, "reason": "fewer than 2 runs"}
    a = float(np.sum(v * Y) / np.sum(v * v))
    res = Y - a * v
    s2 = float(np.sum(res**2)) / (n - 1)
    sst = float(np.sum((Y - Y.mean()) ** 2))
    return {"alpha": a, "alpha_err": math.sqrt(s2 / np.sum(v * v)),
            "r2": 1.0 - float(np.sum(res**2)) / sst if sst > 0 else None, "n": n}


# --- selection and clusters -------------------------------------------------------------------------


def select_ejecta(frame, z_surface: float) -> np.ndarray:
    """Mask of ejected bodies: grains with centre z > z_surface and v_z > 0."""
    frame = Frame.coerce(frame)
    if frame.v is None:
        raise ParameterError("ejecta selection needs the velocities 'v' (N, 3) in m/s")
    return frame.grain_mask & (frame.x[:, 2] > z_surface) & (frame.v[:, 2] > 0)


def contact_clusters(x, radius, lx: float, ly: float, tol: float = 0.0):
    """Connected components of bodies in contact (d < r_i + r_j + tol, periodic x, y).

    Returns (labels (N,), sizes (n_clusters,)) with sizes[label] the size of each cluster.
    """
    x = np.asarray(x, dtype=float).reshape(-1, 3)
    n = len(x)
    if n == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    pairs = contact_pairs(x, np.asarray(radius, dtype=float), lx, ly, tol)
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    nc, labels = connected_components(g, directed=False)
    return labels.astype(np.int64), np.bincount(labels, minlength=nc).astype(np.int64)


# --- raw samples ------------------------------------------------------------------------------------


@dataclass(frozen=True)
class EjectaSample:
    """Raw per-grain samples of the ejecta of one or several runs (SI units).

    energies [J], speeds [m/s], speeds_over_v0 (NaN where v0 unknown), angles
    [rad] to the surface normal, depths_R (depth of origin in R, NaN where not
    matched), cluster_sizes (one entry per cluster, monomers included), yields
    (ejected grains per run).
    """

    energies: np.ndarray = field(default_factory=lambda: np.zeros(0))
    speeds: np.ndarray = field(default_factory=lambda: np.zeros(0))
    speeds_over_v0: np.ndarray = field(default_factory=lambda: np.zeros(0))
    angles: np.ndarray = field(default_factory=lambda: np.zeros(0))
    depths_R: np.ndarray = field(default_factory=lambda: np.zeros(0))
    cluster_sizes: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    yields: tuple = ()

    @property
    def n(self) -> int:
        return len(self.energies)

    @property
    def n_runs(self) -> int:
        return len(self.yields)

    @classmethod
    def pooled(cls, samples) -> "EjectaSample":
        """One sample holding the grains (and clusters) of all the given samples."""
        samples = list(samples)
        if not samples:
            return cls()

        def cat(name, dtype=float):
            return np.concatenate([np.asarray(getattr(s, name), dtype=dtype) for s in samples])

        return cls(energies=cat("energies"), speeds=cat("speeds"), speeds_over_v0=cat("speeds_over_v0"),
                   angles=cat("angles"), depths_R=cat("depths_R"),
                   cluster_sizes=cat("cluster_sizes", np.int64),
                   yields=tuple(y for s in samples for y in s.yields))

    def to_dict(self) -> dict:
        """Plain lists (for JSON or HDF5 storage)."""
        return {k: np.asarray(getattr(self, k)).tolist() for k in
                ("energies", "speeds", "speeds_over_v0", "angles", "depths_R", "cluster_sizes", "yields")}

    @classmethod
    def from_dict(cls, d: dict) -> "EjectaSample":
        return cls(**{k: (tuple(int(y) for y in d[k]) if k == "yields" else
                          np.asarray(d[k], dtype=np.int64 if k == "cluster_sizes" else float))
                      for k in ("energies", "speeds", "speeds_over_v0", "angles", "depths_R",
                                "cluster_sizes", "yields")})


# --- analyses ------------------------------------------------------------------------------------------

class EjectaDistributions(Analysis):
    """Histograms and fits of an :class:`EjectaSample` (one run or pooled runs).

    Parameters: bins_per_decade (energy, default 5), angle_bin_deg (default 10),
    depth_bin_R (default 1), min_fit_samples (MLE fits and peaks, default 5),
    min_lsq_samples (histogram fits, default 20).
    ``compute(sample)``; results use the keys of the summary (``ejecta_...``).
    """

    def __init__(self, bins_per_decade: int = 5, angle_bin_deg: float = 10.0, depth_bin_R: float = 1.0,
                 min_fit_samples: int = 5, min_lsq_samples: int = 20) -> None:
        super().__init__()
        self.bins_per_decade = int(bins_per_decade)
        if self.bins_per_decade < 1:
            raise ParameterError("bins_per_decade must be >= 1")
        self.angle_bin_deg = positive("angle_bin_deg", angle_bin_deg, "deg")
        if not 90.0 / self.angle_bin_deg >= 1:
            raise ParameterError("angle_bin_deg must be <= 90 deg")
        self.depth_bin_R = positive("depth_bin_R", depth_bin_R, "R")
        self.min_fit_samples = max(1, int(min_fit_samples))
        self.min_lsq_samples = max(3, int(min_lsq_samples))

    sample = result("sample", "The EjectaSample analysed.")
    thompson_U = result("ejecta_thompson_U", "Thompson U [J] (maximum likelihood).")
    maxwell_T = result("ejecta_maxwell_T", "Maxwell temperature [K] (maximum likelihood).")

    def compute(self, sample: EjectaSample) -> "EjectaDistributions":
        self._start()
        s = sample
        n = s.n
        self._set("sample", s, scalar=False)
        self._set("ejecta_n", n)
        few = f"{n} ejected grains, need >= {self.min_fit_samples}"
        none_reason = "no ejected grains" if n == 0 else None
        E = np.asarray(s.energies, dtype=float)
        # energy
        edges, counts, dens = log_histogram(E, self.bins_per_decade)
        self._set("energy_hist", {"edges": edges, "counts": counts, "density": dens}, scalar=False)
        th = fit_thompson_mle(E, self.min_fit_samples)
        self._set("ejecta_thompson_U", th["U"], th.get("reason"))
        self._set("ejecta_thompson_U_err", th["U_err"], th.get("reason"))
        tl = fit_thompson_lsq(E, self.bins_per_decade, self.min_lsq_samples)
        self._set("ejecta_thompson_U_lsq", tl["U"], tl.get("reason"))
        self._set("ejecta_thompson_U_lsq_err", tl["U_err"], tl.get("reason"))
        self._set("ejecta_thompson_c_lsq", tl["c"], tl.get("reason"))
        mx = fit_maxwell_mle(E, self.min_fit_samples)
        self._set("ejecta_maxwell_kT", mx["kT"], mx.get("reason"))
        self._set("ejecta_maxwell_T", mx["T"], mx.get("reason"))
        self._set("ejecta_maxwell_T_err", mx["T_err"], mx.get("reason"))
        ml = fit_maxwell_lsq(E, self.bins_per_decade, self.min_lsq_samples)
        self._set("ejecta_maxwell_T_lsq", ml["T"], ml.get("reason"))
        self._set("ejecta_maxwell_T_lsq_err", ml["T_err"], ml.get("reason"))
        self._fits = {"thompson": th, "thompson_lsq": tl, "maxwell": mx, "maxwell_lsq": ml}
        if n == 0:
            for k in list(self._reasons):
                self._reasons[k] = "no ejected grains"
        self._set("ejecta_energy_mean", float(E.mean()) if n else None, none_reason)
        self._set("ejecta_energy_median", float(np.median(E)) if n else None, none_reason)
        self._set("ejecta_energy_total", float(E.sum()))
        # speed
        sp = np.asarray(s.speeds, dtype=float)
        so = np.asarray(s.speeds_over_v0, dtype=float)
        rel = bool(n) and bool(np.all(np.isfinite(so)))
        vals = so if rel else sp
        nb = int(np.clip(math.ceil(math.sqrt(max(n, 1))), 1, 30))
        top = float(vals.max()) * (1 + 1e-9) if n and vals.max() > 0 else 1.0
        c, e = np.histogram(vals, bins=nb, range=(0.0, top))
        self._set("speed_hist", {"edges": e, "counts": c, "relative": rel}, scalar=False)
        self._set("ejecta_max_speed", float(sp.max()) if n else None, none_reason)
        no_v0 = none_reason or "v0 unknown for some runs"
        self._set("ejecta_max_speed_over_v0", float(so.max()) if rel else None, no_v0)
        self._set("ejecta_mean_speed_over_v0", float(so.mean()) if rel else None, no_v0)
        # depth of origin
        d = np.asarray(s.depths_R, dtype=float)
        dm = d[np.isfinite(d)]
        if len(dm):
            lo = math.floor(min(0.0, dm.min()) / self.depth_bin_R)
            hi = math.floor(dm.max() / self.depth_bin_R) + 1
            de = np.arange(lo, hi + 1) * self.depth_bin_R
            dc, _ = np.histogram(dm, bins=de)
        else:
            de, dc = np.zeros(0), np.zeros(0, dtype=np.int64)
        self._set("depth_hist", {"edges": de, "counts": dc}, scalar=False)
        no_depth = none_reason or "no depth of origin (initial frame missing or ids not matched)"
        self._set("ejecta_max_depth_R", float(dm.max()) if len(dm) else None, no_depth)
        self._set("ejecta_mean_depth_R", float(dm.mean()) if len(dm) else None, no_depth)
        # angles
        th_deg = np.degrees(np.asarray(s.angles, dtype=float))
        nbin = int(round(90.0 / self.angle_bin_deg))
        ae = np.linspace(0.0, 90.0, nbin + 1)
        ac, _ = np.histogram(np.clip(th_deg, 0.0, 90.0 - 1e-12), bins=ae)
        domega = 2.0 * math.pi * (np.cos(np.radians(ae[:-1])) - np.cos(np.radians(ae[1:])))
        per_sr = ac / (max(n, 1) * domega)
        self._set("angle_hist", {"edges_deg": ae, "counts": ac, "per_sr": per_sr}, scalar=False)
        centres = 0.5 * (ae[1:] + ae[:-1])
        if n >= self.min_fit_samples:
            self._set("ejecta_angle_peak_deg", float(centres[int(np.argmax(per_sr))]))
            self._set("ejecta_angle_mode_deg", float(centres[int(np.argmax(ac))]))
        else:
            self._unset(("ejecta_angle_peak_deg", "ejecta_angle_mode_deg"), none_reason or few)
        self._set("ejecta_angle_median_deg", float(np.median(th_deg)) if n else None, none_reason)
        # clusters
        cs = np.asarray(s.cluster_sizes, dtype=np.int64)
        hist = np.bincount(cs) if len(cs) else np.zeros(1, dtype=np.int64)
        self._set("cluster_size_hist", hist, scalar=False)
        ng = int(cs.sum())
        self._set("ejecta_cluster_fraction", float(cs[cs >= 2].sum()) / ng if ng else None,
                  none_reason or "no cluster data")
        self._set("ejecta_largest_cluster", int(cs.max()) if len(cs) else None, none_reason or "no cluster data")
        self._set("ejecta_n_clusters", int(np.sum(cs >= 2)))
        return self

    # -- figure -------------------------------------------------------------------------------------------
    def figure(self):
        """Energy (with fits), speed, depth of origin, angle and cluster-size distributions."""
        self._get_check()
        fig, axes = new_figure(2, 3, width=13, height=7.5)
        a_e, a_s, a_d, a_a, a_c, a_t = axes.ravel()
        n = self._get("ejecta_n")
        h = self._get("energy_hist")
        if n and len(h["edges"]):
            cen = np.sqrt(h["edges"][1:] * h["edges"][:-1])
            ok = h["counts"] > 0
            a_e.errorbar(cen[ok], h["density"][ok], yerr=h["density"][ok] / np.sqrt(h["counts"][ok]), fmt="o",
                         color=COLORS["data"], ms=3, label=f"ejecta (n={n})")
            ee = np.logspace(math.log10(h["edges"][0]), math.log10(h["edges"][-1]), 200)
            f = self._fits
            if f["thompson"]["U"] is not None:
                a_e.plot(ee, thompson_pdf(ee, f["thompson"]["U"]), color=COLORS["fit"],
                         label=f"Thompson MLE U={f['thompson']['U']:.3g} J")
            if f["thompson_lsq"]["U"] is not None:
                u, c = f["thompson_lsq"]["U"], f["thompson_lsq"]["c"]
                a_e.plot(ee, c * ee / (ee + u) ** 3, color=COLORS["fit"], ls="--", label=f"Thompson LSQ U={u:.3g} J")
            if f["maxwell"]["kT"] is not None:
                a_e.plot(ee, maxwell_energy_pdf(ee, f["maxwell"]["kT"]), color=COLORS["fit2"],
                         label=f"Maxwell T={f['maxwell']['T']:.3g} K")
            a_e.set_xscale("log")
            a_e.set_yscale("log")
            a_e.legend(loc="lower left")
        else:
            note(a_e, "no ejecta")
        a_e.set_xlabel("kinetic energy E [J]")
        a_e.set_ylabel("f(E) [1/J]")
        def hist_panel(ax, counts, edges, show, empty, xlabel, ylabel):
            if show:
                ax.stairs(counts, edges, color=COLORS["data"], fill=True, alpha=0.5)
            else:
                note(ax, empty)
            ax.set_xlabel(xlabel)
            ax.set_ylabel(ylabel)

        sh = self._get("speed_hist")
        hist_panel(a_s, sh["counts"], sh["edges"], n, "no ejecta",
                   "speed |v|/v0" if sh["relative"] else "speed |v| [m/s]", "number of grains")
        dh = self._get("depth_hist")
        hist_panel(a_d, dh["counts"], dh["edges"], len(dh["edges"]), "no depths of origin",
                   "depth of origin [R]", "number of grains")
        ah = self._get("angle_hist")
        hist_panel(a_a, ah["per_sr"], ah["edges_deg"], n, "no ejecta",
                   r"ejection angle $\vartheta$ to the normal [deg]",
                   r"$N(\vartheta)/(2\pi \sin\vartheta)$, normalised [1/sr]")
        ch = self._get("cluster_size_hist")
        if ch.sum():
            sizes = np.arange(len(ch))
            a_c.bar(sizes[1:], ch[1:], color=COLORS["data"], alpha=0.6)
            a_c.set_yscale("log")
        else:
            note(a_c, "no ejecta")
        a_c.set_xlabel("cluster size [grains]")
        a_c.set_ylabel("number of clusters")
        a_t.axis("off")
        lines = [f"{k[7:]}: {self._get(k)}" if not isinstance(self._get(k), float) else f"{k[7:]}: {self._get(k):.4g}"
                 for k in ("ejecta_n", "ejecta_thompson_U", "ejecta_maxwell_T", "ejecta_max_speed_over_v0",
                           "ejecta_max_depth_R", "ejecta_angle_peak_deg", "ejecta_cluster_fraction",
                           "ejecta_largest_cluster")]
        a_t.text(0.0, 1.0, "\n".join(lines), va="top", family="monospace", fontsize=8, transform=a_t.transAxes)
        return fig


class Ejecta(Analysis):
    """Ejecta of one run: selection, yield, raw sample, and its distributions (docs/model.md §5.5).

    Parameters (SI)
    ---------------
    z_surface : original surface height [m]
    R : grain radius [m] (depths in R)
    v0 : impact speed [m/s] (for |v|/v0; optional)
    density : grain density for masses not given in the frame [kg/m^3]
    contact_tol : added to r_i + r_j in the contact test of the clusters [m] (default 0)
    **distribution_options : passed to :class:`EjectaDistributions`

    ``compute(final, lx, ly, initial=None)``: frames as dicts of arrays or Frame.
    """

    def __init__(self, z_surface: float, R: float, v0: float | None = None, density: float = SILICA.density,
                 contact_tol: float = 0.0, **distribution_options) -> None:
        super().__init__()
        self.z_surface = float(z_surface)
        self.R = positive("R", R, "m")
        self.v0 = None if v0 is None else positive("v0", v0, "m/s")
        self.density = positive("density", density, "kg/m^3")
        self.contact_tol = positive("contact_tol", contact_tol, "m", allow_zero=True)
        self.distributions = EjectaDistributions(**distribution_options)

    ejecta_yield = result("ejecta_yield", "Number of ejected grains.")
    sample = result("sample", "The raw EjectaSample of this run.")
    mask = result("mask", "Mask of the ejected bodies in the final frame.")

    def compute(self, final, lx: float, ly: float, initial=None) -> "Ejecta":
        self._start()
        fr = Frame.coerce(final)
        self._set("ejecta_frame_time", fr.time, "the frame carries no time")
        sel = select_ejecta(fr, self.z_surface)
        idx = np.flatnonzero(sel)
        self._set("mask", sel, scalar=False)
        n = len(idx)
        self._set("ejecta_yield", n)
        v = fr.v[idx]
        speed = np.sqrt(np.einsum("ij,ij->i", v, v))
        m = fr.masses(self.density)[idx]
        energies = 0.5 * m * speed**2
        angles = np.arccos(np.clip(v[:, 2] / np.where(speed > 0, speed, 1.0), -1.0, 1.0)) if n else np.zeros(0)
        so = speed / self.v0 if self.v0 is not None else np.full(n, np.nan)
        depths = np.full(n, np.nan)
        if initial is not None and n:
            ini = Frame.coerce(initial)
            if ini.ids is not None and fr.ids is not None:
                src = match_ids(ini.ids, fr.ids[idx])
                ok = src >= 0
                depths[ok] = (self.z_surface - ini.x[src[ok], 2]) / self.R
        labels, sizes = contact_clusters(fr.x[idx], fr.radius[idx], lx, ly, self.contact_tol)
        self._set("ejecta_mass", float(m.sum()))
        sample = EjectaSample(energies=energies, speeds=speed, speeds_over_v0=so, angles=angles, depths_R=depths,
                              cluster_sizes=sizes, yields=(n,))
        self._set("sample", sample, scalar=False)
        self.distributions.compute(sample)
        for k, val in self.distributions.results().items():
            self._set(k, val, self.distributions.reasons.get(k))
        self._variants(fr, idx, m, v, energies, labels)
        return self

    def _variants(self, fr: Frame, idx, m, v, energies, labels) -> None:
        """The same energy statistics by other choices (docs/analysis.md §4b): clusters as
        bodies, rotational energy included, least squares on linear bins, a KS test."""
        ks = thompson_ks(energies, self._get("ejecta_thompson_U"))
        self._set("ejecta_thompson_ks_D", ks["D"], ks.get("reason"))
        self._set("ejecta_thompson_ks_p", ks["p"], ks.get("reason"))
        lin = fit_thompson_lsq_linear(energies)
        self._set("ejecta_thompson_U_lsq_linear", lin["U"], lin.get("reason"))
        self._set("ejecta_thompson_U_lsq_linear_err", lin["U_err"], lin.get("reason"))
        n = len(idx)
        self._set("ejecta_body_yield", int(labels.max()) + 1 if n else 0)
        if n:
            mass = np.bincount(labels, weights=m)
            p = np.stack([np.bincount(labels, weights=m * v[:, k]) for k in range(3)], axis=1)
            e_body = 0.5 * np.einsum("ij,ij->i", p, p) / mass
        else:
            e_body = np.zeros(0)
        th = fit_thompson_mle(e_body)
        self._set("ejecta_thompson_U_bodies", th["U"], th.get("reason"))
        self._set("ejecta_thompson_U_bodies_err", th["U_err"], th.get("reason"))
        if fr.omega is None:
            why = "the frame has no angular velocities"
            self._unset(("ejecta_thompson_U_total", "ejecta_thompson_U_total_err", "ejecta_rotational_share"), why)
            return
        w = fr.omega[idx]
        e_rot = 0.5 * 0.4 * m * fr.radius[idx] ** 2 * np.einsum("ij,ij->i", w, w)
        total = energies + e_rot
        th = fit_thompson_mle(total)
        self._set("ejecta_thompson_U_total", th["U"], th.get("reason"))
        self._set("ejecta_thompson_U_total_err", th["U_err"], th.get("reason"))
        self._set("ejecta_rotational_share", float(e_rot.sum() / total.sum()) if total.sum() > 0 else None,
                  "no ejecta energy")

    def figure(self):
        """The distributions figure of this run (see :meth:`EjectaDistributions.figure`), titled
        with the frame's time and the selection."""
        self._get_check()
        fig = self.distributions.figure()
        t = self._get("ejecta_frame_time")
        when = "" if t is None else f" at t = {t * 1e6:.3g} µs"
        fig.suptitle(f"ejecta{when}: grains above the original surface moving up, counted one by one, "
                     f"translational energy (docs/analysis.md §4, §4b)")
        return fig
