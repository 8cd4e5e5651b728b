"""Build ``reports/index.html``: the validation report of one project folder.

:func:`build_report` reads every input it finds under ROOT (:mod:`pipeline.reports.sources`),
renders the sections (:mod:`pipeline.reports.sections`) with provenance at the top (generation
time, git revision of ROOT, params profile) and writes one self-contained HTML file atomically.
Absent inputs leave their sections "not run"; malformed ones raise
:class:`~pipeline.reports.sources.ReportInputError`. An output that is a folder, or that cannot be
created, is refused (:func:`pipeline.atomic.check_output`) before any input is read; an existing
page is replaced (the CLI asks for ``--force`` first).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from pipeline.atomic import check_output, write_text
from pipeline.reports.markup import render_page
from pipeline.reports.sections import all_sections
from pipeline.reports.sources import Provenance, ReportInputError, Sources

__all__ = ["TITLE", "ReportResult", "build_report", "provenance_rows"]

TITLE = "rigtwin validation report"


@dataclass(frozen=True)
class ReportResult:
    """What :func:`build_report` wrote: the page, its size, and each section's status."""

    path: Path
    size: int
    statuses: dict[str, str]  # section id -> ok | partial | not-run

    def summary(self) -> str:
        counts: dict[str, int] = {}
        for s in self.statuses.values():
            counts[s] = counts.get(s, 0) + 1
        parts = ", ".join(f"{n} {s.replace('-', ' ')}" for s, n in sorted(counts.items()))
        return f"{self.path} ({self.size / 1024:.0f} KiB; {len(self.statuses)} sections: {parts})"


def provenance_rows(prov: Provenance) -> list[tuple[str, str]]:
    """The header rows of a page: generated, root, git revision, params profile."""
    if prov.git_revision is None:
        rev = "not a git repository"
    else:
        rev = prov.git_revision + (" (with uncommitted changes)" if prov.git_dirty else "")
    return [("generated", prov.generated), ("root", prov.root), ("git revision", rev),
            ("params profile", prov.profile or "params.yaml absent or without a profile")]


def build_report(root: Path, out: Path) -> ReportResult:
    """Render the report of project folder ``root`` to ``out`` (written atomically)."""
    if not Path(root).is_dir():
        raise ReportInputError(f"{root}: not a folder; expected the project folder (ROOT)")
    check_output(out, force=True)
    src = Sources(Path(root))
    prov = src.provenance()
    src.load_all()  # a malformed input fails here, before any figure is drawn
    sections = all_sections(src)
    page = render_page(TITLE, provenance_rows(prov), sections)
    write_text(Path(out), page)
    return ReportResult(Path(out), len(page.encode("utf-8")), {s.id: s.status for s in sections})
