"""Compare two runs of the pipeline: ``rigtwin report --compare REV_A REV_B``.

The metrics files are git-tracked (DVC ``cache: false``; a DVC experiment is a commit too), so
each run is a git revision of ROOT. :func:`build_comparison` reads, at each revision with
``git -C ROOT show REV:./PATH``, ``reports/metrics/validation.json`` and, where present,
``train.json`` and ``tuning.json`` and ``params.yaml``, and writes one self-contained page
(default ``reports/compare.html``): the Table-2 numbers side by side (with the seed paper's), the
MSE-by-horizon curves of both revisions on one plot, training and tuning figures, and the
params.yaml keys that differ. A file absent at a revision marks that column "not run"; an unknown
revision or a ROOT outside git raises :class:`~pipeline.reports.sources.ReportInputError`.
"""

from __future__ import annotations

import datetime as _dt
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pipeline.atomic import write_text
from pipeline.reports import figures
from pipeline.reports.markup import (
    Section,
    figure,
    fmt,
    fmt_mse,
    render_page,
    table,
)
from pipeline.reports.sections import model_label, ordered_models
from pipeline.reports.sources import (
    AXES,
    PATHS,
    Missing,
    ReportInputError,
    flatten,
    parse_json,
    parse_params,
    parse_train,
    parse_tuning,
    parse_validation,
)
from pipeline.reports.summaries import SEED_SOURCE, SEED_TABLE2, gray_black_ratio

__all__ = ["ComparisonResult", "Revision", "build_comparison", "params_diff", "resolve_revision", "show_file"]

TITLE = "rigtwin comparison"


@dataclass(frozen=True)
class Revision:
    """A git revision as the user named it, and the commit it resolved to."""

    name: str
    sha: str
    date: str
    subject: str

    @property
    def label(self) -> str:
        short = self.sha[:10]
        return short if self.sha.startswith(self.name) else f"{self.name} ({short})"


@dataclass(frozen=True)
class ComparisonResult:
    path: Path
    size: int
    statuses: dict[str, str]

    def summary(self) -> str:
        return f"{self.path} ({self.size / 1024:.0f} KiB; sections: " + ", ".join(
            f"{k} {v.replace('-', ' ')}" for k, v in self.statuses.items()) + ")"


def _git(root: Path, *args: str) -> subprocess.CompletedProcess:
    try:
        return subprocess.run(["git", "-C", str(root), *args], check=False, capture_output=True, timeout=60)
    except FileNotFoundError:
        raise ReportInputError("git is not installed; --compare reads metrics from git revisions") from None
    except subprocess.TimeoutExpired:
        raise ReportInputError(f"git -C {root} {' '.join(args)}: timed out") from None


def resolve_revision(root: Path, rev: str) -> Revision:
    """The commit of ``rev`` (a sha, branch, tag or ref such as a DVC experiment's) in ROOT's repository."""
    if _git(root, "rev-parse", "--git-dir").returncode != 0:
        raise ReportInputError(f"{root.resolve()}: not in a git repository; --compare needs one")
    res = None
    if rev and not rev.startswith("-"):
        res = _git(root, "rev-parse", "--verify", "--quiet", "--end-of-options", f"{rev}^{{commit}}")
    if res is None or res.returncode != 0:
        raise ReportInputError(f"unknown git revision {rev!r} in the repository of {root.resolve()}")
    sha = res.stdout.decode().strip()
    log = _git(root, "log", "-1", "--format=%cI%x00%s", sha).stdout.decode().strip()
    date, _, subject = log.partition("\x00")
    return Revision(rev, sha, date, subject)


def show_file(root: Path, rev: Revision, rel: str) -> bytes | None:
    """The bytes of ``rel`` (relative to ROOT) at ``rev``, or None where it is not in that commit."""
    res = _git(root, "show", f"{rev.sha}:./{rel}")
    return res.stdout if res.returncode == 0 else None


def params_diff(a: dict[str, Any], b: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    """(key, value at A, value at B) of every flattened key that differs; absent keys give None."""
    fa, fb = flatten(a), flatten(b)
    missing = object()
    rows = []
    for key in sorted(set(fa) | set(fb)):
        va, vb = fa.get(key, missing), fb.get(key, missing)
        if va != vb:
            rows.append((key, None if va is missing else va, None if vb is missing else vb))
    return rows


class _RevInputs:
    """The comparison's inputs at one revision (parsed; Missing where absent)."""

    def __init__(self, root: Path, rev: Revision) -> None:
        self.rev = rev

        def load(key: str, parser):
            rel = PATHS[key]
            data = show_file(root, rev, rel)
            where = f"{rev.name}:{rel}"
            return Missing(where) if data is None else parser(parse_json(data, where), where)

        self.validation = load("validation", parse_validation)
        self.train = load("train", parse_train)
        self.tuning = load("tuning", parse_tuning)
        data = show_file(root, rev, PATHS["params"])
        where = f"{rev.name}:{PATHS['params']}"
        self.params = Missing(where) if data is None else parse_params(data.decode("utf-8", "replace"), where)


def _side_by_side(key: str, a: _RevInputs, b: _RevInputs) -> list[str | Missing]:
    """The Missing notes of an input absent at A or B (so the section is partial or not run)."""
    return [x for x in (getattr(a, key), getattr(b, key)) if isinstance(x, Missing)]


def _cell(obj: Any, fn) -> Any:
    return None if isinstance(obj, Missing) else fn(obj)


def _change(va: Any, vb: Any) -> str:
    if isinstance(va, (int, float)) and isinstance(vb, (int, float)) and not isinstance(va, bool) and va:
        return f"{100 * (vb - va) / abs(va):+.1f}%"
    return "–"


def _validation_section(a: _RevInputs, b: _RevInputs) -> Section:
    la, lb = a.rev.label, b.rev.label
    sec = Section("validation", "Validation (Table 2)", f"n-step-ahead MSE of {la} and {lb}; seed: {SEED_SOURCE}.")
    va, vb = a.validation, b.validation
    sec.parts += _side_by_side("validation", a, b)
    present = [v for v in (va, vb) if not isinstance(v, Missing)]
    if not present:
        return sec
    models = ordered_models(dict.fromkeys(m for v in present for m in v.mse))
    rows = []
    for m in models:
        for axis in AXES:
            xa = _cell(va, lambda v, m=m, axis=axis: v.mse.get(m, {}).get(axis))
            xb = _cell(vb, lambda v, m=m, axis=axis: v.mse.get(m, {}).get(axis))
            rows.append((model_label(m), axis, fmt_mse(xa), fmt_mse(xb), _change(xa, xb),
                         fmt_mse(SEED_TABLE2.get(m, {}).get(axis))))
    for axis in AXES:
        ra = _cell(va, lambda v, axis=axis: gray_black_ratio(v.mse, axis))
        rb = _cell(vb, lambda v, axis=axis: gray_black_ratio(v.mse, axis))
        rows.append(("gray / black", axis, fmt(ra, 3), fmt(rb, 3), _change(ra, rb),
                     fmt(gray_black_ratio(SEED_TABLE2, axis), 3)))
    info = [("n_step", "n_step"), ("samples", "samples"), ("family", "family"), ("units", "units")]
    for label, attr in info:
        xa, xb = _cell(va, lambda v, attr=attr: getattr(v, attr)), _cell(vb, lambda v, attr=attr: getattr(v, attr))
        rows.append((label, "", fmt(xa), fmt(xb), _change(xa, xb), "–"))
    sec.parts.append(table(["model", "axis", la, lb, "change", "seed"], rows,
                           caption=f"{PATHS['validation']} at each revision (MSE in rad^2)", cls="table2"))
    series = []
    for rv, v in ((a, va), (b, vb)):
        if not isinstance(v, Missing):
            series += [(f"{model_label(m)} @ {rv.rev.label}", m, v.mse_by_horizon[m])
                       for m in ordered_models(v.mse_by_horizon)]
    if series:
        sec.parts.append("<h3>Error vs horizon</h3>" + figure(
            figures.error_vs_horizon(series, AXES), "MSE against horizon for both revisions",
            f"solid: {la}, dashed: {lb}" if len(present) == 2 else ""))
    return sec


def _kv_section(sec_id: str, title: str, key: str, a: _RevInputs, b: _RevInputs, rows_of) -> Section:
    sec = Section(sec_id, title)
    sec.parts += _side_by_side(key, a, b)
    xa, xb = getattr(a, key), getattr(b, key)
    if isinstance(xa, Missing) and isinstance(xb, Missing):
        return sec
    ra = {} if isinstance(xa, Missing) else rows_of(xa)
    rb = {} if isinstance(xb, Missing) else rows_of(xb)
    rows = [(k, fmt(ra.get(k)) if not isinstance(ra.get(k), str) else ra[k],
             fmt(rb.get(k)) if not isinstance(rb.get(k), str) else rb[k], _change(ra.get(k), rb.get(k)))
            for k in dict.fromkeys([*ra, *rb])]
    sec.parts.append(table(["", a.rev.label, b.rev.label, "change"], rows, caption=PATHS[key]))
    return sec


def _train_rows(t) -> dict[str, Any]:
    out = {"family": t.family, "trainable parameters": t.trainable, "epochs pretrain": t.epochs_pretrain,
           "epochs finetune": t.epochs_finetune, "stopped early": t.stopped_early, "validation loss": t.val_loss,
           "seconds": t.seconds}
    for phase, d in t.phases.items():
        out |= {f"{phase} {k.replace('_', ' ')}": v for k, v in sorted(d.items())}
    return out


def _tuning_rows(t) -> dict[str, Any]:
    return {"networks": t.networks, "seconds": t.seconds,
            **{f"best {k}": (fmt(v) if isinstance(v, list) else v) for k, v in t.best.items()
               if not isinstance(v, dict)}}


def _params_section(a: _RevInputs, b: _RevInputs) -> Section:
    sec = Section("params", "Parameters", "Keys of params.yaml (flattened) whose values differ.")
    sec.parts += _side_by_side("params", a, b)
    if isinstance(a.params, Missing) and isinstance(b.params, Missing):
        return sec
    diff = params_diff({} if isinstance(a.params, Missing) else a.params,
                       {} if isinstance(b.params, Missing) else b.params)
    if diff:
        rows = [(k, "absent" if va is None else fmt(va), "absent" if vb is None else fmt(vb)) for k, va, vb in diff]
        sec.parts.append(table(["key", a.rev.label, b.rev.label], rows, caption=f"{len(diff)} keys differ"))
    else:
        sec.parts.append("<p>params.yaml is the same at both revisions.</p>")
    return sec


def build_comparison(root: Path, rev_a: str, rev_b: str, out: Path) -> ComparisonResult:
    """Write the comparison page of revisions ``rev_a`` and ``rev_b`` of ROOT to ``out``."""
    root = Path(root)
    if not root.is_dir():
        raise ReportInputError(f"{root}: not a folder; expected the project folder (ROOT)")
    ra, rb = resolve_revision(root, rev_a), resolve_revision(root, rev_b)
    a, b = _RevInputs(root, ra), _RevInputs(root, rb)
    revs = Section("revisions", "Revisions")
    revs.parts.append(table(["", "revision", "commit", "date", "subject"],
                            [(k, r.name, r.sha, r.date, r.subject) for k, r in (("A", ra), ("B", rb))]))
    sections = [
        revs,
        _validation_section(a, b),
        _kv_section("training", "Training", "train", a, b, _train_rows),
        _kv_section("tuning", "Architecture search", "tuning", a, b, _tuning_rows),
        _params_section(a, b),
    ]
    now = _dt.datetime.now(_dt.UTC).replace(microsecond=0).isoformat()
    header = [("generated", now), ("root", str(root.resolve())), ("A", ra.label), ("B", rb.label)]
    page = render_page(f"{TITLE}: {ra.label} vs {rb.label}", header, sections)
    write_text(Path(out), page)
    return ComparisonResult(Path(out), len(page.encode("utf-8")), {s.id: s.status for s in sections})
