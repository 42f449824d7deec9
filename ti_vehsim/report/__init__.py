"""Statistical comparison reports for sweeps (issue 5).

``build_report(results_dir, metrics=None, compare_dir=None, out=None) -> Path`` writes a
self-contained HTML report plus ``summary.md`` / ``summary.csv``; the statistics behind it are
pure functions on the results table in :mod:`ti_vehsim.report.stats`.
"""

from .render import build_report, compute_tables
from . import stats

__all__ = ["build_report", "compute_tables", "stats"]
