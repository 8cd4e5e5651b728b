"""Same inputs, same bytes: the seeded stages, run twice on the same params and code, write the
same files, so ``dvc repro`` leaves dvc.lock's hashes alone and DVC's run-cache can restore them.

Two runs, A and B, of ``generate``, ``ingest``, ``reconstruct`` and ``split`` in two folders, each
laid out as the project (``datasets/...``, stage command lines as in dvc.yaml, run from the
folder as DVC runs them). The ``record`` stage records the virtual rig through the real logger,
so its MCAP files carry host-clock log times and the host's provenance record and differ run to
run by design (real recordings stay what they are): run B therefore gets a copy of run A's
recordings, and a third, fresh recording shows that the tables made from it differ from A's only
in the source log's sha256 (the provenance names the exact file a table came from).
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml
from helpers import tiny_params

REPO = Path(__file__).resolve().parents[1]
#: Fields of reconstruct.json that time the run (a metrics file, not data).
TIMING = ("seconds", "samples_per_s")


def _stage(name: str, *args: str, cwd: Path) -> None:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, (str(REPO), os.environ.get("PYTHONPATH"))))}
    r = subprocess.run([sys.executable, "-m", f"pipeline.stages.{name}", *args], cwd=cwd, env=env,
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, f"{name} {args} failed ({r.returncode}):\n{r.stdout}\n{r.stderr}"


def _params(root: Path) -> None:
    (root / "params.yaml").write_text(yaml.safe_dump(tiny_params(10), sort_keys=False))


def _downstream(root: Path) -> None:
    """generate (already run), then ingest, reconstruct and split as dvc.yaml runs them."""
    _stage("ingest", "params.yaml", "datasets/interim", "reports/metrics/ingest.json", "datasets/generated/logs",
           "datasets/raw", cwd=root)
    _stage("reconstruct", "params.yaml", "datasets/interim", "datasets/states", "reports/metrics/reconstruct.json",
           cwd=root)
    _stage("split", "params.yaml", "datasets/states", "datasets", cwd=root)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> tuple[Path, Path, Path]:
    base = tmp_path_factory.mktemp("repro")
    a, b, c = base / "a", base / "b", base / "c"
    for root in (a, b, c):
        root.mkdir()
        _params(root)
    for root in (a, b):
        _stage("generate", "params.yaml", "datasets/generated/logs", cwd=root)
    _stage("record", "params.yaml", "datasets/raw/virtual", cwd=a)
    shutil.copytree(a / "datasets" / "raw", b / "datasets" / "raw")  # the same recordings
    for root in (a, b):
        _downstream(root)
    _stage("record", "params.yaml", "datasets/raw/virtual", cwd=c)  # a second recording
    _stage("ingest", "params.yaml", "datasets/interim", "reports/metrics/ingest.json", "datasets/raw", cwd=c)
    return a, b, c


def _hashes(folder: Path, pattern: str) -> dict[str, str]:
    return {p.relative_to(folder).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.glob(pattern)) if p.is_file()}


def _same_files(a: Path, b: Path, pattern: str, expected: int) -> None:
    ha, hb = _hashes(a, pattern), _hashes(b, pattern)
    assert len(ha) == expected, sorted(ha)
    assert sorted(ha) == sorted(hb)
    differ = [name for name in ha if ha[name] != hb[name]]
    assert not differ, f"differ between two runs: {differ}"


def test_generated_logs_are_byte_identical(runs):
    from mcap.reader import make_reader

    from pipeline.experiments.generated import SIM_EPOCH_NS

    a, b, _ = runs
    _same_files(a / "datasets/generated/logs", b / "datasets/generated/logs", "*", 3)
    with open(a / "datasets/generated/logs/gen_interactions_000.mcap", "rb") as fh:
        reader = make_reader(fh)
        provenance = [m.metadata for m in reader.iter_metadata() if m.name == "rigtwin"]
        attachments = list(reader.iter_attachments())
    assert [set(m) for m in provenance] == [{"format_version", "rigtwin_version"}]  # no host, user, git, time
    assert [(at.create_time, at.log_time) for at in attachments] == [(SIM_EPOCH_NS, SIM_EPOCH_NS)]


def test_ingested_tables_are_byte_identical(runs):
    a, b, _ = runs
    _same_files(a / "datasets/interim", b / "datasets/interim", "*.parquet", 6)
    _same_files(a / "reports/metrics", b / "reports/metrics", "ingest.json", 1)
    for path in sorted((a / "datasets/interim").glob("*.parquet")):
        kv = pq.read_metadata(path).metadata
        assert set(kv) == {b"rigtwin.dataset", b"ARROW:schema"}, path.name  # nothing of the run itself
        (source,) = json.loads(kv[b"rigtwin.dataset"])["provenance"]["sources"]
        assert source["path"].startswith("datasets/"), source  # not where the checkout lies


def test_reconstructed_and_split_tables_are_byte_identical(runs):
    a, b, _ = runs
    _same_files(a / "datasets/states", b / "datasets/states", "*.parquet", 6)
    _same_files(a / "datasets", b / "datasets", "[gr]*/*.parquet", 6)  # generated/ and rig/ train, val, test
    _same_files(a / "datasets", b / "datasets", "manifest.json", 1)
    rec = [json.loads((root / "reports/metrics/reconstruct.json").read_text()) for root in (a, b)]
    assert [{k: v for k, v in r.items() if k not in TIMING} for r in rec] == [
        {k: v for k, v in rec[0].items() if k not in TIMING}] * 2


def test_a_second_recording_gives_the_same_tables_but_for_its_hash(runs):
    import polars as pl

    a, _, c = runs
    names = sorted(p.name for p in (c / "datasets/interim").glob("*.parquet"))
    assert names == sorted(p.name for p in (a / "datasets/interim").glob("raw.*.parquet")) and len(names) == 3
    for name in names:
        ta, tc = (pl.read_parquet(root / "datasets/interim" / name) for root in (a, c))
        assert ta.equals(tc), name  # same samples: the virtual rig is deterministic for a seed
        ma, mc = (json.loads(pq.read_metadata(root / "datasets/interim" / name).metadata[b"rigtwin.dataset"])
                  for root in (a, c))
        (sa,), (sc,) = ma["provenance"].pop("sources"), mc["provenance"].pop("sources")
        assert ma == mc, name
        assert (sa["name"], sa["path"]) == (sc["name"], sc["path"])
        log = c / sc["path"]
        assert sc["sha256"] == hashlib.sha256(log.read_bytes()).hexdigest()  # the file it came from


def _write(path: Path, *, reproducible: bool, pause_s: float = 0.0) -> bytes:
    import time

    from pipeline.logs.conventions import fixed_stream
    from pipeline.logs.writer import LogWriter

    layout = fixed_stream("rigtwin_msgs/msg/Angle", [("psi", "float64", "rad")])
    with LogWriter(path, flush_interval_s=0.01, reproducible=reproducible) as w:
        ch = w.add_fixed_stream("/rig/angle", layout)
        w.add_attachment("design.yaml", b"name: t\n", "application/yaml", log_time_ns=5)
        for k in range(200):
            w.write(ch, 1_000 + k, layout.encode(psi=0.01 * k))
            if k == 100:
                time.sleep(pause_s)  # the host clock moves on: a timer flush would cut a chunk here
    return path.read_bytes()


def test_a_reproducible_writer_ignores_the_host_clock(tmp_path):
    first = _write(tmp_path / "a.mcap", reproducible=True)
    assert _write(tmp_path / "b.mcap", reproducible=True, pause_s=0.1) == first
    # the default (a recording) keeps its host-clock provenance and flushes on the clock
    assert _write(tmp_path / "c.mcap", reproducible=False, pause_s=0.1) != _write(tmp_path / "d.mcap",
                                                                                  reproducible=False)


def test_a_reproducible_attachment_needs_its_log_time(tmp_path):
    from pipeline.errors import SchemaError
    from pipeline.logs.writer import LogWriter

    with LogWriter(tmp_path / "a.mcap", reproducible=True) as w, pytest.raises(SchemaError, match="log_time_ns"):
        w.add_attachment("design.yaml", b"x")


def test_source_paths_do_not_name_the_checkout(tmp_path, monkeypatch):
    from pipeline.datasets.dataset import source_path

    (tmp_path / "datasets").mkdir()
    monkeypatch.chdir(tmp_path)
    assert source_path(tmp_path / "datasets" / "x.mcap") == "datasets/x.mcap"
    assert source_path("datasets/x.mcap") == "datasets/x.mcap"
    outside = tmp_path.parent / "elsewhere" / "y.mcap"
    assert source_path(outside) == outside.as_posix()
