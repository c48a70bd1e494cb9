"""The fate of an aggregate projectile: its fragments, where its grains went (docs/analysis.md §7).

An aggregate projectile (grains of type 3, ``ImpactConfig.projectile_file``) can break up
in the target.  :class:`ProjectileFragments` finds its fragments (clusters of projectile
grains touching each other, periodic in x and y), and measures the largest, how far the
grains went and how many came back above the surface.
"""

from __future__ import annotations

import numpy as np

from ..state import PROJECTILE_GRAIN
from ._base import Analysis, positive, result
from ._geometry import Frame
from .collision import collision_clusters, gyration_filling_factor, unwrap_clusters, whole

#: Keys of :meth:`ProjectileFragments.results`.
PROJECTILE_KEYS = ("projectile_n_grains", "projectile_n_fragments", "projectile_n_monomers",
                   "projectile_largest_fragment_fraction", "projectile_largest_fragment_phi_c",
                   "projectile_phi_c_initial", "projectile_fraction_below_surface",
                   "projectile_fraction_rising_above_surface", "projectile_depth_com_R", "projectile_depth_max_R")


class ProjectileFragments(Analysis):
    """Fragments of an aggregate projectile in a frame.

    R : grain radius [m]; z_surface : original surface [m];
    contact_gap_R : two grains touch when their gap is below this [R] (default 0.01, as
    :class:`~granmech.analysis.collision.CollisionOutcome`).
    """

    n_fragments = result("projectile_n_fragments", "Clusters of projectile grains (monomers included).")
    largest_fraction = result("projectile_largest_fragment_fraction", "Largest fragment / projectile grains.")

    def __init__(self, R: float, z_surface: float, contact_gap_R: float = 0.01):
        super().__init__()
        self.R = positive("R", R, "m")
        self.z_surface = float(z_surface)
        self.contact_gap_R = positive("contact_gap_R", contact_gap_R, "R", allow_zero=True)

    def compute(self, final, lx: float, ly: float, initial=None) -> "ProjectileFragments":
        """``final`` (and ``initial``, for phi_c before): frames with ``types``; lx, ly [m]."""
        self._start()
        final = Frame.coerce(final)
        sel = np.flatnonzero(final.types == PROJECTILE_GRAIN) if final.types is not None else np.zeros(0, int)
        n = len(sel)
        self._set("projectile_n_grains", n)
        if n == 0:
            self._unset(PROJECTILE_KEYS[1:], "no aggregate projectile (no grains of type 3)")
            return self
        R = self.R
        x, r = final.x[sel], final.radius[sel]
        labels, sizes, pairs = collision_clusters(x, r, lx, ly, self.contact_gap_R * R)
        big = int(np.argmax(sizes))
        xw = unwrap_clusters(x, labels, pairs, lx, ly)
        self._set("projectile_n_fragments", len(sizes))
        self._set("projectile_n_monomers", int(np.count_nonzero(sizes == 1)))
        self._set("projectile_largest_fragment_fraction", float(sizes[big]) / n)
        phi, _ = gyration_filling_factor(xw[labels == big], R)
        self._set("projectile_largest_fragment_phi_c", phi, "the largest fragment is one grain")
        phi0 = None
        if initial is not None:
            initial = Frame.coerce(initial)
            s0 = np.flatnonzero(initial.types == PROJECTILE_GRAIN)
            phi0, _ = gyration_filling_factor(whole(initial.x[s0], initial.radius[s0], lx, ly,
                                                    self.contact_gap_R * R), R)
        self._set("projectile_phi_c_initial", phi0, "no initial frame given")
        z = x[:, 2]
        self._set("projectile_fraction_below_surface", float(np.count_nonzero(z < self.z_surface)) / n)
        if final.v is not None:
            up = (z > self.z_surface) & (final.v[sel, 2] > 0)
            self._set("projectile_fraction_rising_above_surface", float(np.count_nonzero(up)) / n)
        else:
            self._set("projectile_fraction_rising_above_surface", None, "the frame holds no velocities")
        m = final.mass[sel] if final.mass is not None else np.ones(n)
        self._set("projectile_depth_com_R", (self.z_surface - float(np.sum(m * z) / np.sum(m))) / R)
        self._set("projectile_depth_max_R", (self.z_surface - float(z.min())) / R)
        self._whole, self._rank = xw, np.argsort(np.argsort(-sizes, kind="stable"), kind="stable")[labels]
        self._sizes = sizes
        return self

    def figure(self):
        """The projectile's grains, made whole, seen along y: the largest fragment red, other
        fragments blue, monomers grey; the original surface dotted."""
        from .figures import new_figure, note

        self._get_check()
        fig, ax = new_figure(width=5.0, height=4.0)
        if self._get("projectile_n_grains") == 0:
            note(ax, "no aggregate projectile")
            return fig
        R, x, rank = self.R, self._whole, self._rank
        single = self._sizes[np.argsort(-self._sizes, kind="stable")][rank] == 1
        for mask, colour, label in ((rank == 0, "#d62728", "largest fragment"),
                                    ((rank > 0) & ~single, "#1f77b4", "other fragments"),
                                    (single, "0.5", "monomers")):
            if mask.any():
                ax.scatter(x[mask, 0] / R, (x[mask, 2] - self.z_surface) / R, s=6, color=colour, label=label)
        ax.axhline(0.0, color="k", ls=":", lw=0.8)
        ax.set_xlabel("x [R]")
        ax.set_ylabel("z - original surface [R]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{self._get('projectile_n_fragments')} fragments, largest "
                     f"{self._get('projectile_largest_fragment_fraction'):.2f} of the projectile")
        ax.legend(fontsize=7)
        return fig
