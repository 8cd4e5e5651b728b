"""The ``rigtwin`` CLI, run as a real subprocess (the installed console script's module)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import polars as pl
import pytest

from helpers import write_example

INFO_KEYS = {"path", "messages", "start_ns", "end_ns", "chunks", "indexed", "profile", "channels",
             "metadata", "attachments", "problems"}
CHANNEL_KEYS = {"topic", "schema_name", "schema_encoding", "message_encoding", "messages"}


def rigtwin(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=120)


@pytest.fixture(scope="module")
def example(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "ex.mcap"
    write_example(path, 300, chunk_size=2048)
    return path


def test_version_and_help():
    from pipeline import __version__

    r = rigtwin("--version")
    assert r.returncode == 0 and r.stdout.strip() == f"rigtwin {__version__}"
    for args in (["--help"], ["logs", "--help"], ["logs", "info", "--help"], ["logs", "export", "--help"],
                 ["logs", "recover", "--help"]):
        r = rigtwin(*args)
        assert r.returncode == 0, (args, r.stderr)
        assert "Usage: rigtwin" in r.stdout


def test_info_json(example):
    r = rigtwin("logs", "info", str(example), "--json")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert INFO_KEYS <= set(info)
    assert info["messages"] == 330 and info["indexed"] is True and info["profile"] == "rigtwin"
    assert info["start_ns"] == 1_000_000_000 and info["end_ns"] == 1_000_000_000 + 299 * 10_000_000
    assert all(CHANNEL_KEYS <= set(c) for c in info["channels"])
    assert {c["topic"]: c["messages"] for c in info["channels"]} == {"/rig/sample": 300, "/rig/event": 30}
    assert info["metadata"] == ["rigtwin", "experiment"] and info["attachments"] == ["design.yaml"]
    assert info["problems"] == []


def test_info_human(example):
    r = rigtwin("logs", "info", str(example))
    assert r.returncode == 0
    assert "/rig/sample" in r.stdout and "300" in r.stdout and "indexed: True" in r.stdout


def test_export_folder_and_single(example, tmp_path):
    r = rigtwin("logs", "export", str(example), "-o", str(tmp_path / "out"))
    assert r.returncode == 0, r.stderr
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["rig.event.parquet", "rig.sample.parquet"]
    sample = pl.read_parquet(tmp_path / "out" / "rig.sample.parquet")
    assert sample.height == 300 and "psi" in sample.columns
    one = tmp_path / "psi.parquet"
    r = rigtwin("logs", "export", str(example), "--topic", "/rig/sample", "-o", str(one))
    assert r.returncode == 0, r.stderr
    assert pl.read_parquet(one).equals(sample)
    r = rigtwin("logs", "export", str(example), "-o", str(tmp_path / "two.parquet"))
    assert r.returncode == 2 and "name exactly one topic" in r.stderr


def test_recover_exit_codes(example, tmp_path):
    r = rigtwin("logs", "recover", str(example), "-o", str(tmp_path / "same.mcap"))
    assert (r.returncode, r.stdout.strip()) == (0, "recovered 330 messages (0 lost)")
    data = example.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    r = rigtwin("logs", "recover", str(cut), "-o", str(tmp_path / "fixed.mcap"))
    assert r.returncode == 3, r.stderr
    assert r.stdout.startswith("recovered ") and " lost: the file is cut at byte " in r.stdout
    n = int(r.stdout.split()[1])
    assert 0 < n < 330
    head = tmp_path / "head.mcap"
    head.write_bytes(data[:40])  # magic + part of the header: nothing to recover
    r = rigtwin("logs", "recover", str(head), "-o", str(tmp_path / "none.mcap"))
    assert (r.returncode, r.stdout.strip()) == (
        1, "recovered 0 messages (an unknown number lost: the file is cut at byte 8, its last 32 bytes unreadable)")


@pytest.mark.parametrize(
    "make, pattern",
    [
        (lambda d: d / "missing.mcap", r"missing\.mcap: no such file"),
        (lambda d: (d / "x.mcap").write_bytes(b"PK\x03\x04 zip") and d / "x.mcap",
         r"x\.mcap: not an MCAP file: expected magic 89 4d 43 41 50 30 0d 0a, got 50 4b 03 04"),
        (lambda d: (d / "empty.mcap").write_bytes(b"") or d / "empty.mcap", r"empty\.mcap: not an MCAP file: .*got an empty file"),
        (lambda d: d, r"is a directory"),
    ],
)
def test_bad_input_is_one_line_without_traceback(tmp_path, make, pattern):
    import re

    path = make(tmp_path)
    for args in (["logs", "info", str(path)], ["logs", "export", str(path), "-o", str(tmp_path / "o")]):
        r = rigtwin(*args)
        assert r.returncode == 2, r
        assert "Traceback" not in r.stderr
        lines = r.stderr.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("rigtwin: error: "), r.stderr
        assert re.search(pattern, lines[0]), lines[0]
    assert not (tmp_path / "o").exists()  # nothing half-written


def test_bad_topic_names_topics(example, tmp_path):
    r = rigtwin("logs", "export", str(example), "--topic", "/rig/nope", "-o", str(tmp_path / "o"))
    assert r.returncode == 2
    assert "no topic '/rig/nope'; topics: ['/rig/event', '/rig/sample']" in r.stderr
    r = rigtwin("--debug", "logs", "export", str(example), "--topic", "/rig/nope", "-o", str(tmp_path / "o"))
    assert r.returncode != 0 and "Traceback" in r.stderr


def test_console_script_installed():
    exe = Path(sys.executable).with_name("rigtwin")
    if not exe.exists():
        pytest.skip("console script not installed in this environment")
    r = subprocess.run([str(exe), "--version"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("rigtwin ")
