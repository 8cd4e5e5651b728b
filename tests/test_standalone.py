"""The repository stands alone: no code, doc, test or default path refers to files outside it.

Only ``.ci/run`` may name the team's data mirror beside the checkout (it sets ``RIGTWIN_DATA``).
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
#: what points outside a clone: the team's shared folder and its notes, a developer machine's
#: absolute paths, files that exist only in the team's workspace
OUTSIDE = re.compile(r"\.\./shared|\bshared/(?:plants|notes|seeds|data)|/work/|/root/|/home/\w|"
                     r"\b(?:CONTRACTS|DESIGN|STYLE|ANCHORS)\.md|\bnotes/\w+\.md|\bCE150\.md|the \w+ issue\b")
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
    for bad in ("default ../shared/data", "see shared/plants/CE150.md", "(CONTRACTS.md keys)",
                "/work/shared/notes/DVC.md", "notes/ANCHORS.md", "as in the tuning issue"):
        assert OUTSIDE.search(bad), bad
    for good in ("docs/reference.md", "docs/ce150_reference.md section 5", "RIGTWIN_DATA", "shared input"):
        assert not OUTSIDE.search(good), good
