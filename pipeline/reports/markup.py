"""HTML of the report: escaped tables, embedded figures, sections with a status, the page.

The page is one self-contained file: inline CSS, images as ``data:`` URIs, no JavaScript, no
external URL. Every :class:`Section` is an ``<section id=ID data-status=STATUS>`` whose status is
``ok``, ``partial`` (some inputs missing) or ``not-run`` (all of them missing); a missing input is
shown as "not run: <path> is missing".
"""

from __future__ import annotations

import html
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

from pipeline.reports.figures import data_uri
from pipeline.reports.sources import Missing

__all__ = [
    "Section",
    "esc",
    "figure",
    "fmt",
    "fmt_mse",
    "paragraph",
    "render_page",
    "table",
]


def esc(value: object) -> str:
    """``value`` as escaped HTML text."""
    return html.escape(str(value), quote=True)


def fmt(value: object, digits: int = 4) -> str:
    """A table cell: numbers with ``digits`` significant digits, None as an en dash."""
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return f"{value:,}".replace(",", "\u2009")
    if isinstance(value, float):
        if not math.isfinite(value):
            return str(value)
        if abs(value) >= 10**digits:
            return f"{value:.0f}"
        if value == 0 or abs(value) >= 1e-3:
            return f"{value:.{digits}g}"
        return f"{value:.{digits - 1}e}"
    if isinstance(value, (list, tuple)):
        return ", ".join(fmt(v, digits) for v in value)
    return str(value)


def fmt_mse(value: float | None) -> str:
    """An MSE in rad^2 the way the seed's Table 2 prints it (six decimals), or scientific below 1e-4."""
    if value is None:
        return "–"
    return f"{value:.6f}" if abs(value) >= 1e-4 or value == 0 else f"{value:.4e}"


_NUMERIC = re.compile(r"[-+]?[0-9][0-9.e+\-\u2009]*%?")


def table(headers: Sequence[str], rows: Iterable[Sequence[object]], *, caption: str = "",
          cls: str = "") -> str:
    """An HTML table; cells are formatted with :func:`fmt` unless they are already ``str``."""
    head = "".join(f"<th>{esc(h)}</th>" for h in headers)
    body = []
    for row in rows:
        cells = []
        for v in row:
            text = v if isinstance(v, str) else fmt(v)
            num = " class=num" if _NUMERIC.fullmatch(text) else ""
            cells.append(f"<td{num}>{esc(text)}</td>")
        body.append("<tr>" + "".join(cells) + "</tr>")
    cap = f"<caption>{esc(caption)}</caption>" if caption else ""
    klass = f' class="{esc(cls)}"' if cls else ""
    return f"<table{klass}>{cap}<thead><tr>{head}</tr></thead><tbody>{''.join(body)}</tbody></table>"


def figure(png: bytes, alt: str, caption: str = "") -> str:
    """An embedded PNG figure with alternative text and an optional caption."""
    cap = f"<figcaption>{esc(caption)}</figcaption>" if caption else ""
    return f'<figure><img src="{data_uri(png)}" alt="{esc(alt)}">{cap}</figure>'


def paragraph(text: str) -> str:
    return f"<p>{esc(text)}</p>"


def _missing_note(m: Missing) -> str:
    return f'<p class="not-run">not run: {esc(m)}</p>'


@dataclass
class Section:
    """One section of a page: ``parts`` are HTML fragments or :class:`Missing` inputs."""

    id: str
    title: str
    intro: str = ""
    parts: list[str | Missing] = field(default_factory=list)

    @property
    def missing(self) -> list[Missing]:
        return [p for p in self.parts if isinstance(p, Missing)]

    @property
    def status(self) -> str:
        """``not-run`` when every part is missing (or there are none), ``partial``, or ``ok``."""
        if len(self.missing) == len(self.parts):
            return "not-run"
        return "partial" if self.missing else "ok"

    def html(self) -> str:
        badge = {"ok": "ok", "partial": "partial", "not-run": "not run"}[self.status]
        intro = f'<p class="intro">{esc(self.intro)}</p>' if self.intro else ""
        parts = []
        seen: set[str] = set()
        for p in self.parts:
            if isinstance(p, Missing):
                if p.path not in seen:
                    seen.add(p.path)
                    parts.append(_missing_note(p))
            else:
                parts.append(p)
        if not self.parts:
            parts.append('<p class="not-run">not run</p>')
        return (f'<section id="{esc(self.id)}" data-status="{self.status}">'
                f'<h2>{esc(self.title)} <span class="badge {self.status}">{badge}</span></h2>'
                f"{intro}{''.join(parts)}</section>")


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,"DejaVu Sans",sans-serif;margin:0;color:#1b1f24;background:#fff}
header{background:#1f3a5f;color:#fff;padding:14px 28px}
header h1{margin:0 0 6px 0;font-size:22px}
header table{color:#fff;border:none;margin:0}
header td,header th{border:none;background:none;color:#fff;padding:1px 14px 1px 0;text-align:left;font-weight:normal}
header th{color:#c7d2e0}
nav{padding:8px 28px;background:#eef2f7;border-bottom:1px solid #d0d7de;font-size:14px}
nav a{margin-right:14px;color:#1f3a5f}
main{padding:0 28px 40px 28px;max-width:1250px}
section{border-bottom:1px solid #d0d7de;padding:8px 0 18px 0}
h2{font-size:19px;margin:18px 0 8px 0}
h3{font-size:15px;margin:14px 0 6px 0}
.badge{font-size:12px;padding:2px 8px;border-radius:10px;vertical-align:middle;font-weight:normal}
.badge.ok{background:#d1f0d9;color:#14532d}
.badge.partial{background:#fff1c2;color:#6b4e00}
.badge.not-run{background:#e5e7eb;color:#374151}
.not-run{color:#6b7280;font-style:italic}
.intro{color:#374151;max-width:900px}
table{border-collapse:collapse;margin:8px 0 12px 0;font-size:13px}
caption{text-align:left;font-weight:600;padding:4px 0}
th,td{border:1px solid #d0d7de;padding:3px 8px}
th{background:#f3f4f6;text-align:left}
td.num{text-align:right;font-variant-numeric:tabular-nums}
figure{margin:8px 0 14px 0}
figure img{max-width:100%;height:auto;border:1px solid #e5e7eb}
figcaption{font-size:12px;color:#4b5563;max-width:900px}
code{font-size:12px}
"""


def render_page(title: str, header_rows: Sequence[tuple[str, str]], sections: Sequence[Section]) -> str:
    """The whole page: a header with provenance rows, a table of contents, the sections."""
    head_rows = "".join(f"<tr><th>{esc(k)}</th><td>{esc(v)}</td></tr>" for k, v in header_rows)
    nav = "".join(f'<a href="#{esc(s.id)}">{esc(s.title)}</a>' for s in sections)
    body = "".join(s.html() for s in sections)
    return (
        "<!DOCTYPE html>\n"
        f'<html lang="en"><head><meta charset="utf-8"><title>{esc(title)}</title>'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<style>{_CSS}</style></head><body>"
        f'<header id="provenance"><h1>{esc(title)}</h1><table>{head_rows}</table></header>'
        f"<nav>{nav}</nav><main>{body}</main></body></html>\n"
    )
