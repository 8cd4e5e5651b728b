"""pipeline.flight.bptt: the flight networks' free run and its hand-written back-propagation through
time against autograd through the families' ``step`` (the models' definition), for every structure
the module accepts."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.flight import bptt, kernel
from pipeline.flight import fit as F

NAMES = {"inputs": ["u"], "outputs": ["a", "b"]}

STRUCTURES = [
    ("narx", {"n_u_past": 2, "n_y_past": 4, "hidden": [20], "activation": "sigmoid", "increment": True}),
    ("narx", {"n_u_past": 2, "n_y_past": 4, "hidden": [20], "activation": "sigmoid"}),
    ("narx", {"n_u_past": 0, "n_y_past": 1, "hidden": [5, 3], "activation": "tanh"}),
    ("narx", {"n_u_past": 1, "n_y_past": 2, "hidden": [6, 4, 3], "activation": "sigmoid", "increment": True}),
    ("mnn", {"hidden": 10, "n_out_memory": 2, "activation": "sigmoid", "increment": True}),
    ("mnn", {"hidden": 10, "n_out_memory": 2, "activation": "sigmoid"}),
    ("mnn", {"hidden": 4, "n_out_memory": 0, "activation": "tanh"}),
    ("mnn", {"hidden": 4, "n_out_memory": 3, "activation": "tanh", "increment": True}),
]


def use_loops(monkeypatch, choice: str):
    """The loops ``$RIGTWIN_FLIGHT_KERNEL=choice`` gives (``None``: numpy's), chosen afresh; the test is
    skipped where the compiled ones cannot be built."""
    monkeypatch.setenv(kernel.ENV, choice)
    kernel.loops.cache_clear()
    try:
        got = kernel.loops()
    except kernel.FlightKernelError as e:
        pytest.skip(f"the compiled flight loops cannot be built here: {e}")
    assert (got is None) == (choice == "numpy")
    return got


@pytest.fixture(autouse=True, params=["native", "numpy"])
def loops(request, monkeypatch):
    """Every test with the compiled loops (recurrence.c; skipped where gcc cannot build it) and with
    numpy's."""
    yield use_loops(monkeypatch, request.param)
    kernel.loops.cache_clear()


def _records(lens, seed=0):
    rng = np.random.default_rng(seed)
    return [(rng.normal(size=(n, 1)), np.cumsum(rng.normal(size=(n, 2)), axis=0) * 0.1) for n in lens]


def _network(family, structure, train, seed=1):
    torch.manual_seed(seed)
    model = F.build_network(family, structure, NAMES, 0.04, train).double()
    with torch.no_grad():                          # away from the initial weights, so every term matters
        for p in model.parameters():
            p.add_(0.3 * torch.randn_like(p))
    return model


@pytest.mark.parametrize("family, structure", STRUCTURES, ids=[f"{f}-{i}" for i, (f, _) in enumerate(STRUCTURES)])
def test_loss_and_gradient_are_autograds_through_step(family, structure):
    train = _records([40, 40, 25])                 # two batches of different lengths
    model = _network(family, structure, train)
    batches, k0 = F._tensors(train), 3
    assert bptt.supports(model) and len(batches) == 2
    ref = F._loss(model, batches, k0, teacher=False)      # autograd through the family's step
    model.zero_grad(set_to_none=True)
    ref.backward()
    want = {n: p.grad.clone() for n, p in model.named_parameters() if p.numel()}
    model.zero_grad(set_to_none=True)
    loss = bptt.backward(model, bptt.normalised(model, batches), k0)
    assert loss == pytest.approx(float(ref.detach()), rel=1e-12)
    for name, p in model.named_parameters():
        if not p.numel():
            continue
        assert p.grad is not None, name
        scale = float(want[name].abs().max())
        assert scale > 0, name                      # every parameter matters, so a missing term would show
        assert float((p.grad - want[name]).abs().max()) <= 1e-10 * scale, name


@pytest.mark.parametrize("family, structure", STRUCTURES[::2], ids=[f for f, _ in STRUCTURES[::2]])
def test_the_free_run_is_the_familys_step(family, structure):
    train = _records([30, 30], seed=2)
    model = _network(family, structure, train, seed=4)
    (u, y), = F._tensors(train)
    want = model.norm_outputs(F._run(model, u, y, 3, False)).detach().numpy()
    (un, yn), = bptt.normalised(model, [(u, y)])
    got = bptt.free_run(model, un, yn, 3)
    assert got.shape == want.shape == (2, 26, 2)
    assert np.allclose(got, want, rtol=1e-12, atol=1e-12)


def test_a_non_finite_loss_is_returned_before_any_gradient():
    train = _records([20])
    model = _network("narx", STRUCTURES[0][1], train)
    with torch.no_grad():
        model.net[0].weight.fill_(float("nan"))
    model.zero_grad(set_to_none=True)
    loss = bptt.backward(model, bptt.normalised(model, F._tensors(train)), 3)
    assert not np.isfinite(loss)
    assert all(p.grad is None for p in model.parameters())


def test_only_the_two_families_with_their_activations_are_supported():
    train = _records([20])
    assert bptt.supports(F.build_network("mnn", {"activation": "tanh"}, NAMES, 0.04, train))
    assert not bptt.supports(torch.nn.Linear(2, 2))


@pytest.mark.parametrize("family, structure", [STRUCTURES[0], STRUCTURES[4]], ids=["narx", "mnn"])
def test_several_networks_at_once_are_each_alone(family, structure):
    """backward_members (a training's restarts in one recurrence) gives each member the loss and the
    gradient it gets alone; networks of another structure are refused."""
    train = _records([30, 30, 20])
    members = [_network(family, structure, train, seed=s) for s in (1, 2, 3)]
    batches = bptt.normalised(members[0], F._tensors(train))
    alone = []
    for m in members:
        m.zero_grad(set_to_none=True)
        alone.append((bptt.backward(m, batches, 3), [p.grad.clone() for p in m.parameters()]))
        m.zero_grad(set_to_none=True)
    losses = bptt.backward_members(members, batches, 3)
    assert len({round(v, 12) for v in losses}) == 3                  # three different networks
    for m, loss, (want_loss, want) in zip(members, losses, alone):
        assert loss == pytest.approx(want_loss, rel=1e-12)
        assert all(torch.allclose(p.grad, g, rtol=1e-12, atol=1e-15) for p, g in zip(m.parameters(), want))
    other = _network(family, structure | {"increment": not structure.get("increment", False)}, train)
    with pytest.raises(ValueError, match="one family, structure and normalisation"):
        bptt.backward_members([members[0], other], batches, 3)

