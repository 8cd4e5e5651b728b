"""pipeline.flight.kernel: the flight recurrence's loops compiled from recurrence.c (gcc), against the
numpy loops of pipeline.flight.bptt on the same arrays, how $RIGTWIN_FLIGHT_KERNEL chooses, a build with
-Werror, and an aarch64 build run under qemu against this machine's (tests/flight_kernel_harness.c).
(tests/test_flight_bptt.py runs every gradient check with both loops.)"""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch
from helpers import CROSS_AARCH64, QEMU_AARCH64, build_c_program
from test_flight_bptt import STRUCTURES, _network, _records, use_loops

from pipeline.cbuild import shared_library
from pipeline.errors import ConfigError
from pipeline.flight import bptt, kernel
from pipeline.flight import fit as F


@pytest.fixture
def compiled(monkeypatch):
    return use_loops(monkeypatch, "native")


@pytest.fixture(autouse=True)
def _forget_the_choice():
    kernel.loops.cache_clear()
    yield
    kernel.loops.cache_clear()


def _recurrence_arrays(family, structure, lens, members=2):
    train = _records(lens)
    models = [_network(family, structure, train, seed=s) for s in range(1, members + 1)]
    un, yn = bptt.normalised(models[0], F._tensors(train))[0]
    with torch.no_grad():
        return bptt._stacked([bptt._recurrence(m, un, yn, 3) for m in models]), models[0].activation, models[0].ny


ONE_LAYER = [s for s in STRUCTURES if s[0] == "mnn" or len(s[1]["hidden"]) == 1]   # what recurrence.c takes


@pytest.mark.parametrize("family, structure", ONE_LAYER, ids=[f"{f}-{i}" for i, (f, _) in enumerate(ONE_LAYER)])
def test_the_compiled_loops_are_numpys_to_rounding(family, structure, compiled, monkeypatch):
    """recurrence.c against the numpy loops it replaces, on the same arrays: two members, two records
    (the MNN's input enters at every step, the Narendra network's output bias once)."""
    r, act, ny = _recurrence_arrays(family, structure, [30, 30])
    got_X, got_acts = bptt._forward(r, act)
    g_out = np.random.default_rng(5).normal(size=(*got_X.shape[:2], got_X.shape[2] - 1, ny))
    got_g = bptt._adjoint(r, act, got_X, got_acts, g_out)
    monkeypatch.setenv(kernel.ENV, "numpy")                    # the same arrays through numpy's loops
    kernel.loops.cache_clear()
    assert kernel.loops() is None
    want_X, want_acts = bptt._forward(r, act)
    want_g = bptt._adjoint(r, act, want_X, want_acts, g_out)
    # to rounding: within 1e-12 of each array's largest value (the products sum in another order)
    close = lambda got, want: np.abs(got - want).max() <= 1e-12 * np.abs(want).max()   # noqa: E731
    assert np.abs(want_X).max() > 0.1 and close(got_X, want_X) and close(got_acts[0], want_acts[0])
    for name in ("pre", "x0", "P", "A", "C", "U"):
        assert np.abs(want_g[name]).max() > 0, name
        assert close(got_g[name], want_g[name]), name


def test_the_kernel_choice_is_checked_and_falls_back_with_a_warning(monkeypatch, caplog):
    monkeypatch.setenv(kernel.ENV, "fortran")
    kernel.loops.cache_clear()
    with pytest.raises(ConfigError, match=r"RIGTWIN_FLIGHT_KERNEL: expected auto, native or numpy, got 'fortran'"):
        kernel.loops()
    monkeypatch.setenv("CC", "/nonexistent/cc")                # a compiler that is not there
    monkeypatch.setenv("RIGTWIN_CACHE_DIR", str(Path(__file__).parent / "no-such-cache"))
    monkeypatch.setenv(kernel.ENV, "native")
    kernel.loops.cache_clear()
    with pytest.raises(kernel.FlightKernelError, match=r"the C compiler '/nonexistent/cc' is not usable"):
        kernel.loops()
    monkeypatch.setenv(kernel.ENV, "auto")
    kernel.loops.cache_clear()
    with caplog.at_level("WARNING", logger="pipeline.flight.kernel"):
        assert kernel.loops() is None                            # numpy's loops, said once
    assert "training with numpy's" in caplog.text and "/nonexistent/cc" in caplog.text
    assert not (Path(__file__).parent / "no-such-cache").exists()


def test_the_source_builds_without_a_warning(compiled, tmp_path, monkeypatch):
    monkeypatch.setenv("RIGTWIN_CACHE_DIR", str(tmp_path))
    path = shared_library("flight_recurrence", [kernel.SOURCE], kernel.FLAGS, error=kernel.FlightKernelError,
                          werror=True)
    assert path.parent == tmp_path and path.is_file()


HARNESS = Path(__file__).with_name("flight_kernel_harness.c")


def _harness(cc: str, out: Path, *flags: str) -> Path:
    return build_c_program(cc, out, [HARNESS, kernel.SOURCE], *flags)


@pytest.mark.skipif(CROSS_AARCH64 is None or QEMU_AARCH64 is None or shutil.which("gcc") is None,
                    reason="no gcc, aarch64 cross-compiler or qemu-aarch64 (Debian: gcc-aarch64-linux-gnu, qemu-user)")
@pytest.mark.parametrize("code", [1, 2], ids=["sigmoid", "tanh"])
def test_the_aarch64_build_runs_and_agrees(tmp_path, code):
    """recurrence.c compiled for aarch64 with -Werror and run under qemu gives this machine's build's
    free run, deltas and adjoint (1808 numbers of the harness's fixed arrays) to rounding."""
    arm = _harness(CROSS_AARCH64, tmp_path / "arm", "-march=armv8-a", "-static")
    here = _harness("gcc", tmp_path / "here", "-march=native")
    got = np.array(subprocess.run([QEMU_AARCH64, str(arm), str(code)], capture_output=True, text=True, check=True,
                                  timeout=120).stdout.split(), dtype=float)
    want = np.array(subprocess.run([str(here), str(code)], capture_output=True, text=True, check=True,
                                   timeout=60).stdout.split(), dtype=float)
    assert len(got) == len(want) == 2 * 2 * 41 * 6 + 2 * 2 * 40 * 5 + 2 * 2 * 6
    assert len(np.unique(want)) > 1500                          # the numbers move: a stuck loop would repeat them
    assert np.abs(got - want).max() <= 1e-12 * np.abs(want).max()


def test_a_shape_wider_than_the_c_code_takes_is_left_to_numpy(compiled):
    """recurrence.c refuses a state wider than its MAXDIM (256) before writing; the bindings say None and
    bptt runs numpy's loops."""
    K, B, M, H, nx = 1, 1, 3, 2, 257
    z = np.zeros
    assert compiled.forward(z((K, B, M, H)), z((K, B, nx)), z((K, nx, H)), z((K, nx, nx)), z((K, H, nx)),
                            z((K, nx)), "tanh") is None
    assert compiled.adjoint(z((K, B, M, H)), z((K, B, M, 2)), z((K, nx, H)), z((K, nx, nx)), z((K, H, nx)),
                            "tanh") is None
    assert compiled.forward(z((K, B, M, H)), z((K, B, 4)), z((K, 4, H)), z((K, 4, 4)), z((K, H, 4)),
                            z((K, 4)), "tanh") is not None
