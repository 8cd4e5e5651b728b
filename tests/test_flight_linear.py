"""The flight case's linear ARX baseline (pipeline/flight/linear.py): least squares recovers a linear
system of its own structure, its free run and one-step predictions are that system's, bad input is one
line, a diverging free run is inf."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.flight.fit import FlightFitError, score_predictions
from pipeline.flight.linear import ARX, fit_arx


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
