"""Controller design from a model (issue 16, part): the model's Jacobians, operating points, the
polynomial pole placement, LQI and the EKF.

* The NumPy view of an ``nnss`` model equals the torch model and its autograd Jacobians, and its
  analytic Jacobians match central finite differences; so do the gray box's RK4-sensitivity Jacobians
  (free, with a saturated input, on a stop).
* An operating point is a steady state: ``x0 = f(x0, u0)`` with the scheduling state at its value.
* The Diophantine design gives exactly the requested characteristic polynomial (1e-8); the
  full-loop poles of :func:`closed_loop_poles` equal those of the closed loop simulated
  step by step (its growth rate).
* The LQI gain equals an independent solution of the discrete Riccati equation (scipy) on the
  extended system; an unstable or impossible design is refused with the point named.
* The EKF on the model converges from a wrong start on data simulated by that model.
"""

from __future__ import annotations

import dataclasses
import json
import re

import numpy as np
import pytest
import scipy.linalg
import torch

from pipeline.control.lqi import EKF, LQIController, augmented, design_lqi
from pipeline.control.model import ControlError, GrayBoxControlModel, MLPControlModel
from pipeline.control.operating import operating_point, operating_points
from pipeline.control.polynomial import (LoopSpec, PolynomialController, closed_loop_poles, design_loop,
                                         desired_poles, feedforward, siso_plant)
from pipeline.models.nnss import NNSSModel

HOVER_X = np.array([0.55, 0.0, 0.0, 0.03, 0.0, 0.0])
HOVER_U = np.array([0.55, 0.03])
OP_KW = dict(zero=["dpsi", "dphi", "phi"], q_op=[1.0] * 6, u_low=[-1, -1], u_high=[1, 1])
LOOPS = (LoopSpec("psi", "u_m", ("omega_m", "psi", "dpsi"), 2.0, 0.9, 0.7),
         LoopSpec("phi", "u_t", ("omega_t", "dphi", "phi"), 1.5, 0.9, 0.7))


def _nnss(seed: int = 0, activation: str = "tanh", increments: bool = False) -> NNSSModel:
    torch.manual_seed(seed)
    m = NNSSModel(hidden=[12, 8], activation=activation, increments=increments)
    m.set_normalisation("inputs", [0.5, 0, 0.9, 0, 0.03, 0, 0.5, 0.03], [0.02, 0.3, 0.05, 0.07, 0.05, 0.2, 0.02, 0.05])
    m.set_normalisation("outputs", [0.5, 0, 0, 0.03, 0], [0.02, 0.3, 0.07, 0.05, 0.2])
    return m.double()


@pytest.mark.parametrize("activation, increments", [("tanh", False), ("sigmoid", True)])
def test_the_numpy_model_equals_torch_and_its_jacobians(activation, increments):
    m = _nnss(1, activation, increments)
    c = MLPControlModel.from_nnss(m)
    rng = np.random.default_rng(0)
    for _ in range(5):
        x, u = HOVER_X + rng.normal(0, 0.1, 6), HOVER_U + rng.normal(0, 0.1, 2)
        xt, ut = torch.tensor(x[None]), torch.tensor(u[None])
        np.testing.assert_allclose(c.f(x, u), m.step(xt, ut).detach().numpy()[0], rtol=0, atol=1e-12)
        A, B = c.jacobians(x, u)
        At, Bt = m.jacobians(xt, ut)
        np.testing.assert_allclose(A, At.detach().numpy()[0], atol=1e-12)
        np.testing.assert_allclose(B, Bt.detach().numpy()[0], atol=1e-12)
        h = 1e-6  # and central finite differences
        fd = np.stack([(c.f(x + h * e, u) - c.f(x - h * e, u)) / (2 * h) for e in np.eye(6)], axis=1)
        np.testing.assert_allclose(A, fd, atol=1e-7)


@pytest.mark.parametrize("x, u", [
    (HOVER_X + 0.05, HOVER_U),                                         # free flight
    (np.array([0.5, 0.3, 1.0, -0.2, -0.5, -1.0]), np.array([1.3, -0.2])),  # the main input saturated
    (np.array([0.1, -0.785, -0.5, 0.0, 0.3, 2.25]), HOVER_U),          # on the lower stop, pushing into it
])
def test_the_gray_box_jacobians_are_those_of_its_step(x, u):
    g = GrayBoxControlModel(substeps=2)
    f, A, B = g.f_and_jacobians(x, u)
    np.testing.assert_array_equal(f, g.f(x, u))
    z = np.concatenate([x, u])
    fd = np.zeros((6, 8))
    for j in range(8):                   # central differences of the step itself
        h = 1e-6 * max(1.0, abs(z[j]))
        e = np.zeros(8)
        e[j] = h
        fd[:, j] = (g.f((z + e)[:6], (z + e)[6:]) - g.f((z - e)[:6], (z - e)[6:])) / (2 * h)
    np.testing.assert_allclose(np.hstack([A, B]), fd, rtol=0, atol=1e-7)
    assert abs(A[5, 4]) > 0.04 or x[1] <= -0.785  # phi integrates dphi over Ts = 0.05 s


def test_an_operating_point_is_a_steady_state():
    g = GrayBoxControlModel()
    ops = operating_points(g, "psi", [-0.4, 0.0, 0.3], guess_x=HOVER_X, guess_u=HOVER_U, **OP_KW)
    for op in ops:
        assert op.x0[1] == op.value and op.x0[2] == 0 and op.x0[4] == 0 and op.x0[5] == 0
        np.testing.assert_allclose(g.f(op.x0, op.u0), op.x0, atol=1e-9)
        assert np.all(np.abs(op.u0) <= 1)
    assert ops[0].u0[0] != pytest.approx(ops[1].u0[0], abs=1e-4)  # the hover input depends on the elevation


def test_no_operating_point_within_the_bounds_is_named():
    with pytest.raises(ControlError, match=r"operating point psi = 0.3: no steady state"):
        operating_point(GrayBoxControlModel(), "psi", 0.3, guess_x=HOVER_X, guess_u=HOVER_U,
                        **{**OP_KW, "u_high": [0.1, 0.1]})


def test_the_diophantine_design_places_exactly_the_requested_poles():
    rng = np.random.default_rng(3)
    for n in (2, 3):
        for _ in range(5):
            a = np.real(np.poly(rng.uniform(0.5, 1.05, n)))
            b = np.concatenate([[0.0], rng.normal(0, 1, n)])
            poles = np.concatenate([[0.9 + 0.05j, 0.9 - 0.05j], rng.uniform(0.2, 0.8, 2 * n - 2)])
            c = design_loop(a, b, poles)
            cl = np.polyadd(np.convolve(a, c["p"]), np.convolve(b, c["q"]))
            np.testing.assert_allclose(cl, np.real(np.poly(poles)), atol=1e-8)
            assert np.polyval(c["p"], 1.0) == pytest.approx(0.0, abs=1e-12)  # the integrator


def test_a_plant_sharing_a_root_is_refused():
    a = np.real(np.poly([0.9, 0.5]))
    b = np.concatenate([[0.0], np.real(np.poly([0.9]))])  # B has A's root 0.9
    with pytest.raises(ControlError, match="singular"):
        design_loop(a, b, desired_poles(LOOPS[0], 0.05, 4), where="psi = 0.1")


def test_full_loop_poles_agree_with_the_simulated_closed_loop():
    g = GrayBoxControlModel()
    op = operating_point(g, "psi", 0.1, guess_x=HOVER_X, guess_u=HOVER_U, **OP_KW)
    ctrls = []
    for loop in LOOPS:
        a, b = siso_plant(op.A, op.B, g.state_names, g.input_names, loop)
        ctrls.append(design_loop(a, b, desired_poles(loop, g.ts, 2 * (len(a) - 1))))
    rho = np.max(np.abs(closed_loop_poles(op.A, op.B, g.state_names, g.input_names, LOOPS, ctrls)))
    assert rho < 1
    # the linear closed loop run step by step with the runtime controller decays at that rate
    doc = {"loops": [l.__dict__ for l in LOOPS], "points": [{"value": 0.1, "controllers": ctrls}],
           "feedforward": [[0.0], [0.0]], "input_names": g.input_names, "output_names": g.output_names,
           "schedule": "psi", "u_low": [-1e9, -1e9], "u_high": [1e9, 1e9]}
    ctrl = PolynomialController.from_design(doc)
    dx = np.array([0.0, 0.02, 0.0, 0.0, 0.0, 0.03])
    norms = []
    for _ in range(300):
        u = ctrl.step(dx[[1, 5]] + np.array([0.1, 0.0]), np.array([0.1, 0.0]))  # deviations around the point
        dx = op.A @ dx + op.B @ u
        norms.append(np.linalg.norm(dx))
    rate = (norms[299] / norms[199]) ** (1 / 100)  # the slowest mode dominates (still far above rounding)
    assert rate == pytest.approx(rho, abs=5e-3)


def test_feedforward_fits_the_steady_inputs():
    v = np.linspace(-0.5, 0.5, 5)
    u0 = np.stack([0.5 + 0.1 * v - 0.2 * v ** 2, 0.02 + 0.01 * v], axis=1)
    ff = feedforward(v, u0)
    np.testing.assert_allclose(np.polyval(ff[0], v), u0[:, 0], atol=1e-12)


def test_the_polynomial_feedforward_is_taken_at_the_reference_or_the_measurement():
    """``design.polynomial.feedforward_at`` (docs/control.md): with ``reference`` eq. 13's u_ff is the
    feedforward polynomials at the elevation reference, with ``measured`` (the seed's) at the measured
    elevation; the feedback and its scheduling on the measured elevation are the same in both, so the
    first inputs differ by exactly u_ff(ref) - u_ff(y). A design without the key is the seed's."""
    from pipeline.control.design import design_controllers
    from pipeline.control.params import DesignParams, PolynomialParams
    from pipeline.control.polynomial import feedforward_at

    g = GrayBoxControlModel(substeps=2)
    docs = {at: design_controllers(g, DesignParams(polynomial=PolynomialParams(feedforward_at=at)), "gray_box")["polynomial"]
            for at in ("reference", "measured")}
    assert docs["reference"]["feedforward_at"] == "reference" and docs["measured"]["feedforward_at"] == "measured"
    y, ref = np.array([0.1, 0.0]), np.array([0.101, 0.0])  # a small error: no input at its bound (the gains are high)
    u = {at: PolynomialController.from_design(doc).step(y, ref) for at, doc in docs.items()}
    grid = [pt["value"] for pt in docs["reference"]["points"]]
    shift = feedforward_at(docs["reference"]["feedforward"], grid, 0.101) - feedforward_at(docs["reference"]["feedforward"], grid, 0.1)
    assert abs(shift[0]) > 1e-5 and np.all(np.abs(u["measured"]) < 1)   # the two angles ask for other inputs
    np.testing.assert_allclose(u["reference"] - u["measured"], shift, atol=1e-12)
    old = {k: v for k, v in docs["reference"].items() if k != "feedforward_at"}
    np.testing.assert_array_equal(PolynomialController.from_design(old).step(y, ref), u["measured"])
    with pytest.raises(ControlError, match="feedforward_at: expected reference or measured, got 'ref'"):
        PolynomialController.from_design(docs["reference"] | {"feedforward_at": "ref"})


def test_the_reference_rate_feedforward_adds_its_rate_to_the_input():
    """A loop's ``rate_ff`` (docs/control.md) adds ``rate_ff * (r(k) - r(k-1)) / Ts`` to its input, as part
    of the feedforward: fed the same measurements, the two designs' inputs differ by exactly that at
    every step (none at the first), and the feedback's history is the same (the anti-windup stores the
    applied input minus the whole feedforward). The other loop and a design without the key are unchanged."""
    from pipeline.control.design import design_controllers
    from pipeline.control.params import DesignParams, LoopParams, PolynomialParams

    g = GrayBoxControlModel(substeps=2)
    rated = PolynomialParams(psi=LoopParams(5.0, 0.9, 0.7, rate_ff=-0.03))
    docs = {kv: design_controllers(g, DesignParams(polynomial=pp), "gray_box")["polynomial"]
            for kv, pp in ((0.0, PolynomialParams()), (-0.03, rated))}
    assert docs[-0.03]["loops"][0]["rate_ff"] == -0.03 and docs[-0.03]["loops"][1]["rate_ff"] == 0.0
    ctrl = {kv: PolynomialController.from_design(doc) for kv, doc in docs.items()}
    r_psi = 0.1 + 0.0005 * np.arange(40) ** 1.5              # a ramp of growing rate (to 0.09 rad/s)
    r_phi = 0.2 + 0.01 * np.arange(40)
    y = np.stack([r_psi + 0.0005 * np.sin(np.arange(40)), r_phi + 0.001 * np.cos(np.arange(40))], axis=1)
    diff = []
    for k in range(40):
        ref = np.array([r_psi[k], r_phi[k]])
        u = {kv: c.step(y[k], ref) for kv, c in ctrl.items()}
        assert np.all(np.abs(u[0.0]) < 1)                    # inside the bounds: no saturation to mask it
        diff.append(u[-0.03] - u[0.0])
    diff = np.array(diff)
    expected = -0.03 * np.diff(r_psi) / g.ts
    assert diff[0, 0] == 0.0 and np.all(np.abs(expected) > 1e-4)
    np.testing.assert_allclose(diff[1:, 0], expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(diff[:, 1], 0.0, rtol=0, atol=1e-12)
    old = docs[0.0] | {"loops": [{k: v for k, v in lp.items() if k != "rate_ff"} for lp in docs[0.0]["loops"]]}
    pair = PolynomialController.from_design(old), PolynomialController.from_design(docs[0.0])
    for k in range(10):                                       # a design written before the key: no rate term
        ref = np.array([r_psi[k], r_phi[k]])
        np.testing.assert_array_equal(pair[0].step(y[k], ref), pair[1].step(y[k], ref))
    with pytest.raises(ControlError, match="rate_ff needs the sample time ts > 0, got 0.0"):
        PolynomialController.from_design(docs[-0.03] | {"ts": 0.0})


def test_the_black_box_takes_its_own_polynomial_section():
    """``design.black_box.polynomial`` (docs/control.md) replaces ``design.polynomial`` for the black box's
    designs only; a bad ``rate_ff`` is a ConfigError naming its key."""
    from pipeline.control.params import BlackBoxWeights, DesignParams, LoopParams, PolynomialParams
    from pipeline.errors import ConfigError

    p = DesignParams()
    assert p.for_source("black_box").polynomial == p.black_box.polynomial != p.polynomial
    assert p.for_source("gray_box").polynomial == p.polynomial and p.polynomial.psi.rate_ff == 0.0
    with pytest.raises(ConfigError, match=r"design\.black_box\.polynomial\.psi\.rate_ff.*\[-10, 10\].*50"):
        DesignParams(black_box=BlackBoxWeights(polynomial=PolynomialParams(psi=LoopParams(5.0, 0.9, 0.7, 50.0))))


def test_lqi_equals_the_riccati_solution_of_the_extended_system():
    g = GrayBoxControlModel()
    op = operating_point(g, "psi", -0.2, guess_x=HOVER_X, guess_u=HOVER_U, **OP_KW)
    q, r = [0.1, 100, 1, 0.1, 1, 100, 200, 200], [1.0, 2.0]
    K, poles = design_lqi(op.A, op.B, (1, 5), g.ts, q, r)
    Ai, Bi = augmented(op.A, op.B, (1, 5), g.ts)
    X = scipy.linalg.solve_discrete_are(Ai, Bi, np.diag(q), np.diag(r))
    K_ref = np.linalg.solve(np.diag(r) + Bi.T @ X @ Bi, Bi.T @ X @ Ai)
    np.testing.assert_allclose(K, K_ref, rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(np.sort(np.abs(poles)), np.sort(np.abs(np.linalg.eigvals(Ai - Bi @ K_ref))), atol=1e-9)
    with pytest.raises(ControlError, match="expected 8 state weights"):
        design_lqi(op.A, op.B, (1, 5), g.ts, q[:6], r)


def test_the_lqi_controller_tracks_a_step_on_the_model_it_was_designed_from():
    g = GrayBoxControlModel()
    grid = [-0.3, 0.0, 0.3]
    ops = operating_points(g, "psi", grid, guess_x=HOVER_X, guess_u=HOVER_U, **OP_KW)
    Ks = [design_lqi(op.A, op.B, (1, 5), g.ts, [0.1, 100, 1, 0.1, 1, 100, 200, 200], [1, 1])[0] for op in ops]
    ctrl = LQIController(np.array(grid), np.array(Ks), np.array([o.x0 for o in ops]), np.array([o.u0 for o in ops]),
                         (1, 5), 1, g.ts, np.array([-1.0, -1.0]), np.array([1.0, 1.0]))
    x = ops[1].x0.copy()
    ref = np.array([0.2, 0.5])
    for _ in range(1200):  # 60 s, full state
        x = g.f(x, ctrl.step(x, ref))
    np.testing.assert_allclose(x[[1, 5]], ref, atol=2e-3)


def test_the_ekf_converges_on_data_of_its_own_model():
    g = GrayBoxControlModel()
    rng = np.random.default_rng(0)
    x = HOVER_X.copy()
    ekf = EKF.create(g, q_std=[1e-3] * 6, r_std=[1e-3, 1e-3], x0=HOVER_X + [0.05, 0.1, 0, 0.02, 0, 0.1],
                     p0_std=[0.1] * 6)
    u = HOVER_U.copy()
    errs = []
    for k in range(400):
        u = HOVER_U + 0.05 * np.array([np.sin(0.05 * k), np.cos(0.03 * k)])
        x = g.f(x, u)
        ekf.predict(u)
        est = ekf.update(x[[1, 5]] + rng.normal(0, 1e-3, 2))
        errs.append(np.abs(est - x))
    assert np.max(errs[0]) > 0.01 and np.max(errs[-1]) < 5e-3


# ----------------------------------------------------------------------------- the design as a whole


class _Linear:
    """A 6-state linear model around the hover with ``A``, ``B`` given (CE 150 names)."""

    state_names = GrayBoxControlModel.state_names
    input_names = GrayBoxControlModel.input_names
    output_names = GrayBoxControlModel.output_names
    output_index = (1, 5)
    nx, nu, ts = 6, 2, 0.05

    def __init__(self, A: np.ndarray, B: np.ndarray) -> None:
        self.A, self.B = A, B

    def f(self, x, u):
        return HOVER_X + self.A @ (np.asarray(x) - HOVER_X) + self.B @ (np.asarray(u) - HOVER_U)

    def jacobians(self, x, u):
        return self.A, self.B


def test_the_gray_box_designs_are_accepted_with_every_table():
    from pipeline.control.design import design_controllers
    from pipeline.control.params import DesignParams

    out = design_controllers(GrayBoxControlModel(), DesignParams(grid=(-0.3, 0.0, 0.3), delay_samples=0), "gray_box")
    assert set(out) == {"polynomial", "lqi", "mpc"}
    for name, doc in out.items():
        assert doc["status"] == "accepted" and doc["reason"] is None, (name, doc["reason"])
        assert len(doc["points"]) == 3 and doc["max_abs_pole"] < 1
        assert doc["state_names"] == list(GrayBoxControlModel.state_names) and len(doc["feedforward"]) == 2
    assert all(len(c["q"]) == len(c["p"]) for pt in out["polynomial"]["points"] for c in pt["controllers"])
    assert np.array(out["lqi"]["points"][0]["K"]).shape == (2, 8) and "ekf" in out["lqi"] and "ekf" in out["mpc"]
    ctrl = LQIController.from_design(out["lqi"])  # the tables are what the runtime reads
    assert ctrl.K.shape == (3, 2, 8)
    PolynomialController.from_design(out["polynomial"])
    # reproducible documents (no timing in them): a second design is the same, byte for byte
    again = design_controllers(GrayBoxControlModel(), DesignParams(grid=(-0.3, 0.0, 0.3), delay_samples=0), "gray_box")
    assert json.dumps(again, sort_keys=True) == json.dumps(out, sort_keys=True)
    # designed for the loop's delay (the default, 3 samples): the gain also acts on the inputs in flight
    delayed = design_controllers(GrayBoxControlModel(), DesignParams(grid=(-0.3, 0.0, 0.3)), "gray_box")
    assert delayed["lqi"]["delay_samples"] == 3 and np.array(delayed["lqi"]["points"][0]["K"]).shape == (2, 14)
    assert len(delayed["lqi"]["operating_points"][0]["x0"]) == 6 and len(delayed["lqi"]["points"][0]["x0"]) == 12
    # the MPC's terminal cost per point: the Riccati cost-to-go on [x; u_prev] (the delay line included)
    assert out["mpc"]["terminal"] == "riccati" and np.array(out["mpc"]["points"][0]["P_terminal"]).shape == (8, 8)
    assert np.array(delayed["mpc"]["points"][0]["P_terminal"]).shape == (14, 14)
    plain = design_controllers(GrayBoxControlModel(), DesignParams(grid=(-0.3, 0.0, 0.3), delay_samples=0,
                                                                   mpc=dataclasses.replace(DesignParams().mpc,
                                                                                           terminal="none")), "gray_box")
    assert plain["mpc"]["terminal"] == "none" and "P_terminal" not in plain["mpc"]["points"][0]


def test_a_design_that_cannot_be_stabilised_is_refused_naming_the_point():
    from pipeline.control.design import design_controllers
    from pipeline.control.params import DesignParams

    g = GrayBoxControlModel()
    A, B = g.jacobians(HOVER_X, HOVER_U)
    A, B = A.copy(), B.copy()
    A[0, :], A[:, 0], B[0, :] = 0.0, 0.0, 0.0
    A[0, 0] = 1.02  # the main rotor speed diverges and no input reaches it
    out = design_controllers(_Linear(A, B), DesignParams(grid=(-0.1, 0.1)), "black_box")
    for name in ("polynomial", "lqi", "mpc"):
        assert out[name]["status"] == "refused", name
        assert out[name]["reason"].startswith(f"{name}: operating point psi = -0.1: "), out[name]["reason"]


def test_no_steady_state_refuses_every_controller():
    from pipeline.control.design import design_controllers
    from pipeline.control.params import DesignParams

    out = design_controllers(GrayBoxControlModel(), DesignParams(grid=(0.0, 0.3), u_high=(0.2, 0.2)), "gray_box")
    assert {d["status"] for d in out.values()} == {"refused"}
    assert "operating point psi = 0: no steady state" in out["lqi"]["reason"]


def test_a_loop_whose_order_changes_between_points_runs_as_one_controller():
    a2, b2 = np.real(np.poly([0.95, 0.8])), np.array([0.0, 0.01, 0.008])
    a3, b3 = np.real(np.poly([0.95, 0.8, 0.5])), np.array([0.0, 0.01, 0.008, 0.001])
    loop = LOOPS[0]
    c2 = design_loop(a2, b2, desired_poles(loop, 0.05, 4))
    c3 = design_loop(a3, b3, desired_poles(loop, 0.05, 6))
    doc = {"loops": [loop.__dict__], "points": [{"value": -0.1, "controllers": [c2]}, {"value": 0.1, "controllers": [c3]}],
           "feedforward": [[0.5], [0.0]], "input_names": ["u_m", "u_t"], "output_names": ["psi", "phi"],
           "schedule": "psi", "u_low": [-1, -1], "u_high": [1, 1]}
    ctrl = PolynomialController.from_design(doc)
    assert ctrl.q.shape == (1, 2, 4)
    p, q = ctrl.coefficients(-0.1)  # at the first point: the order-2 controller, padded with a zero
    np.testing.assert_allclose(q[0], c2["q"] + [0.0])
    np.testing.assert_allclose(p[0], c2["p"] + [0.0])
    # the padded order-2 law gives the same inputs as the order-2 law written out
    ys = 0.02 * np.sin(np.arange(20))
    e_hist, u_hist, ours = [0.0, 0.0, 0.0], [0.0, 0.0], []
    for y in ys:
        u = ctrl.step(np.array([-0.2 + y, 0.0]), np.array([-0.2, 0.0]))  # below the grid: the first point
        ours.append(u[0] - 0.5)
    ref_u = []
    e_hist, u_hist = [0.0, 0.0, 0.0], [0.0, 0.0]
    for y in ys:
        e_hist = [-y] + e_hist[:2]
        u = float(np.dot(c2["q"], e_hist) - np.dot(c2["p"][1:], u_hist))
        u_hist = [u] + u_hist[:1]
        ref_u.append(u)
    assert max(abs(u) for u in ref_u) < 0.5  # no saturation: the comparison is of the law alone
    np.testing.assert_allclose(ours, ref_u, atol=1e-12)


def test_the_loop_delay_must_be_the_host_sample_plus_the_identified_input_delay() -> None:
    """docs/control.md: a gray box identified with its inputs 2 samples late is designed for 1 + 2;
    any other design.delay_samples is one line naming both numbers."""
    from pipeline.control.design import check_loop_delay
    from pipeline.control.params import DesignParams
    from pipeline.errors import ConfigError

    check_loop_delay(DesignParams(delay_samples=3), 2, "params.yaml")
    check_loop_delay(DesignParams(delay_samples=1), 0, "params.yaml")
    with pytest.raises(ConfigError, match=re.escape("params.yaml: design.delay_samples: expected 1 (host in the loop) "
                                                    "+ the gray box's input delay 2 (identify.input_delay) = 3, got 2")):
        check_loop_delay(DesignParams(delay_samples=2), 2, "params.yaml")
    with pytest.raises(ConfigError, match=re.escape("+ the trained model's input delay 1 (train.input_delay) = 2, got 3")):
        check_loop_delay(DesignParams(delay_samples=3), 1, "params.yaml",
                         "the trained model's input delay {d} (train.input_delay)")


def test_the_black_box_takes_its_own_weights_where_given() -> None:
    """design.black_box: the trained model's LQI and MPC sections; the gray box keeps design.lqi/mpc."""
    from pipeline.control.params import BlackBoxWeights, DesignParams, LQIParams, MPCParams
    from pipeline.errors import ConfigError

    p = DesignParams(black_box=BlackBoxWeights(lqi=LQIParams(r=(5.0, 5.0)), mpc=MPCParams(q=(1.0, 1.0))))
    assert p.for_source("black_box").lqi.r == (5.0, 5.0) and p.for_source("black_box").mpc.q == (1.0, 1.0)
    assert p.for_source("gray_box").lqi.r == (1.0, 1.0) and p.for_source("gray_box").mpc.q == (100.0, 100.0)
    d = DesignParams()
    assert d.for_source("black_box").lqi == d.black_box.lqi != d.lqi and d.for_source("gray_box") == d
    with pytest.raises(ConfigError, match=re.escape("design.black_box.lqi.r[1]: expected a finite number > 0")):
        DesignParams(black_box=BlackBoxWeights(lqi=LQIParams(r=(5.0, 0.0))))


def test_the_evaluation_lifts_off_along_a_ramp_from_the_lower_stop() -> None:
    """design.evaluate.liftoff_s: the settling's first samples ramp the elevation reference from the
    rest on the lower stop (-pi/4) to the reference's first value, then hold it; the azimuth and the
    scored samples are the reference without the ramp. More ramp than settling is refused."""
    import math

    from pipeline.control.on_rig import evaluation_reference
    from pipeline.plants.ce150 import CE150Nominal, CE150Params
    from pipeline.control.params import EvaluateParams
    from pipeline.errors import ConfigError

    flat = evaluation_reference(100, 40, 0.05, 3, (-0.4, 0.4), (-1.0, 1.0))
    ramp = evaluation_reference(100, 40, 0.05, 3, (-0.4, 0.4), (-1.0, 1.0), liftoff=20)
    assert np.array_equal(ramp[20:], flat[20:]) and np.array_equal(ramp[:, 1], flat[:, 1])
    assert ramp[0, 0] == -math.pi / 4 and ramp[19, 0] == flat[0, 0] and np.all(np.diff(ramp[:20, 0]) > 0)
    assert np.allclose(np.diff(ramp[:20, 0], 2), 0.0, atol=1e-12)  # linear
    rest = CE150Nominal(CE150Params()).initial_state()  # where the evaluate stage's simulation starts
    assert rest[1] == -math.pi / 4 and not np.any(np.delete(rest, 1))
    with pytest.raises(ControlError, match=re.escape("liftoff: expected 0 to settle = 40 samples, got 41")):
        evaluation_reference(100, 40, 0.05, 3, (-0.4, 0.4), (-1.0, 1.0), liftoff=41)
    with pytest.raises(ConfigError, match=re.escape("design.evaluate.liftoff_s: expected a number of seconds in "
                                                    "[0, settle_s = 2.0], got 3.0")):
        EvaluateParams(settle_s=2.0, liftoff_s=3.0)
