"""Shared fixtures. Data folders: tests/fixtures (shipped), RIGTWIN_DATA (large reference data)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

FIXTURES = Path(__file__).parent / "fixtures"
REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def fixtures() -> Path:
    return FIXTURES


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """The large reference data folder, ``$RIGTWIN_DATA`` (no default); tests skip when it is unset or absent."""
    value = os.environ.get("RIGTWIN_DATA")
    if not value:
        pytest.skip("no reference data folder: set RIGTWIN_DATA (README, Reference data)")
    path = Path(value)
    if not path.is_dir():
        pytest.skip(f"reference data folder {path} (RIGTWIN_DATA) is absent")
    return path


@pytest.fixture(scope="session", autouse=True)
def _repository_files_untouched():
    """No test may edit the project's own pipeline files (dvclive, for one, edits dvc.yaml
    unless told not to)."""
    import hashlib

    files = [REPO / name for name in ("dvc.yaml", "params.yaml", "dvc.lock")]
    before = {p: hashlib.sha256(p.read_bytes()).hexdigest() for p in files if p.exists()}
    yield
    changed = [p.name for p, h in before.items() if hashlib.sha256(p.read_bytes()).hexdigest() != h]
    assert not changed, f"the test run modified {changed}"


DASK = Path(sys.executable).parent / "dask"


@pytest.fixture(scope="session")
def dask_cluster(tmp_path_factory):
    """A `dask scheduler` and two `dask worker` processes on loopback; yields the address."""
    pytest.importorskip("distributed")
    from distributed import Client

    folder = tmp_path_factory.mktemp("dask")
    sched_file = folder / "scheduler.json"
    procs = []
    try:
        procs.append(subprocess.Popen([str(DASK), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                       "--scheduler-file", str(sched_file), "--no-dashboard",
                                       "--dashboard-address", "127.0.0.1:0"],
                                      cwd=folder, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                      start_new_session=True))
        deadline = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            assert procs[0].poll() is None, "the dask scheduler exited"
            assert time.monotonic() < deadline, "no scheduler file after 60 s"
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen([str(DASK), "worker", "--scheduler-file", str(sched_file), "--nthreads",
                                           "1", "--no-dashboard"], cwd=folder,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True))
        with Client(address, set_as_default=False) as client:
            client.wait_for_workers(2, timeout=60)
        yield address
    finally:  # workers first (SIGTERM: the nanny stops its worker process), then the scheduler
        for group in (procs[1:], procs[:1]):
            for p in group:
                p.terminate()
            for p in group:
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    os.killpg(p.pid, signal.SIGKILL)
                    p.wait()
