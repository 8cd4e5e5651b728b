"""The generated validation report (``reports/index.html``) and the comparison of two revisions.

Modules, by concept: :mod:`~pipeline.reports.sources` (inputs under a project ROOT, tolerant of
absence, strict about shape), :mod:`~pipeline.reports.summaries` (numbers computed from them),
:mod:`~pipeline.reports.figures` (matplotlib figures as PNG bytes), :mod:`~pipeline.reports.markup`
(self-contained HTML), :mod:`~pipeline.reports.sections` (the sections of the report),
:mod:`~pipeline.reports.build` (the report) and :mod:`~pipeline.reports.compare` (two git
revisions side by side). docs/report.md describes the page.
"""

from __future__ import annotations

from pipeline.reports.build import ReportResult, build_report
from pipeline.reports.compare import ComparisonResult, build_comparison
from pipeline.reports.sources import ReportInputError

__all__ = ["ComparisonResult", "ReportInputError", "ReportResult", "build_comparison", "build_report"]
