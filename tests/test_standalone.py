"""The repository stands alone: no code, doc, test or default path refers to files outside it.

Only ``.ci/run`` may name the team's data mirror beside the checkout (it sets ``RIGTWIN_DATA``).
The patterns are assembled from pieces, so that this file does not itself name what it forbids.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
_TEAM = "sh" "ared"                                   # the team's folder beside the checkout
_NOTES = ("CONTR" "ACTS", "DES" "IGN", "STY" "LE", "ANCH" "ORS")  # its pages (<name>.md)
#: what points outside a clone: the team's folder and its pages, a developer machine's absolute
#: paths, the team's plant notes, issues cited as documents
OUTSIDE = re.compile(
    rf"\.\./{_TEAM}|\b{_TEAM}/(?:plants|notes|seeds|data)|/wo" r"rk/|/ro" r"ot/|/ho" r"me/\w|"
    rf"\b(?:{'|'.join(_NOTES)})\.md|\bno" r"tes/\w+\.md|\bCE" r"150\.md|the \w+ is" r"sue\b")
ALLOWED = {".ci/run", "tests/test_standalone.py", "dvc.lock"}
TEXT = {".py", ".md", ".c", ".h", ".yaml", ".yml", ".toml", ".txt", ".cfg", ".ini", ""}


def _tracked() -> list[Path]:
    try:
        out = subprocess.run(["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO, capture_output=True,
                             text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    return [REPO / line for line in out.splitlines() if line and line not in ALLOWED]


def test_no_file_refers_outside_the_repository():
    hits = []
    for path in _tracked():
        if path.suffix not in TEXT or not path.is_file() or "fixtures" in path.parts:
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        for n, line in enumerate(text.splitlines(), 1):
            if m := OUTSIDE.search(line):
                hits.append(f"{path.relative_to(REPO)}:{n}: {m.group(0)!r}")
    assert not hits, "references outside the repository:\n" + "\n".join(hits[:40])


def test_the_pattern_catches_what_it_is_for():
    up = ".."
    for bad in (f"default {up}/{_TEAM}/data", f"see {_TEAM}/plants/CE" "150.md", f"({_NOTES[0]}.md keys)",
                "/wo" f"rk/{_TEAM}/no" "tes/DVC.md", f"no" f"tes/{_NOTES[3]}.md", "as in the tuning is" "sue"):
        assert OUTSIDE.search(bad), bad
    for good in ("docs/reference.md", "docs/ce150_reference.md section 5", "RIGTWIN_DATA", f"{_TEAM} input"):
        assert not OUTSIDE.search(good), good
