"""The reference study of Ringl, Bringa & Urbassek, PRE 86, 061313 (2012), as a built-in sweep.

``granmech paper`` (:func:`run_paper`): the sweep of :func:`paper_spec`, the
figures fig01-fig11 (:func:`make_figures`) and ``report.md``
(:func:`write_report`, with :func:`fitted_constants`). What the study is, its
scales and its outputs: docs/study.md, "The reference study" and "The figures";
the analyses behind every number: docs/analysis.md.

Modules, each importing only those before it:

==============  ===========================================================
``preset``      the study as a sweep: scales, blocks, the drift plateau rule
``table``       reading the results table (a block's rows, columns as floats)
``runfiles``    reading the run files (geometry, projectile speed, pooled ejecta)
``figures``     fig01-fig11 and :func:`make_figures` (the only use of matplotlib)
``tables``      the numbers of the report's tables (constants, stopping, cost)
``report``      ``report.md``
``run``         :func:`run_paper`
==============  ===========================================================
"""

from .figures import (fig01_target, fig02_stopping, fig03_depth_speed, fig04_depth_phi, fig05_crater_sections,
                      fig06_crater, fig07_compaction_profile, fig08_compaction, fig09_yield, fig10_ejecta,
                      fig11_adhesion, make_figures)
from .preset import (BLOCKS, GAMMA_PHI, GAMMA_V, GAMMAS, PHIS, PLATEAU_DEPTH_R, PLATEAU_WINDOW, REPEAT_N,
                     REPEAT_OFFSET_R, REPEAT_PHI, REPEAT_V, SCALES, drift_plateau_R, drift_speed, paper_spec)
from .report import FIGURE_CAPTIONS, write_report
from .run import run_paper
from .runfiles import RunFiles, pooled_ejecta
from .tables import cost_rows, fitted_constants

__all__ = ["PHIS", "GAMMAS", "SCALES", "paper_spec", "make_figures", "fitted_constants", "write_report",
           "run_paper", "pooled_ejecta", "drift_speed", "drift_plateau_R", "cost_rows", "RunFiles", "BLOCKS",
           "FIGURE_CAPTIONS", "GAMMA_PHI", "GAMMA_V", "PLATEAU_DEPTH_R", "PLATEAU_WINDOW", "REPEAT_N",
           "REPEAT_OFFSET_R", "REPEAT_PHI", "REPEAT_V", "fig01_target", "fig02_stopping", "fig03_depth_speed",
           "fig04_depth_phi", "fig05_crater_sections", "fig06_crater", "fig07_compaction_profile",
           "fig08_compaction", "fig09_yield", "fig10_ejecta", "fig11_adhesion"]
