"""The compiled population kernel (pipeline/training/population_kernel.c, pipeline.training.native).

Reference: the PyTorch path of the same Population (``kernel="torch"``), which tests/test_training.py
checks against ``nn.Sequential`` + ``torch.optim.Adam`` one model at a time to 1e-6 in float64. The
kernel is float32 only, so the two agree to float32 rounding (a few 1e-7 after a few hundred
Adam steps on weights of order 0.1-1); where the kernel promises exact equality (thread count,
population vs alone, select) the tests compare bit for bit.
"""

from __future__ import annotations

import os
import stat

import pytest
import torch

from pipeline.errors import ConfigError
from pipeline.training import native
from pipeline.training.errors import TrainingError
from pipeline.training.population import Population, fit_population, fit_single, resolve_kernel_name, with_ones
from pipeline.tuning.search import TuneParams

SPACE = {"layers": {1: [[4, 8]]}, "activations": ["sigmoid"], "epochs": {"min": 1, "max": 2, "step": 1},
         "datasets": {"a": ["x"]}}


@pytest.fixture(scope="module")
def kernel():
    if not native.native_available():
        pytest.skip(f"no working C compiler ({os.environ.get('CC', 'gcc')}): the compiled kernel cannot be built")
    return native.population_kernel()


def _data(n=300, n_in=3, n_out=2, seed=0, scale=1.0):
    g = torch.Generator().manual_seed(seed)
    return torch.randn(n, n_in, generator=g) * scale, torch.randn(n, n_out, generator=g)


def _pair(hidden, activation, **kw):
    seeds = list(range(1, len(hidden) + 1))
    return (Population(3, hidden, 2, activation, seeds=seeds, kernel="torch", **kw),
            Population(3, hidden, 2, activation, seeds=seeds, kernel="native", **kw))


@pytest.mark.parametrize("activation", ["sigmoid", "tanh"])
@pytest.mark.parametrize("hidden", [[[7], [13], [1]], [[9, 5], [6, 6], [12, 3]], [[10, 8, 3], [5, 5, 5]]],
                         ids=["depth1", "depth2", "depth3"])
def test_native_step_equals_the_torch_path(kernel, activation, hidden):
    x, y = _data()
    mask = (torch.rand(300, 2, generator=torch.Generator().manual_seed(5)) > 0.3).float()
    ref, fast = _pair(hidden, activation, lr=[1e-2, 3e-3, 1e-3][:len(hidden)])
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
    pop = Population(3, [[12], [5]], 2, "sigmoid", seeds=[4, 5], lr=1e-2, kernel="native")
    nets = [pop.extract(i) for i in range(2)]
    fit_population(pop, x, y, epochs=2, batch_size=32, seed=7)
    for i, net in enumerate(nets):
        fit_single(net, x, y, epochs=2, lr=1e-2, batch_size=32, seed=7)
        for a, b in zip(net.parameters(), pop.extract(i).parameters()):
            assert float((a - b).detach().abs().max()) < 2e-6


def test_saturated_units_and_tiny_batches(kernel):
    """Inputs x 1000 drive the sigmoids to 0/1 (the kernel's exp is clamped to [-87, 88]); batch 5."""
    x, y = _data(60, scale=1000.0)
    ref, fast = _pair([[6], [4]], "sigmoid", lr=1e-2)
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
            pop = Population(3, hidden, 2, "tanh", seeds=[1, 2, 3, 4], lr=1e-2, kernel="native")
            fit_population(pop, x, y, epochs=2, batch_size=64, seed=3)
            flats.append(pop)
    finally:
        torch.set_num_threads(old)
    assert torch.equal(flats[0].flat, flats[1].flat)
    alone = Population(3, [hidden[1]], 2, "tanh", seeds=[2], lr=1e-2, kernel="native")
    fit_population(alone, x, y, epochs=2, batch_size=64, seed=3)
    for l in range(3):
        for a, b in zip(alone.layer(l, 0), flats[0].layer(l, 1)):
            assert torch.equal(a, b)


def test_padding_stays_zero_and_select_keeps_adam_state(kernel):
    x, y = _data(256, seed=4)
    hidden = [[10, 6], [4, 3], [7, 2]]
    pop = Population(3, hidden, 2, "sigmoid", seeds=[1, 2, 3], lr=1e-2, kernel="native")
    assert pop.mask is not None
    fit_population(pop, x, y, epochs=1, batch_size=64, seed=0)
    padded = pop.mask == 0
    for buf in (pop.flat, pop.m, pop.v):
        assert bool((buf[padded] == 0).all())  # never read, never written
    # select: the survivors go on exactly as if trained alone from the start
    gen = torch.Generator().manual_seed(11)
    orders = [torch.randperm(256, generator=gen) for _ in range(3)]
    pop = Population(3, hidden, 2, "sigmoid", seeds=[1, 2, 3], lr=1e-2, kernel="native")
    alone = Population(3, [hidden[2]], 2, "sigmoid", seeds=[3], lr=1e-2, kernel="native")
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
    ref, fast = _pair([[5], [8]], "tanh", lr=1e-2)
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
    a = Population(3, [[5], [3]], 2, seeds=[1, 2], lr=1e-2, kernel="native")
    b = Population(3, [[5], [3]], 2, seeds=[1, 2], lr=1e-2, kernel="native")
    a.fit_epoch(xa, y, order, 32, 1, torch.ones(96, 2))
    b.fit_epoch(xa.double(), y.double(), order, 32, 1, torch.ones(96, 2, dtype=torch.float64))
    assert torch.equal(a.flat, b.flat)
    la, lb = a.train_step(xa[:20], y[:20].T), b.train_step(xa[:20].double(), y[:20].T.double())
    assert torch.equal(la, lb) and torch.equal(a.flat, b.flat)


def test_non_finite_loss_is_reported_by_the_kernel_too(kernel):
    x, y = _data(16)
    pop = Population(3, [[4], [4]], 2, lr=[1e30, 1e-3], kernel="native")  # model 0's squared error overflows
    with pytest.raises(TrainingError, match=r"epoch 1: non-finite training loss for model\(s\) \[0\]$"):
        fit_population(pop, x, y, epochs=5, batch_size=4)


def test_kernel_choice(kernel, monkeypatch):
    with pytest.raises(ConfigError, match="kernel: expected one of"):
        Population(3, [[4]], 2, kernel="fast")
    with pytest.raises(ConfigError, match="float32 on the CPU, got torch.float64"):
        Population(3, [[4]], 2, dtype=torch.float64, kernel="native")
    assert Population(3, [[4]], 2, dtype=torch.float64).native is None  # auto: float64 runs torch
    assert Population(3, [[4] * 9], 2).native is None  # auto: deeper than the kernel's 8 layers runs torch
    with pytest.raises(ConfigError, match="up to 8 hidden layers, got 9"):
        Population(3, [[4] * 9], 2, kernel="native")
    assert resolve_kernel_name("auto") == "native" and resolve_kernel_name("torch") == "torch"
    monkeypatch.setenv("RIGTWIN_POPULATION_KERNEL", "torch")
    assert resolve_kernel_name("auto") == "torch" and resolve_kernel_name("native") == "native"
    with pytest.raises(ConfigError, match="tune.kernel: expected 'auto', 'native' or 'torch', got 'gpu'"):
        TuneParams(space=SPACE, kernel="gpu")


@pytest.fixture
def fresh_build(tmp_path, monkeypatch):
    """An empty kernel cache and a cleared in-process cache (restored afterwards)."""
    monkeypatch.setenv("RIGTWIN_CACHE_DIR", str(tmp_path / "cache"))
    native.population_kernel.cache_clear()
    yield tmp_path
    native.population_kernel.cache_clear()


def test_a_missing_compiler_is_named_and_auto_falls_back(fresh_build, monkeypatch):
    monkeypatch.setenv("CC", str(fresh_build / "no-such-cc"))
    with pytest.raises(TrainingError, match="the C compiler '.*no-such-cc' is not usable"):
        native.population_kernel()
    assert not native.native_available()
    assert Population(3, [[4]], 2).native is None  # auto: the torch path
    with pytest.raises(TrainingError, match="not usable"):
        Population(3, [[4]], 2, kernel="native")


def test_a_failed_build_shows_the_compiler_output(fresh_build, monkeypatch):
    cc = fresh_build / "cc"
    cc.write_text("#!/bin/sh\ncase \"$1\" in --version) echo fakecc 1.0;; -march=native) echo '#define X 1';;\n"
                  "*) echo 'population_kernel.c:1: error: boom' >&2; exit 3;; esac\n")
    cc.chmod(cc.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("CC", str(cc))
    with pytest.raises(TrainingError, match=r"(?s)failed building population_kernel.c \(exit 3\).*error: boom"):
        native.population_kernel()
    assert list((fresh_build / "cache").glob("*")) == []  # no half-written library left


def test_the_build_is_cached_by_source_and_target(kernel, fresh_build):
    k = native.population_kernel()
    assert k.path.parent == fresh_build / "cache" and k.path.name == kernel.path.name  # same key, new folder
    assert native.population_kernel() is k
