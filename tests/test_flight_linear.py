"""The flight case's linear ARX baseline (pipeline/flight/linear.py): least squares recovers a linear
system of its own structure, its free run and one-step predictions are that system's, bad input is one
line, a diverging free run is inf; the refinement on the H-step error lowers that error; the linear
start puts the model into a Narendra network's weights."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_flight import _plant

from pipeline.flight import fit as F
from pipeline.flight.fit import FlightFitError, horizon_windows, score_predictions
from pipeline.flight.linear import ARX, LINEAR_START_SPAN, fit_arx, linear_start


def _system(seed: int, n: int = 156):
    """A stable 1-input 2-output system of the baseline's structure (2 past inputs, 4 past outputs)."""
    rng = np.random.default_rng(seed)
    theta = np.zeros((2, 3 + 8))
    theta[:, :3] = rng.normal(0, 0.3, (2, 3))                   # u(k), u(k-1), u(k-2)
    theta[0, 3], theta[1, 4] = 0.6, 0.9                         # y(k)'s own terms
    theta[0, 5], theta[1, 3] = -0.1, 0.05                       # couplings
    theta[1, 7] = -0.05                                         # y(k-1)
    bias = np.array([0.01, -0.02])
    arx = ARX(2, 4, theta, bias)
    u = rng.normal(0, 1, (n, 1))
    y = np.zeros((n, 2))
    for k in range(3, n - 1):
        y[k + 1] = theta @ np.concatenate([u[k], u[k - 1], u[k - 2], y[k], y[k - 1], y[k - 2], y[k - 3]]) + bias
    return arx, (u, y)


def test_least_squares_recovers_a_system_of_its_structure_and_predicts_it():
    truth, rec = _system(0)
    fitted = fit_arx([rec], 2, 4)
    assert fitted.weights == 22
    assert np.allclose(fitted.theta, truth.theta, atol=1e-9) and np.allclose(fitted.bias, truth.bias, atol=1e-9)
    for kind in ("simulation", "one_step"):
        pred = fitted.predict([rec], 3, kind)[0]
        assert pred.shape == (len(rec[1]) - 4, 2)
        assert np.allclose(pred, rec[1][4:], atol=1e-8)
        assert min(score_predictions([rec], [pred], 3)["fit_percent"]) > 99.999


def test_the_free_run_feeds_its_own_outputs_back():
    truth, (u, y) = _system(2)
    garbled = y.copy()
    garbled[4:] += np.random.default_rng(3).normal(0, 0.5, garbled[4:].shape)   # the measurements after k0 = 3
    free, one = truth.predict([(u, garbled)], 3)[0], truth.predict([(u, garbled)], 3, "one_step")[0]
    assert np.allclose(free, y[4:], atol=1e-12)         # the free run reads y(0..3) only
    assert np.abs(one - y[4:]).max() > 0.1              # one step ahead reads every measured y(k)


def test_bad_input_is_one_line():
    truth, rec = _system(4)
    with pytest.raises(FlightFitError, match="expected at least one training record, got none"):
        fit_arx([], 2, 4)
    with pytest.raises(FlightFitError, match=r"training samples: expected at least 12 for 11 coefficients and a "
                                             r"bias, got 6"):
        fit_arx([(rec[0][:10], rec[1][:10])], 2, 4)
    with pytest.raises(FlightFitError, match=r"fit_arx: training records: record 1: expected u \(N, 1\) and y "
                                             r"\(N, 2\), got \(156, 1\) and \(156, 1\)"):
        fit_arx([rec, (rec[0], rec[1][:, :1])], 2, 4)
    with pytest.raises(FlightFitError, match=r"record 0: expected finite samples, got NaN or inf"):
        fit_arx([(rec[0], np.where(np.arange(156)[:, None] == 9, np.nan, rec[1]))], 2, 4)
    with pytest.raises(FlightFitError, match=r"k0: expected >= 3, got 1"):
        fit_arx([rec], 2, 4, k0=1)
    with pytest.raises(FlightFitError, match=r"ARX.predict: k0: expected >= 3 for 2 past inputs and 4 past "
                                             r"outputs, got 2"):
        truth.predict([rec], 2)


def test_a_diverging_free_run_is_inf_not_an_error():
    arx = ARX(0, 1, np.array([[0.0, 1e10]]), np.array([0.0]))
    u, y = np.zeros((60, 1)), np.ones((60, 1))
    pred = arx.predict([(u, y)], 0)[0]
    assert np.isfinite(pred[:20]).all() and np.isinf(pred[-1]).all()
    with np.errstate(over="ignore"):                    # the norm of numbers near the overflow
        assert score_predictions([(u, y)], [pred], 0)["fit_percent"] == [-np.inf]


def _h_step_error(arx: ARX, records, horizon: int, k0: int) -> float:
    """The sum of squared free-run errors over every window of ``horizon`` predictions (by ARX.predict)."""
    total = 0.0
    for u, y in horizon_windows(records, horizon, 1, k0):
        total += float(np.sum((arx.predict([(u, y)], k0)[0] - y[k0 + 1:]) ** 2))
    return total


def test_the_h_step_fit_lowers_the_h_step_error_and_keeps_an_exact_model():
    truth, rec = _system(5)
    assert np.allclose(fit_arx([rec], 2, 4, horizon=8).theta, truth.theta, atol=1e-7)   # nothing to improve
    # a model of lower order than the system's (1 past output, no past input): least squares on the one-step
    # error is not the best 8 steps ahead; measured: 447 -> 233
    one, refined = fit_arx([rec], 0, 1), fit_arx([rec], 0, 1, horizon=8)
    assert refined.theta.shape == one.theta.shape == (2, 3) and refined.weights == 6
    assert _h_step_error(refined, [rec], 8, 0) < 0.7 * _h_step_error(one, [rec], 8, 0)
    with pytest.raises(FlightFitError, match=r"fit_arx: horizon: expected None or an integer >= 1, got 0"):
        fit_arx([rec], 2, 4, horizon=0)


def _pitch_records():
    """Step records of test_flight's pitch-like plant (q' = -2 q + 3 u, theta' = q, 26 Hz), a little noise."""
    t = np.arange(80) / 26
    return [_plant(np.where(t >= 0.5, a, 0.0), noise=0.01, seed=int(a) + 7) for a in (5.0, -5.0)]


@pytest.mark.parametrize("activation, increment", [("sigmoid", True), ("sigmoid", False), ("tanh", True)])
def test_the_linear_start_is_the_linear_model_in_the_networks_weights(activation, increment):
    train = _pitch_records()
    names = {"inputs": ["d_beta"], "outputs": ["q", "theta"]}
    structure = {"n_u_past": 2, "n_y_past": 4, "hidden": [20], "activation": activation, "increment": increment}
    net = F.build_network("narx", structure, names, 1 / 26, train).double()
    seeded = {k: v.clone() for k, v in net.state_dict().items()}
    linear_start(net, train, 3, 5).apply(net)
    assert torch.equal(net.net[0].weight[2:], seeded["net.0.weight"][2:])     # the other units keep their weights
    assert torch.count_nonzero(net.net[2].weight[:, 2:]) == 0                  # ... and feed nothing
    normed = [(net.norm_inputs(torch.as_tensor(u)).numpy(), net.norm_outputs(torch.as_tensor(y)).numpy())
              for u, y in train]
    arx = fit_arx(normed, 2, 4, k0=3, horizon=5)
    # one step ahead from the measured past: the network's increment is the linear model's, within the
    # activation's curvature at |pre-activation| <= the span (relative span^2 / 12 for the sigmoid, / 3 tanh)
    lin = np.concatenate(arx.predict(normed, 3, "one_step"))
    one = np.concatenate([net.norm_outputs(torch.as_tensor(p)).numpy() for p in F.predict(net, train, 3, "one_step")])
    now = np.concatenate([yn[3:-1] for _, yn in normed])
    bound = LINEAR_START_SPAN ** 2 / (12 if activation == "sigmoid" else 3)
    step = np.abs(lin - now) if increment else np.abs(lin)
    dev = np.abs(one - lin)
    assert np.all(dev <= bound * np.abs(lin - now if increment else lin).max(axis=0) * 1.01 + 1e-12)
    assert dev.max() > 0 and step.max() > 0                     # a real model, not an identity


def test_the_linear_start_refuses_networks_it_cannot_hold():
    train = _pitch_records()
    names = {"inputs": ["d_beta"], "outputs": ["q", "theta"]}
    mnn = F.build_network("mnn", {"hidden": 10, "n_out_memory": 2}, names, 1 / 26, train)
    with pytest.raises(FlightFitError, match=r"linear start \(mnn\): expected a Narendra \(narx\) network"):
        linear_start(mnn, train, 3, 5)
    for hidden in ([10, 10], [1]):
        net = F.build_network("narx", {"hidden": hidden}, names, 1 / 26, train)
        with pytest.raises(FlightFitError, match=rf"expected one hidden layer of at least 2 sigmoid or tanh units, "
                                                 rf"got hidden \{hidden}".replace(", ", ", ")):
            linear_start(net, train, 3, 5)
