"""``rigtwin control``: a designed controller on the (virtual) rig over the real serial protocol,
host in the loop, recorded to MCAP (pipeline.control.on_rig; docs/reference.md)."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys

import pytest

from pipeline.control.design import design_controllers
from pipeline.control.model import GrayBoxControlModel
from pipeline.control.params import DesignParams
from pipeline.identification.graybox import FORMAT, GRAYBOX_FILE
from pipeline.logs.info import log_info
from pipeline.plants.ce150 import CE150Params
from pipeline.rig.process import sim_rig

pytestmark = pytest.mark.slow


def _cli(*args: str):
    return subprocess.run([sys.executable, "-m", "pipeline.cli", "control", *args], capture_output=True, text=True,
                          timeout=300)


@pytest.fixture
def designed(tmp_path):
    """An accepted LQI design from the datasheet gray box, and that gray box's folder."""
    folder = tmp_path / "graybox"
    folder.mkdir()
    (folder / GRAYBOX_FILE).write_text(json.dumps({"format": FORMAT, "model": "ce150_nominal",
                                                   "parameters": dataclasses.asdict(CE150Params())}))
    docs = design_controllers(GrayBoxControlModel(CE150Params(), substeps=2), DesignParams(grid=(-0.3, 0.0, 0.3)),
                              "gray_box")
    for name, doc in docs.items():
        (tmp_path / f"{name}.json").write_text(json.dumps(doc))
    assert docs["lqi"]["status"] == "accepted"
    return tmp_path, folder


def _figures(name: str, stdout: str):
    """``rigtwin control``'s summary line: MSE psi, phi, V_E(du_m), V_E(du_t), late samples."""
    return re.search(rf"{name}: MSE psi (\S+) phi (\S+) rad\^2, V_E\(du\) (\S+) / (\S+), .* (\d+) late samples", stdout)


def test_control_runs_a_design_on_the_virtual_rig_and_records_it(designed, tmp_path):
    root, folder = designed
    with sim_rig(0, None, speed=0.0, link_dir=tmp_path) as port:
        out = tmp_path / "lqi.mcap"
        r = _cli("--port", port, "--design", str(root / "lqi.json"), "--model", str(folder), "-o", str(out),
                 "--duration", "3", "--settle", "1")
        assert r.returncode == 0, r.stderr
        m = _figures("lqi", r.stdout)
        assert m, r.stdout
        assert all(float(v) >= 0 for v in m.groups()[:4]) and int(m.group(5)) == 0  # lockstep: never late
        info = log_info(out, check=True)
        topics = {c["topic"] for c in info["channels"]}
        assert "/rig/input" in topics and not info["problems"], info
        assert "running lqi (designed from the gray box)" in r.stderr
        # the same output again is refused (nothing overwritten without --force)
        again = _cli("--port", port, "--design", str(root / "lqi.json"), "--model", str(folder), "-o", str(out),
                     "--duration", "3", "--settle", "1")
        assert again.returncode == 2 and "exists" in again.stderr and len(again.stderr.strip().splitlines()) == 1


def test_control_runs_the_mpc_in_real_time(designed, tmp_path):
    """At --speed 1 the rig samples on its own clock: the run completes and reports its late samples."""
    root, folder = designed
    with sim_rig(0, None, speed=1.0, link_dir=tmp_path) as port:
        out = tmp_path / "mpc.mcap"
        r = _cli("--port", port, "--design", str(root / "mpc.json"), "--model", str(folder), "-o", str(out),
                 "--duration", "1", "--settle", "0.5")
        assert r.returncode == 0, r.stderr
        m = _figures("mpc", r.stdout)
        assert m, r.stdout
        assert 0 <= int(m.group(5)) <= 30                   # counted, out of the run's 30 samples
        assert not log_info(out, check=True)["problems"]


@pytest.mark.parametrize("change, pattern", [
    ({"status": "refused", "reason": "lqi: operating point psi = 0: ..."}, r"status: expected an accepted design"),
    ({"format": "something/1"}, r"format: expected a design of the design stage"),
    ({"source": "black_box"}, r"a gray-box folder, but the design was made from the black box"),
])
def test_control_refuses_bad_designs_in_one_line(designed, tmp_path, change, pattern):
    root, folder = designed
    doc = json.loads((root / "lqi.json").read_text()) | change
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    out = tmp_path / "x.mcap"
    r = _cli("--port", str(tmp_path / "no-such-port"), "--design", str(bad), "--model", str(folder), "-o", str(out))
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and re.search(pattern, lines[0]), r.stderr
    assert not out.exists() and not out.with_name(out.name + ".part").exists()


def test_control_checks_its_options(designed, tmp_path):
    root, folder = designed
    r = _cli("--port", "x", "--design", str(root / "lqi.json"), "--model", str(folder), "-o", str(tmp_path / "x.mcap"),
             "--duration", "0")
    assert r.returncode == 2 and "--duration: expected a number of seconds in [1, 3600], got 0.0" in r.stderr
