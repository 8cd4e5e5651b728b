"""pipeline.atomic: the one writer of finished files and folders (old or new, never a part)."""

from __future__ import annotations

import json
import os
import stat
from pathlib import Path

import pytest

from pipeline import atomic


@pytest.fixture
def umask_022():
    old = os.umask(0o022)
    yield
    os.umask(old)


def _mode(p: Path) -> int:
    return stat.S_IMODE(p.stat().st_mode)


def test_files_replace_atomically_with_the_umask_mode(tmp_path, umask_022):
    target = tmp_path / "sub" / "a.json"
    atomic.write_json(target, {"b": 1, "a": [1.5]})
    assert json.loads(target.read_text()) == {"a": [1.5], "b": 1} and target.read_text().endswith("\n")
    assert _mode(target) == 0o644  # not mkstemp's 0600
    atomic.write_text(target, "new\n")
    assert target.read_text() == "new\n"
    atomic.write_bytes(tmp_path / "b.bin", b"\x00\x01")
    assert (tmp_path / "b.bin").read_bytes() == b"\x00\x01"
    os.umask(0o077)
    atomic.write_text(tmp_path / "private.txt", "x")
    assert _mode(tmp_path / "private.txt") == 0o600
    assert sorted(p.name for p in tmp_path.rglob("*.tmp")) == []


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError, match="half-way"):
        with atomic.atomic_file(target) as fh:
            fh.write("partial new content")
            raise RuntimeError("half-way")
    assert target.read_text() == "old"
    with pytest.raises(KeyboardInterrupt):
        with atomic.atomic_path(target) as tmp:
            tmp.write_text("partial")
            raise KeyboardInterrupt
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["a.txt"]
    with pytest.raises(ValueError, match="not JSON compliant: nan"):
        atomic.write_json(target, {"x": float("nan")})  # refused before anything is written
    assert target.read_text() == "old" and os.listdir(tmp_path) == ["a.txt"]


def test_overwrite_false_refuses_an_existing_target(tmp_path):
    target = tmp_path / "a.txt"
    atomic.write_text(target, "first", overwrite=False)
    with pytest.raises(FileExistsError, match=r"a\.txt: exists \(pass --force to replace it\)"):
        atomic.write_text(target, "second", overwrite=False)
    assert target.read_text() == "first"
    (tmp_path / "d").mkdir()
    with pytest.raises(FileExistsError, match="exists"):
        with atomic.atomic_dir(tmp_path / "d", overwrite=False):
            pytest.fail("the block must not run")


def test_atomic_file_takes_only_whole_file_modes(tmp_path):
    with pytest.raises(ValueError, match="mode: expected 'w' or 'wb', got 'a'"):
        with atomic.atomic_file(tmp_path / "x", "a"):
            pass


def test_folders_swap_whole_or_not_at_all(tmp_path, umask_022):
    target = tmp_path / "model"
    with atomic.atomic_dir(target) as d:
        (d / "config.json").write_text("{}")
        (d / "inner").mkdir()
        (d / "inner" / "w.bin").write_bytes(b"1")
    assert (target / "config.json").read_text() == "{}" and _mode(target) == 0o755  # not mkdtemp's 0700
    with pytest.raises(RuntimeError):
        with atomic.atomic_dir(target) as d:
            (d / "config.json").write_text('{"new": 1}')
            raise RuntimeError("training diverged")
    assert (target / "config.json").read_text() == "{}" and (target / "inner" / "w.bin").read_bytes() == b"1"
    with atomic.atomic_dir(target) as d:
        (d / "only.txt").write_text("v2")
    assert sorted(p.name for p in target.iterdir()) == ["only.txt"]  # replaced, not merged
    assert sorted(os.listdir(tmp_path)) == ["model"]  # no temporary or old folder left
