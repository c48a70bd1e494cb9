r"""Energy budget of the impact: where the projectile's energy went (docs/model.md §5.7).

Input: the ledger time series as a dict of equal-length arrays [J, t in s]
(written by :mod:`granmech.impact`, columns of ``granmech.impact.LEDGER``):

=================  ===========================================================
``t``              time [s]
``ke_trans``       translational kinetic energy of all bodies, projectile included
``ke_rot``         rotational kinetic energy of all bodies, projectile included
``e_elastic``      elastic (Hertz) energy stored in the contacts
``e_adhesive``     adhesive (DMT surface) energy of the contacts, -f_adh delta per
                   contact (negative; it rises when contacts break)
``e_gravity``      optional, potential energy in the optional gravity field
``w_normal``       cumulative energy dissipated by the viscoelastic normal damping
``w_slide``        ... by sliding friction
``w_roll``         ... by rolling friction
``w_twist``        ... by twisting friction
``ke_projectile``  the projectile's kinetic energy (m_p v^2/2)
=================  ===========================================================

With ``ke_includes_projectile=True`` (the convention of the ledger) the target's
kinetic energy is ke_trans + ke_rot - ke_projectile (any rotation of the
projectile counts with the target; it is tiny).

At time t the budget, relative to E_p = ke_projectile(t0) at the first sample
(or the ``E0`` given), is

    projectile KE(t)/E_p,
    [X(t) - X(t0)]/E_p  for X in target KE, elastic, adhesive ("surface"),
                         gravity, and each dissipation channel,

and these shares add up to 1 + residual, with the relative residual

    residual(t) = [total(t) - total(t0)] / E_p,
    total = ke_trans + ke_rot + e_elastic + e_adhesive (+ e_gravity) + sum of w_*.

The balance closes when the residual is small (the integrator's round-off and
time-step error).
"""

from __future__ import annotations

import numpy as np

from ..material import ParameterError
from ._base import Analysis, positive, result
from .figures import US, new_figure

CHANNELS = ("w_normal", "w_slide", "w_roll", "w_twist")
REQUIRED = ("t", "ke_trans", "ke_rot", "e_elastic", "e_adhesive") + CHANNELS + ("ke_projectile",)
#: share name -> label
SHARES = {
    "projectile_ke": "projectile kinetic",
    "target_ke": "target kinetic",
    "elastic": "elastic (Hertz)",
    "adhesive": "surface (adhesion)",
    "gravity": "gravity",
    "normal": "dissipated: normal damping",
    "slide": "dissipated: sliding",
    "roll": "dissipated: rolling",
    "twist": "dissipated: twisting",
}


class EnergyBudget(Analysis):
    """The projectile's energy split over the target's energies and the dissipation channels.

    Parameters
    ----------
    E0 : the projectile's initial energy [J] (default: ke_projectile at the first sample)
    ke_includes_projectile : whether ke_trans/ke_rot include the projectile (default True)

    ``compute(ledger, t=None)``: the budget at time t [s] (default: the last
    sample; the nearest sample at or before t otherwise), plus the time series
    of every share and of the residual.
    Results: ``energy_<share>`` (fractions of E0), ``energy_balance_residual``
    (at t), ``energy_balance_residual_max`` (largest |residual| over the series),
    ``energy_projectile_initial`` [J], ``energy_time`` [s].
    """

    def __init__(self, E0: float | None = None, ke_includes_projectile: bool = True) -> None:
        super().__init__()
        self.E0 = None if E0 is None else positive("E0", E0, "J")
        self.ke_includes_projectile = bool(ke_includes_projectile)

    residual = result("energy_balance_residual", "(total(t) - total(0)) / E_projectile(0).")
    series = result("series", "dict of share time series (fractions of E0) and 't'.")

    def compute(self, ledger: dict, t: float | None = None) -> "EnergyBudget":
        self._start()
        missing = [k for k in REQUIRED if k not in ledger]
        if missing:
            raise ParameterError(f"the ledger lacks {', '.join(missing)} (needs {', '.join(REQUIRED)})")
        L = {k: np.asarray(ledger[k], dtype=float).ravel() for k in REQUIRED}
        n = len(L["t"])
        if any(len(a) != n for a in L.values()):
            raise ParameterError("every ledger column must have the same length")
        grav = np.asarray(ledger["e_gravity"], dtype=float).ravel() if "e_gravity" in ledger else np.zeros(n)
        names = list(SHARES)
        if n == 0:
            self._unset([f"energy_{k}" for k in names] + ["energy_balance_residual", "energy_balance_residual_max",
                                                         "energy_projectile_initial", "energy_time"],
                        "empty ledger")
            self._set("series", None, "empty ledger", scalar=False)
            return self
        E0 = self.E0 if self.E0 is not None else float(L["ke_projectile"][0])
        if not E0 > 0:
            self._unset([f"energy_{k}" for k in names] + ["energy_balance_residual", "energy_balance_residual_max"],
                        f"the projectile's initial energy is not positive ({E0:g} J)")
            self._set("energy_projectile_initial", None, "not positive")
            self._set("energy_time", float(L["t"][-1]))
            self._set("series", None, "no projectile energy", scalar=False)
            return self
        ke_all = L["ke_trans"] + L["ke_rot"]
        target_ke = ke_all - L["ke_projectile"] if self.ke_includes_projectile else ke_all
        total = (target_ke + L["ke_projectile"] + L["e_elastic"] + L["e_adhesive"] + grav
                 + sum(L[c] for c in CHANNELS))
        sh = {
            "projectile_ke": L["ke_projectile"],
            "target_ke": target_ke - target_ke[0],
            "elastic": L["e_elastic"] - L["e_elastic"][0],
            "adhesive": L["e_adhesive"] - L["e_adhesive"][0],
            "gravity": grav - grav[0],
        }
        for c in CHANNELS:
            sh[c[2:]] = L[c] - L[c][0]
        series = {k: v / E0 for k, v in sh.items()}
        series["residual"] = (total - total[0]) / E0
        series["t"] = L["t"]
        self._set("series", series, scalar=False)
        i = n - 1 if t is None else max(0, int(np.searchsorted(L["t"], t, side="right")) - 1)
        self._set("energy_time", float(L["t"][i]))
        self._set("energy_projectile_initial", E0)
        for k in names:
            self._set(f"energy_{k}", float(series[k][i]))
        self._set("energy_balance_residual", float(series["residual"][i]))
        self._set("energy_balance_residual_max", float(np.max(np.abs(series["residual"]))))
        return self

    def figure(self):
        """Stacked shares of the projectile's energy against time, and the residual."""
        self._get_check()
        fig, (a1, a2) = new_figure(2, 1, width=7.5, height=6.5, sharex=True,
                                   gridspec_kw={"height_ratios": [3, 1]})
        s = self._get("series")
        if s is None:
            a1.text(0.5, 0.5, self._reasons.get("series", "no data"), transform=a1.transAxes, ha="center")
            return fig
        t = s["t"] * US
        keys = [k for k in SHARES if np.any(s[k] != 0)]
        # positive parts stacked upwards from 0, negative parts downwards: the
        # signed sum of the two stacks is 1 + residual
        colors = {k: f"C{i}" for i, k in enumerate(keys)}
        pos = [np.clip(s[k], 0, None) for k in keys]
        a1.stackplot(t, *pos, labels=[SHARES[k] for k in keys], colors=[colors[k] for k in keys], alpha=0.85)
        neg = [k for k in keys if np.any(s[k] < 0)]
        if neg:
            a1.stackplot(t, *[np.clip(s[k], None, 0) for k in neg], colors=[colors[k] for k in neg],
                         alpha=0.85, hatch="//")
        a1.axhline(1.0, color="k", lw=0.7)
        a1.axhline(0.0, color="k", lw=0.5)
        a1.set_ylabel("fraction of the projectile's initial energy")
        a1.legend(loc="center left", bbox_to_anchor=(1.0, 0.5))
        a2.plot(t, s["residual"], color="k")
        a2.set_ylabel("residual")
        a2.set_xlabel("t [µs]")
        return fig
