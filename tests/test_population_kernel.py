"""The compiled population kernel (pipeline/training/population_kernel.c, pipeline.training.native).

Reference: the PyTorch path of the same Population (``kernel="torch"``), which tests/test_training.py
checks against ``nn.Sequential`` + ``torch.optim.Adam`` one model at a time to 1e-6 in float64. The
kernel is float32 only, so the two agree to float32 rounding (a few 1e-7 after a few hundred
Adam steps on weights of order 0.1-1); where the kernel promises exact equality (thread count,
population vs alone, select) the tests compare bit for bit.

Every equivalence test runs once per target the kernel is built for: ``-march=native`` and, on
x86-64, the levels x86-64-v2 (SSE, 4 floats per vector), v3 (AVX2, 8) and v4 (AVX-512, 16) where
this CPU runs them, each built with ``-Werror``. An aarch64 build (NEON) is compiled with the
cross-compiler and run under qemu where both are installed (.ci/run installs them).
"""

from __future__ import annotations

import json
import logging
import os
import platform
import shutil
import stat
import subprocess
from pathlib import Path

import pytest
import torch
from helpers import CROSS_AARCH64, QEMU_AARCH64, build_c_program

from pipeline.errors import ConfigError
from pipeline.training import kernel_choice, native
from pipeline.training.errors import TrainingError
from pipeline.training.population import Population, fit_population, fit_single, resolve_kernel_name, with_ones
from pipeline.tuning.search import TuneParams

SPACE = {"layers": {1: [[4, 8]]}, "activations": ["sigmoid"], "epochs": {"min": 1, "max": 2, "step": 1},
         "datasets": {"a": ["x"]}}


LEVELS = ["native", "x86-64-v2", "x86-64-v3", "x86-64-v4"] if platform.machine() == "x86_64" else ["native"]
#: what each target's build says it is (population_kernel.c's target block)
TARGET_ISA = {"x86-64-v2": "SSE2, 4 floats per vector, gradient block 4x2",
              "x86-64-v3": "AVX2, 8 floats per vector, gradient block 4x2",
              "x86-64-v4": "AVX-512F, 16 floats per vector, gradient block 4x4"}
HERE = Path(__file__).parent


def _needs_compiler():
    if not native.native_available():
        pytest.skip(f"no working C compiler ({os.environ.get('CC', 'gcc')}): the compiled kernel cannot be built")


@pytest.fixture(scope="module", params=LEVELS)
def kernel(request):
    """The kernel built for one target with -Werror (skipped where this CPU cannot run it)."""
    _needs_compiler()
    if not native.target_runs_here(request.param):
        pytest.skip(f"this CPU cannot run code built for -march={request.param}")
    return native.population_kernel(request.param, werror=True)


@pytest.fixture(scope="module")
def default_kernel():
    _needs_compiler()
    return native.population_kernel()


def _data(n=300, n_in=3, n_out=2, seed=0, scale=1.0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, n_in, generator=g) * scale, torch.randn(n, n_out, generator=g)


def _pair(hidden, activation, kernel, **kw):
    seeds = list(range(1, len(hidden) + 1))
    return (Population(3, hidden, 2, activation, seeds=seeds, kernel="torch", **kw),
            Population(3, hidden, 2, activation, seeds=seeds, kernel=kernel, **kw))


@pytest.mark.parametrize("activation", ["sigmoid", "tanh"])
@pytest.mark.parametrize("hidden", [[[7], [13], [1]], [[9, 5], [6, 6], [12, 3]], [[10, 8, 3], [5, 5, 5]]],
                         ids=["depth1", "depth2", "depth3"])
def test_native_step_equals_the_torch_path(kernel, activation, hidden):
    x, y = _data()
    mask = (torch.rand(300, 2, generator=torch.Generator().manual_seed(5)) > 0.3).float()
    ref, fast = _pair(hidden, activation, kernel, lr=[1e-2, 3e-3, 1e-3][:len(hidden)])
    assert ref.native is None and fast.native is kernel
    # batch 64 on 300 samples: four full batches and a tail of 44 (not a multiple of the kernel's 32)
    h_ref = fit_population(ref, x, y, epochs=3, batch_size=64, seed=2, mask=mask)
    h_fast = fit_population(fast, x, y, epochs=3, batch_size=64, seed=2, mask=mask)
    assert float((ref.flat - fast.flat).abs().max()) < 2e-6
    assert float((ref.m - fast.m).abs().max()) < 2e-6 and float((ref.v - fast.v).abs().max()) < 1e-7
    for a, b in zip(h_ref, h_fast):
        assert a == pytest.approx(b, rel=1e-5, abs=1e-7)
    assert ref.step_count == fast.step_count == 15


def test_native_equals_the_plain_loop(kernel):
    """Against nn.Sequential + torch.optim.Adam one model at a time (float32, same data order)."""
    x, y = _data(400, n_in=3, n_out=2, seed=3)
    pop = Population(3, [[12], [5]], 2, "sigmoid", seeds=[4, 5], lr=1e-2, kernel=kernel)
    nets = [pop.extract(i) for i in range(2)]
    fit_population(pop, x, y, epochs=2, batch_size=32, seed=7)
    for i, net in enumerate(nets):
        fit_single(net, x, y, epochs=2, lr=1e-2, batch_size=32, seed=7)
        for a, b in zip(net.parameters(), pop.extract(i).parameters()):
            assert float((a - b).detach().abs().max()) < 2e-6


def test_saturated_units_and_tiny_batches(kernel):
    """Inputs x 1000 drive the sigmoids to 0/1 (the kernel's exp is clamped to [-87, 88]); batch 5."""
    x, y = _data(60, scale=1000.0)
    ref, fast = _pair([[6], [4]], "sigmoid", kernel, lr=1e-2)
    h_ref = fit_population(ref, x, y, epochs=2, batch_size=5, seed=1)
    h_fast = fit_population(fast, x, y, epochs=2, batch_size=5, seed=1)
    assert all(torch.isfinite(torch.tensor(h)).all() for h in h_fast) and bool(torch.isfinite(fast.flat).all())
    # saturated units amplify rounding (a derivative is 0 in one and 1e-8 in the other, and Adam
    # normalises it): the paths agree to 1e-3 here, against 24 steps x lr 1e-2 of possible movement
    assert float((ref.flat - fast.flat).abs().max()) < 1e-3
    assert h_fast[-1] == pytest.approx(h_ref[-1], rel=1e-3)


def test_threads_and_population_do_not_change_a_network(kernel):
    """Each network is computed alone, on its true widths: the thread count and the other
    (wider) networks of the population change no bit of its weights."""
    x, y = _data(500, seed=9)
    hidden = [[9, 4], [3, 2], [12, 7], [5, 5]]
    old = torch.get_num_threads()
    flats = []
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            pop = Population(3, hidden, 2, "tanh", seeds=[1, 2, 3, 4], lr=1e-2, kernel=kernel)
            fit_population(pop, x, y, epochs=2, batch_size=64, seed=3)
            flats.append(pop)
    finally:
        torch.set_num_threads(old)
    assert torch.equal(flats[0].flat, flats[1].flat)
    alone = Population(3, [hidden[1]], 2, "tanh", seeds=[2], lr=1e-2, kernel=kernel)
    fit_population(alone, x, y, epochs=2, batch_size=64, seed=3)
    for l in range(3):
        for a, b in zip(alone.layer(l, 0), flats[0].layer(l, 1)):
            assert torch.equal(a, b)


def test_padding_stays_zero_and_select_keeps_adam_state(kernel):
    x, y = _data(256, seed=4)
    hidden = [[10, 6], [4, 3], [7, 2]]
    pop = Population(3, hidden, 2, "sigmoid", seeds=[1, 2, 3], lr=1e-2, kernel=kernel)
    assert pop.mask is not None
    fit_population(pop, x, y, epochs=1, batch_size=64, seed=0)
    padded = pop.mask == 0
    for buf in (pop.flat, pop.m, pop.v):
        assert bool((buf[padded] == 0).all())  # never read, never written
    # select: the survivors go on exactly as if trained alone from the start
    gen = torch.Generator().manual_seed(11)
    orders = [torch.randperm(256, generator=gen) for _ in range(3)]
    pop = Population(3, hidden, 2, "sigmoid", seeds=[1, 2, 3], lr=1e-2, kernel=kernel)
    alone = Population(3, [hidden[2]], 2, "sigmoid", seeds=[3], lr=1e-2, kernel=kernel)
    xa = with_ones(x)
    for e, order in enumerate(orders):
        pop.fit_epoch(xa, y, order, 64, e + 1)
        alone.fit_epoch(xa, y, order, 64, e + 1)
        if e == 0:
            pop.select([2, 1])
    assert pop.widths == [(7, 2), (4, 3)] and pop.pad == [7, 3]
    for l in range(3):
        for a, b in zip(alone.layer(l, 0), pop.layer(l, 0)):
            assert torch.equal(a, b)


def test_train_step_routes_through_the_kernel(kernel):
    """The public one-batch step gives the torch path's losses and weights."""
    x, y = _data(40)
    ref, fast = _pair([[5], [8]], "tanh", kernel, lr=1e-2)
    xa, yt = with_ones(x), y.T.contiguous()
    for _ in range(3):
        la, lb = ref.train_step(xa, yt), fast.train_step(xa, yt)
        assert la.tolist() == pytest.approx(lb.tolist(), rel=1e-5)
    assert float((ref.flat - fast.flat).abs().max()) < 1e-6


def test_float64_inputs_are_converted_for_the_kernel(kernel):
    """The kernel reads raw float32 memory: float64 data handed to fit_epoch/train_step is converted."""
    x, y = _data(96)
    xa = with_ones(x)
    order = torch.randperm(96, generator=torch.Generator().manual_seed(1))
    a = Population(3, [[5], [3]], 2, seeds=[1, 2], lr=1e-2, kernel=kernel)
    b = Population(3, [[5], [3]], 2, seeds=[1, 2], lr=1e-2, kernel=kernel)
    a.fit_epoch(xa, y, order, 32, 1, torch.ones(96, 2))
    b.fit_epoch(xa.double(), y.double(), order, 32, 1, torch.ones(96, 2, dtype=torch.float64))
    assert torch.equal(a.flat, b.flat)
    la, lb = a.train_step(xa[:20], y[:20].T), b.train_step(xa[:20].double(), y[:20].T.double())
    assert torch.equal(la, lb) and torch.equal(a.flat, b.flat)


def test_non_finite_loss_is_reported_by_the_kernel_too(kernel):
    x, y = _data(16)
    pop = Population(3, [[4], [4]], 2, lr=[1e30, 1e-3], kernel=kernel)  # model 0's squared error overflows
    with pytest.raises(TrainingError, match=r"epoch 1: non-finite training loss for model\(s\) \[0\]$"):
        fit_population(pop, x, y, epochs=5, batch_size=4)


def test_kernel_choice(default_kernel, monkeypatch):
    with pytest.raises(ConfigError, match="kernel: expected one of"):
        Population(3, [[4]], 2, kernel="fast")
    with pytest.raises(ConfigError, match="float32 on the CPU, got torch.float64"):
        Population(3, [[4]], 2, dtype=torch.float64, kernel="native")
    assert Population(3, [[4]], 2, dtype=torch.float64).native is None  # auto: float64 runs torch
    assert Population(3, [[4] * 9], 2).native is None  # auto: deeper than the kernel's 8 layers runs torch
    with pytest.raises(ConfigError, match="up to 8 hidden layers, got 9"):
        Population(3, [[4] * 9], 2, kernel="native")
    assert resolve_kernel_name("auto") == kernel_choice.auto_choice().name  # measured (tests below)
    assert resolve_kernel_name("torch") == "torch"
    monkeypatch.setenv("RIGTWIN_POPULATION_KERNEL", "torch")
    assert resolve_kernel_name("auto") == "torch" and resolve_kernel_name("native") == "native"
    assert kernel_choice.auto_choice().reason == "RIGTWIN_POPULATION_KERNEL=torch"
    monkeypatch.setenv("RIGTWIN_POPULATION_KERNEL", "native")
    assert resolve_kernel_name("auto") == "native" and kernel_choice.auto_choice().native_ms is None
    with pytest.raises(ConfigError, match=r"tune.kernel: expected one of \['auto', 'native', 'torch'\], got 'gpu'"):
        TuneParams(space=SPACE, kernel="gpu")


@pytest.fixture
def fresh_build(tmp_path, monkeypatch):
    """An empty kernel cache and a cleared in-process cache (restored afterwards)."""
    monkeypatch.setenv("RIGTWIN_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("RIGTWIN_POPULATION_KERNEL", raising=False)
    kernel_choice.clear_cache()
    yield tmp_path
    kernel_choice.clear_cache()


def _fake_cc(folder: Path, body: str) -> Path:
    cc = folder / "cc"
    cc.write_text("#!/bin/sh\n" + body)
    cc.chmod(cc.stat().st_mode | stat.S_IEXEC)
    return cc


def test_a_missing_compiler_is_named_and_auto_falls_back(fresh_build, monkeypatch):
    monkeypatch.setenv("CC", str(fresh_build / "no-such-cc"))
    with pytest.raises(TrainingError, match="the C compiler '.*no-such-cc' is not usable"):
        native.population_kernel()
    assert not native.native_available()
    assert Population(3, [[4]], 2).native is None  # auto: the torch path
    with pytest.raises(TrainingError, match="not usable"):
        Population(3, [[4]], 2, kernel="native")


def test_a_failed_build_shows_the_compiler_output(fresh_build, monkeypatch):
    cc = _fake_cc(fresh_build, "case \"$1\" in --version) echo fakecc 1.0;; -march=*) echo '#define X 1';;\n"
                               "*) echo 'population_kernel.c:1: error: boom' >&2; exit 3;; esac\n")
    monkeypatch.setenv("CC", str(cc))
    with pytest.raises(TrainingError, match=r"(?s)failed building population_kernel.c \(exit 3\).*error: boom"):
        native.population_kernel()
    assert list((fresh_build / "cache").glob("*")) == []  # no half-written library left


def test_the_build_is_cached_by_source_and_target(default_kernel, fresh_build):
    k = native.population_kernel()
    assert k.path.parent == fresh_build / "cache" and k.path.name == default_kernel.path.name  # same key, new folder
    assert native.population_kernel() is k
    assert json.loads(k.path.with_suffix(".build.json").read_text())["warnings"] == ""
    kernel_choice.clear_cache()
    again = native.population_kernel()  # a new process's view: loaded from the cache, not rebuilt
    assert again is not k and again.path == k.path and again.isa == k.isa
    if platform.machine() == "x86_64" and native.target_runs_here("x86-64-v3"):
        assert native.population_kernel("x86-64-v3").path != k.path  # another target, another build



# --- targets --------------------------------------------------------------------------------

def test_each_build_says_what_it_targets(kernel):
    """The vector width follows the target's registers; the build is warning-free (-Werror)."""
    assert kernel.warnings == ""
    if kernel.march in TARGET_ISA:
        assert kernel.isa == TARGET_ISA[kernel.march]
    assert kernel.vector_floats == int(kernel.isa.split(", ")[1].split()[0])
    assert kernel.vector_floats in (4, 8, 16)


def test_a_target_this_cpu_cannot_run_is_refused(fresh_build, monkeypatch):
    """The target's instruction-set macros must be a subset of -march=native's (else SIGILL later)."""
    cc = _fake_cc(fresh_build, "case \"$1\" in --version) echo fakecc 1.0;;\n"
                               "-march=native) echo '#define __SSE2__ 1'; echo '#define __znver9__ 1';;\n"
                               "-march=*) echo '#define __SSE2__ 1'; echo '#define __AVX2__ 1'; echo '#define __FMA__ 1';;\n"
                               "*) exit 9;; esac\n")
    monkeypatch.setenv("CC", str(cc))
    assert native.target_runs_here("native") and not native.target_runs_here("x86-64-v3")
    with pytest.raises(TrainingError, match=r"cannot run code built for -march=x86-64-v3 \(it lacks AVX2, FMA\)"):
        native.population_kernel("x86-64-v3")
    monkeypatch.setenv("RIGTWIN_KERNEL_MARCH", "x86-64-v3")  # the default target follows the variable
    assert native.default_march() == "x86-64-v3" and not native.native_available()
    assert list((fresh_build / "cache").glob("*")) == []


@pytest.mark.skipif(shutil.which("gcc") is None, reason="no gcc")
def test_compiler_warnings_are_logged_and_fatal_under_werror(fresh_build, monkeypatch, caplog):
    """A compiler that warns: the warning is logged (also when the build comes from the cache) and
    kept beside the library; with werror=True (-Werror) the same build fails with the message."""
    cc = _fake_cc(fresh_build, "case \"$1\" in --version|-march=*) exec gcc \"$@\";; esac\n"
                               "echo 'population_kernel.c:1:1: warning: something odd [-Wodd]' >&2\n"
                               "for a in \"$@\"; do [ \"$a\" = -Werror ] && { echo 'population_kernel.c:1:1: error: "
                               "something odd [-Werror=odd]' >&2; exit 1; }; done\nexec gcc \"$@\"\n")
    monkeypatch.setenv("CC", str(cc))
    with caplog.at_level(logging.WARNING, logger="pipeline.training.native"):
        k = native.population_kernel()
    assert "something odd [-Wodd]" in k.warnings
    assert any("warned building population_kernel.c" in r.getMessage() and "-Wodd" in r.getMessage()
               for r in caplog.records)
    assert "-Wodd" in json.loads(k.path.with_suffix(".build.json").read_text())["warnings"]
    caplog.clear()
    native.clear_cache()
    with caplog.at_level(logging.WARNING, logger="pipeline.training.native"):
        assert native.population_kernel().path == k.path  # from the cache, warned again
    assert any("-Wodd" in r.getMessage() for r in caplog.records)
    with pytest.raises(TrainingError, match=r"(?s)failed building population_kernel.c \(exit 1\).*-Werror=odd"):
        native.population_kernel(werror=True)


def _harness(cc: str, out: Path, *flags: str) -> Path:
    return build_c_program(cc, out, [HERE / "kernel_harness.c", Path(native.__file__).with_name("population_kernel.c")],
                           *flags)


def _numbers(text: str) -> tuple[str, list[float]]:
    lines = text.strip().splitlines()
    return lines[0], [float(v) for line in lines[1:] for v in line.split()[1:]]


@pytest.mark.skipif(CROSS_AARCH64 is None or QEMU_AARCH64 is None, reason="no aarch64 cross-compiler or qemu-aarch64 "
                                                          "(Debian: gcc-aarch64-linux-gnu, qemu-user)")
def test_the_aarch64_build_runs_neon_and_agrees(tmp_path, default_kernel):
    """The kernel compiles for aarch64 with -Werror (NEON, 4 floats per vector) and, run under
    qemu, its 40 steps give this machine's build's losses and weights to float32 rounding."""
    arm = _harness(CROSS_AARCH64, tmp_path / "harness-arm", "-march=armv8-a", "-static")
    here = _harness("gcc", tmp_path / "harness-here", "-march=native")
    info_arm, arm_values = _numbers(subprocess.run([QEMU_AARCH64, str(arm)], capture_output=True, text=True, check=True,
                                                   timeout=120).stdout)
    info_here, here_values = _numbers(subprocess.run([str(here)], capture_output=True, text=True, check=True,
                                                     timeout=60).stdout)
    assert info_arm == "NEON, 4 floats per vector, gradient block 4x4"
    assert info_here == default_kernel.isa
    assert len(arm_values) == len(here_values) == 40 * 3 + 2
    assert arm_values == pytest.approx(here_values, rel=1e-5)
    assert len(set(arm_values[:120])) > 100  # the losses move (a stuck kernel would repeat them)


# --- auto: decided by measurement -------------------------------------------------------------

def test_decide_takes_the_faster():
    assert kernel_choice.decide(2.9, 6.5) == "native"
    assert kernel_choice.decide(75.8, 16.9) == "torch"  # issue 12's AVX2 machine before the fix
    assert kernel_choice.decide(3.0, 3.0) == "native"


def test_auto_measures_once_and_keeps_the_choice(default_kernel, fresh_build, caplog):
    with caplog.at_level(logging.INFO, logger="pipeline.training.kernel_choice"):
        first = kernel_choice.auto_choice()
    assert first.reason == "measured" and first.isa == default_kernel.isa and first.march == "native"
    assert first.native_ms > 0 and first.torch_ms > 0
    assert first.name == kernel_choice.decide(first.native_ms, first.torch_ms)
    assert any(f"auto chose {first.name}" in r.getMessage() and "torch" in r.getMessage() for r in caplog.records)
    stored = json.loads(native.population_kernel().path.with_suffix(".choice.json").read_text())
    assert stored["name"] == first.name and stored["torch"] == torch.__version__
    assert kernel_choice.auto_choice() is first  # once per process
    kernel_choice.clear_cache()
    again = kernel_choice.auto_choice()  # another process: read back, not measured
    assert again.reason == "cached measurement" and (again.native_ms, again.torch_ms) == (first.native_ms,
                                                                                          first.torch_ms)
    described = kernel_choice.describe(again.name, "auto")
    assert described == {"requested": "auto"} | again.as_json() | {"summary": described["summary"]}
    assert described["summary"] == (f"{again.name} ({again.isa}; auto, cached measurement: native "
                                    f"{again.native_ms:.2f} vs torch {again.torch_ms:.2f} ms per network-epoch)")


def _store(path: Path, **over) -> None:
    rec = {"name": "torch", "native_ms": 75.8, "torch_ms": 16.9, "isa": "x", "march": "native",
           "torch": torch.__version__, "probe": kernel_choice.PROBE} | over
    path.write_text(json.dumps(rec))


def test_auto_follows_the_measurement(default_kernel, fresh_build):
    """Where the torch path measured faster, auto runs it (and says so); a record from another
    PyTorch or a damaged one is measured again."""
    choice_file = native.population_kernel().path.with_suffix(".choice.json")
    _store(choice_file)
    kernel_choice.clear_cache()
    assert resolve_kernel_name("auto") == "torch" and Population(3, [[4]], 2).native is None
    assert Population(3, [[4]], 2, kernel="native").native is not None  # asked for by name: still the kernel
    d = kernel_choice.describe("torch", "auto")
    assert d["name"] == "torch" and d["native_ms"] == 75.8 and d["torch_ms"] == 16.9
    assert d["isa"] == default_kernel.isa and d["reason"] == "cached measurement"
    assert kernel_choice.describe("torch", "torch")["reason"] == "tune.kernel: torch"
    assert kernel_choice.describe("native", "native")["isa"] == default_kernel.isa
    for stale in ({"torch": "0.0.1"}, {"probe": {"networks": 1}}, {"native_ms": "fast"}):
        _store(choice_file, **stale)
        kernel_choice.clear_cache()
        assert kernel_choice.auto_choice().reason == "measured"
    choice_file.write_text("{not json")
    kernel_choice.clear_cache()
    assert kernel_choice.auto_choice().reason == "measured"
    assert json.loads(choice_file.read_text())["probe"] == kernel_choice.PROBE  # repaired
