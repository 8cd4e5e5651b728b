"""The loop's input delay in design and evaluation (pipeline.control.model.DelayedControlModel,
``design.delay_samples``; docs/control.md "The loop's delay")."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline.control.closed_loop import make_controller, reference, run_closed_loop
from pipeline.control.design import design_controllers
from pipeline.control.model import ControlError, DelayedControlModel, GrayBoxControlModel
from pipeline.control.params import DesignParams
from pipeline.control.polynomial import closed_loop_poles, loop_poles, siso_plant

U_LOW, U_HIGH = np.array([-1.0, -1.0]), np.array([1.0, 1.0])


def test_delayed_model_shifts_the_inputs_and_its_jacobians_match_finite_differences() -> None:
    base = GrayBoxControlModel(substeps=2)
    m = DelayedControlModel(base, 2)
    assert m.nx == 10 and m.state_names[6:] == ("u_m_d1", "u_t_d1", "u_m_d2", "u_t_d2")
    x = np.array([0.55, 0.1, 0.05, 0.03, -0.1, 0.2])
    z = m.extend(x, [[0.6, 0.1], [0.5, 0.02]])  # u(k-1), u(k-2)
    u = np.array([0.3, -0.2])
    zn, A, B = m.f_and_jacobians(z, u)
    np.testing.assert_allclose(zn[:6], base.f(x, [0.5, 0.02]))  # the oldest input acts
    np.testing.assert_array_equal(zn[6:], [0.3, -0.2, 0.6, 0.1])
    np.testing.assert_array_equal(m.f(z, u), zn)
    h = 1e-6
    A_fd = np.stack([(m.f(z + h * e, u) - m.f(z - h * e, u)) / (2 * h) for e in np.eye(10)], axis=1)
    B_fd = np.stack([(m.f(z, u + h * e) - m.f(z, u - h * e)) / (2 * h) for e in np.eye(2)], axis=1)
    np.testing.assert_allclose(A, A_fd, atol=1e-6)
    np.testing.assert_allclose(B, B_fd, atol=1e-6)
    # no delay: the base model's numbers
    m0 = DelayedControlModel(base, 0)
    np.testing.assert_array_equal(m0.f(x, u), base.f(x, u))
    with pytest.raises(ControlError, match="delay: expected an integer >= 0"):
        DelayedControlModel(base, -1)


def test_delay_aware_polynomial_places_the_requested_poles_and_the_delay_at_zero() -> None:
    from pipeline.control.params import LoopParams, PolynomialParams

    # distinct dominant poles (zeta < 1: a double root, as zeta = 1 asks, is found only to ~sqrt(eps))
    p = DesignParams(grid=(-0.3, 0.0, 0.3), delay_samples=2,
                     polynomial=PolynomialParams(psi=LoopParams(5.0, 0.9, 0.7), phi=LoopParams(1.0, 0.9, 0.7)))
    doc = design_controllers(GrayBoxControlModel(substeps=2), p, "gray_box")["polynomial"]
    assert doc["status"] == "accepted" and doc["delay_samples"] == 2
    from pipeline.control.design import loop_specs

    loops = loop_specs(p)
    pt, op = doc["points"][1], doc["operating_points"][1]
    m = DelayedControlModel(GrayBoxControlModel(substeps=2), 2)
    z0 = m.extend(np.asarray(op["x0"]), np.tile(op["u0"], (2, 1)))
    _, A, B = m.f_and_jacobians(z0, np.asarray(op["u0"]))
    for loop, ctrl in zip(loops, pt["controllers"]):
        a, b = siso_plant(A, B, m.state_names, m.input_names, loop, p.polynomial.cancel_tol)
        assert len(a) - 1 == 5  # third order and two samples of delay
        poles = np.sort_complex(loop_poles(a, b, ctrl))
        wn, zeta = loop.omega_n, loop.zeta
        dominant = np.exp(0.05 * (-zeta * wn + 1j * wn * np.sqrt(1 - zeta ** 2)))
        placed = poles[np.abs(poles) > 1e-6]  # loop_poles drops the roots at z = 0 (trailing zero coefficients)
        assert len(placed) == 6  # 2 (n - d): the dominant pair and four at extra; the 2 d others at z = 0
        assert np.min(np.abs(placed - dominant)) < 1e-6 and np.min(np.abs(placed - np.conj(dominant))) < 1e-6
        np.testing.assert_allclose(np.sort(np.abs(placed))[:4], loop.extra, atol=1e-3)  # a 4-fold root: ~1e-4
    full = closed_loop_poles(A, B, m.state_names, m.input_names, loops, pt["controllers"])
    assert np.max(np.abs(full)) < 1.0 and abs(np.max(np.abs(full)) - pt["max_abs_pole"]) < 1e-9


def test_run_closed_loop_applies_each_input_delay_samples_late() -> None:
    class Integrator:  # x(k+1) = x(k) + u(k): the state counts the inputs that acted
        def f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
            return x + np.array([0.0, u[0], 0.0, 0.0, 0.0, u[1]])

    ref = np.zeros((6, 2))
    res = run_closed_loop(lambda y, r: np.array([1.0, 0.5]), Integrator(), np.zeros(6), ref, 0.05, (0.0, 0.0), 0,
                          U_LOW, U_HIGH, delay_samples=2, score_from=0)
    np.testing.assert_array_equal(res.y[:, 0], [0, 0, 0, 1, 2, 3])  # u(0) acts over sample 2
    np.testing.assert_array_equal(res.y[:, 1], [0, 0, 0, 0.5, 1.0, 1.5])
    scored = run_closed_loop(lambda y, r: np.array([1.0, 0.5]), Integrator(), np.zeros(6), ref, 0.05, (0.0, 0.0), 0,
                             U_LOW, U_HIGH, delay_samples=2, score_from=3)
    assert scored.metrics["samples"] == 3 and scored.metrics["mse_psi"] == pytest.approx((1 + 4 + 9) / 3)


def test_only_the_delay_aware_lqi_tracks_a_loop_with_two_samples_of_delay() -> None:
    """The nominal model as its own plant, its inputs two samples late (the host loop and a
    transport delay): the LQI designed for it tracks, the one designed without the delay loses
    the elevation (docs/control.md)."""
    model = GrayBoxControlModel(substeps=2)
    ref = reference(600, 0.05, 0, (-0.3, 0.3), (-1.0, 1.0))
    mse = {}
    for d in (0, 2):
        doc = design_controllers(model, DesignParams(grid=(-0.3, 0.0, 0.3), delay_samples=d), "gray_box")["lqi"]
        assert doc["status"] == "accepted"
        x0 = np.asarray(doc["operating_points"][1]["x0"], float)
        x0[1] = ref[0, 0]
        res = run_closed_loop(make_controller(doc, model), model, x0, ref, 0.05, (1e-3, 1e-3), 0, U_LOW, U_HIGH,
                              delay_samples=2, score_from=100)
        mse[d] = res.metrics["mse_psi"]
    assert mse[2] < 1e-3 < 0.1 < mse[0]


def test_delay_samples_is_checked() -> None:
    from pipeline.errors import ConfigError

    for bad in (-1, 11, 1.5, True):
        with pytest.raises(ConfigError, match="design.delay_samples: expected an integer"):
            dataclasses.replace(DesignParams(), delay_samples=bad)
