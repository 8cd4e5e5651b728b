"""Box-constrained DDP MPC (pipeline.control.mpc) against independent solutions.

* a linear model with inactive bounds: the DDP solution is the finite-horizon LQ solution, computed here
  by stacking the horizon into one least-squares problem;
* a small nonlinear model with active bounds: the DDP's cost is no worse than SLSQP's (single shooting,
  exact adjoint gradient, same initial guess), and the bounds hold exactly;
* the box QP against a general bound-constrained solver;
* the trained nnss model: saturated inputs stay inside the box, and a receding-horizon closed loop
  (the model as the plant) moves psi and phi to a reference;
* the warm start by shifting (seed 002 eq. 12) and reset();
* bad settings raise ControlError naming the field.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import minimize

from pipeline.control.model import ControlError
from pipeline.control.mpc import BoxDDP, MPCSettings, box_qp, shift

NNSS = Path(__file__).resolve().parents[1] / "models" / "nnss"
HOVER_X = np.array([0.545, -0.09, 0.0, 0.03, 0.0, 0.0])
HOVER_U = np.array([0.545, 0.03])


class LinearModel:
    """``x+ = A x + B u``, outputs = states ``out``."""

    def __init__(self, A: np.ndarray, B: np.ndarray, out: tuple[int, ...]) -> None:
        self.A, self.B = A, B
        self.nx, self.nu = B.shape
        self.ts = 0.1
        self.state_names = tuple(f"x{i}" for i in range(self.nx))
        self.input_names = tuple(f"u{j}" for j in range(self.nu))
        self.output_index = out
        self.output_names = tuple(self.state_names[i] for i in out)

    def f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        return self.A @ x + self.B @ u

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return self.A.copy(), self.B.copy()


class Pendulum:
    """A damped pendulum driven through tanh, and a first-order state ``v`` fed by both inputs."""

    nx, nu, ts = 3, 2, 0.1
    state_names = ("theta", "omega", "v")
    input_names = ("u1", "u2")
    output_index = (0, 2)
    output_names = ("theta", "v")

    def f(self, x: np.ndarray, u: np.ndarray) -> np.ndarray:
        th, om, v = x
        t = self.ts
        return np.array([th + t * om,
                         om + t * (-4.0 * np.sin(th) - 0.5 * om + 2.0 * np.tanh(u[0]) + 0.5 * u[1]),
                         v + t * (-v + np.tanh(u[1]) + 0.5 * u[0] * np.cos(th))])

    def jacobians(self, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        th, om, v = x
        t = self.ts
        A = np.array([[1.0, t, 0.0],
                      [-4.0 * t * np.cos(th), 1.0 - 0.5 * t, 0.0],
                      [-0.5 * t * u[0] * np.sin(th), 0.0, 1.0 - t]])
        B = np.array([[0.0, 0.0],
                      [2.0 * t / np.cosh(u[0]) ** 2, 0.5 * t],
                      [0.5 * t * np.cos(th), t / np.cosh(u[1]) ** 2]])
        return A, B


def simulate(model, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
    x = [np.asarray(x0, float)]
    for ui in u:
        x.append(model.f(x[-1], ui))
    return np.array(x)


def objective(model, s: MPCSettings, x0, y_ref, u_ref, u_prev, u: np.ndarray) -> float:
    """The MPC cost written out independently of the controller."""
    x = simulate(model, x0, u)
    e = x[1:, list(model.output_index)] - y_ref
    du = np.diff(np.vstack([u_prev, u]), axis=0)
    return float(np.sum(np.array(s.q) * e ** 2) + np.sum(np.array(s.r) * (u - u_ref) ** 2)
                 + np.sum(np.array(s.r_du) * du ** 2))


def objective_gradient(model, s: MPCSettings, x0, y_ref, u_ref, u_prev, u: np.ndarray) -> np.ndarray:
    """Exact gradient of :func:`objective` wrt ``u`` by the adjoint (reverse) recursion."""
    q, r, rdu = (np.array(v) for v in (s.q, s.r, s.r_du))
    out = list(model.output_index)
    x = simulate(model, x0, u)
    H = len(u)
    du = np.diff(np.vstack([u_prev, u]), axis=0)
    grad = 2.0 * r * (u - u_ref) + 2.0 * rdu * du
    grad[:-1] -= 2.0 * rdu * du[1:]
    lam = np.zeros(model.nx)                          # dJ/dx(i+1), accumulated backwards
    for i in range(H - 1, -1, -1):
        lam[out] += 2.0 * q * (x[i + 1, out] - y_ref[i])
        A, B = model.jacobians(x[i], u[i])
        grad[i] += B.T @ lam
        lam = A.T @ lam
    return grad


def test_pendulum_jacobians_match_finite_differences():
    m, rng = Pendulum(), np.random.default_rng(3)
    x, u = rng.standard_normal(3), rng.standard_normal(2)
    A, B = m.jacobians(x, u)
    z, h = np.r_[x, u], 1e-6
    J = np.column_stack([(m.f(*np.split(z + h * e, [3])) - m.f(*np.split(z - h * e, [3]))) / (2 * h)
                         for e in np.eye(5)])
    np.testing.assert_allclose(np.c_[A, B], J, atol=1e-8)


# ------------------------------------------------------------------------ 1. the LQ solution


def lq_solution(model: LinearModel, s: MPCSettings, x0, y_ref, u_ref, u_prev) -> np.ndarray:
    """Unconstrained finite-horizon LQ: the horizon stacked into one weighted least-squares problem."""
    A, B, H, nu = model.A, model.B, s.horizon, model.nu
    C = np.eye(model.nx)[list(model.output_index)]
    ny = C.shape[0]
    G = np.zeros((H * ny, H * nu))                    # Y = G U + h
    h = np.zeros(H * ny)
    Ai = np.eye(model.nx)
    powers = [np.eye(model.nx)]
    for _ in range(H):
        powers.append(A @ powers[-1])
    for i in range(1, H + 1):
        Ai = powers[i]
        h[(i - 1) * ny:i * ny] = C @ Ai @ x0
        for j in range(i):
            G[(i - 1) * ny:i * ny, j * nu:(j + 1) * nu] = C @ powers[i - 1 - j] @ B
    D = np.eye(H * nu) - np.eye(H * nu, k=-nu)        # du = D U - d0
    d0 = np.zeros(H * nu)
    d0[:nu] = u_prev
    wq, wr, wd = (np.sqrt(np.tile(v, H)) for v in (s.q, s.r, s.r_du))
    M = np.vstack([wq[:, None] * G, np.diag(wr), wd[:, None] * D])
    rhs = np.concatenate([wq * (y_ref.ravel() - h), wr * u_ref.ravel(), wd * d0])
    return np.linalg.lstsq(M, rhs, rcond=None)[0].reshape(H, nu)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_linear_model_with_inactive_bounds_gives_the_lq_solution(seed):
    rng = np.random.default_rng(seed)
    nx, nu, H = 4, 2, 8
    model = LinearModel(np.eye(nx) + 0.15 * rng.standard_normal((nx, nx)), 0.5 * rng.standard_normal((nx, nu)),
                        (0, 2))
    s = MPCSettings(horizon=H, q=(2.0, 0.5), r=(0.1, 0.3), r_du=(0.2, 0.05), u_low=(-1e6, -1e6),
                    u_high=(1e6, 1e6))
    x0, y_ref = rng.standard_normal(nx), rng.standard_normal((H, 2))
    u_ref, u_prev = 0.3 * rng.standard_normal((H, nu)), rng.standard_normal(nu)
    sol = BoxDDP(model, s).solve(x0, y_ref, u_ref, u_prev, u_init=rng.standard_normal((H, nu)))
    u_lq = lq_solution(model, s, x0, y_ref, u_ref, u_prev)
    assert sol.converged
    np.testing.assert_allclose(sol.u, u_lq, rtol=0, atol=1e-8)
    np.testing.assert_allclose(sol.x, simulate(model, x0, u_lq), rtol=0, atol=1e-8)
    assert sol.cost == pytest.approx(objective(model, s, x0, y_ref, u_ref, u_prev, u_lq), rel=1e-10)


def test_a_constant_reference_row_is_repeated_over_the_horizon():
    rng = np.random.default_rng(4)
    model = LinearModel(np.eye(3) + 0.1 * rng.standard_normal((3, 3)), rng.standard_normal((3, 1)), (1,))
    s = MPCSettings(horizon=5, q=(1.0,), r=(0.1,), r_du=(0.0,), u_low=(-1e3,), u_high=(1e3,))
    ctrl, x0 = BoxDDP(model, s), rng.standard_normal(3)
    a = ctrl.solve(x0, [0.5], [0.2], [0.0])
    b = ctrl.solve(x0, np.full((5, 1), 0.5), np.full((5, 1), 0.2), [0.0])
    np.testing.assert_array_equal(a.u, b.u)


# ------------------------------------------------------------------------ 2. active bounds vs SLSQP


@pytest.mark.parametrize("seed", range(6))
def test_nonlinear_model_with_active_bounds_is_no_worse_than_slsqp(seed):
    rng = np.random.default_rng(100 + seed)
    model, H = Pendulum(), 12
    s = MPCSettings(horizon=H, q=(1.0, 2.0), r=(0.05, 0.02), r_du=(0.02, 0.0), u_low=(-0.4, -0.3),
                    u_high=(0.4, 0.5), max_iter=200, tol=1e-12)
    x0 = rng.uniform(-1.0, 1.0, 3)
    y_ref = rng.uniform(-1.5, 1.5, (H, 2))            # far enough that the inputs saturate
    u_ref = 0.1 * rng.standard_normal((H, 2))
    u_prev = rng.uniform(s.u_low, s.u_high)
    u0 = np.clip(u_ref, s.u_low, s.u_high)            # the same initial guess for both
    sol = BoxDDP(model, s).solve(x0, y_ref, u_ref, u_prev, u_init=u0)

    args = (model, s, x0, y_ref, u_ref, u_prev)
    ref = minimize(lambda v: objective(*args, v.reshape(H, 2)), u0.ravel(), method="SLSQP",
                   jac=lambda v: objective_gradient(*args, v.reshape(H, 2)).ravel(),
                   bounds=list(zip(np.tile(s.u_low, H), np.tile(s.u_high, H))),
                   options={"ftol": 1e-14, "maxiter": 2000})
    assert ref.success, ref.message

    low, high = np.array(s.u_low), np.array(s.u_high)
    assert np.all(sol.u >= low) and np.all(sol.u <= high)
    assert np.sum((sol.u == low) | (sol.u == high)) >= 4          # bounds active, met exactly
    assert sol.converged
    assert sol.cost <= ref.fun * (1.0 + 1e-6) + 1e-12
    assert sol.cost == pytest.approx(objective(*args, sol.u), rel=1e-12)
    np.testing.assert_allclose(sol.x, simulate(model, x0, sol.u), rtol=0, atol=1e-12)


def test_the_objective_gradient_used_for_slsqp_is_exact():
    rng = np.random.default_rng(7)
    model, H = Pendulum(), 6
    s = MPCSettings(horizon=H, q=(1.0, 2.0), r=(0.05, 0.02), r_du=(0.02, 0.1))
    args = (model, s, rng.standard_normal(3), rng.standard_normal((H, 2)), rng.standard_normal((H, 2)),
            rng.standard_normal(2))
    u = rng.standard_normal((H, 2))
    g = objective_gradient(*args, u)
    fd = np.zeros_like(u)
    for idx in np.ndindex(u.shape):
        e = np.zeros_like(u)
        e[idx] = 1e-6
        fd[idx] = (objective(*args, u + e) - objective(*args, u - e)) / 2e-6
    np.testing.assert_allclose(g, fd, atol=1e-7)


@pytest.mark.parametrize("seed", range(20))
def test_box_qp_matches_a_general_bound_constrained_solver(seed):
    rng = np.random.default_rng(seed)
    n = 1 + seed % 4
    M = rng.standard_normal((n, n))
    H = M @ M.T + 0.1 * np.eye(n)
    g = 3.0 * rng.standard_normal(n)
    lower, upper = -rng.uniform(0.0, 1.0, n), rng.uniform(0.0, 1.0, n)
    res = box_qp(H, g, lower, upper, np.zeros(n))
    assert res.ok
    assert np.all(res.x >= lower) and np.all(res.x <= upper)
    qp = lambda v: 0.5 * v @ H @ v + g @ v  # noqa: E731
    ref = minimize(qp, np.zeros(n), jac=lambda v: H @ v + g, method="L-BFGS-B", bounds=list(zip(lower, upper)),
                   options={"ftol": 1e-15, "gtol": 1e-12})
    assert qp(res.x) <= ref.fun + 1e-10
    # the free set: inside the box or at a bound with no gradient pushing out; its inverse is H_ff^-1
    grad = H @ res.x + g
    np.testing.assert_allclose(grad[res.free], 0.0, atol=1e-9)
    if res.free.any():
        np.testing.assert_allclose(res.H_free_inv @ H[np.ix_(res.free, res.free)], np.eye(res.free.sum()),
                                   atol=1e-9)


def test_box_qp_reports_a_non_positive_definite_free_block():
    H = np.array([[1.0, 0.0], [0.0, -1.0]])
    assert not box_qp(H, np.array([0.1, 0.1]), -np.ones(2), np.ones(2), np.zeros(2)).ok


# ------------------------------------------------------------------------ 3. the nnss model


@pytest.fixture(scope="module")
def nnss():
    if not (NNSS / "config.json").is_file():
        pytest.skip(f"no trained nnss model at {NNSS}")
    from pipeline.control.model import MLPControlModel
    from pipeline.models import load_model

    return MLPControlModel.from_nnss(load_model(NNSS))


@pytest.mark.parametrize("u_low, u_high, n_saturated", [
    ((-1.0, -1.0), (1.0, 1.0), 1),                     # the rig's range
    ((0.45, -0.15), (0.65, 0.2), 10),                  # about the range the model was trained on
])
def test_nnss_far_reference_saturates_inside_the_bounds(nnss, u_low, u_high, n_saturated):
    s = MPCSettings(u_low=u_low, u_high=u_high)
    sol = BoxDDP(nnss, s).solve(HOVER_X, [1.0, 2.0], HOVER_U, HOVER_U)
    low, high = np.array(s.u_low), np.array(s.u_high)
    assert np.all(sol.u >= low) and np.all(sol.u <= high)
    assert np.sum((sol.u == low) | (sol.u == high)) >= n_saturated       # saturated, exactly at the bound
    assert np.isfinite(sol.cost)
    np.testing.assert_allclose(sol.x, simulate(nnss, HOVER_X, sol.u), rtol=0, atol=1e-12)


@pytest.mark.slow
def test_nnss_closed_loop_moves_to_the_reference(nnss):
    s = MPCSettings()
    ctrl = BoxDDP(nnss, s)
    y_ref = np.array([0.1, 0.2])
    out = list(nnss.output_index)
    x, u = HOVER_X.copy(), HOVER_U.copy()
    err0 = np.abs(x[out] - y_ref)
    for _ in range(60):
        u = ctrl.step(x, y_ref, HOVER_U, u)
        assert np.all(u >= np.array(s.u_low)) and np.all(u <= np.array(s.u_high))
        x = nnss.f(x, u)
    err = np.abs(x[out] - y_ref)
    assert np.all(err < 0.25 * err0), (err, err0)


# ------------------------------------------------------------------------ 4. warm start by shifting


def test_step_warm_starts_from_the_shifted_solution_and_reset_clears_it():
    rng = np.random.default_rng(11)
    model, H = Pendulum(), 10
    s = MPCSettings(horizon=H, q=(1.0, 1.0), r=(0.05, 0.05), r_du=(0.05, 0.05), u_low=(-0.5, -0.5),
                    u_high=(0.5, 0.5), max_iter=50, tol=1e-9)
    ctrl = BoxDDP(model, s)
    assert ctrl.u_warm is None
    x, u, y_ref, u_ref = np.array([0.3, 0.0, -0.2]), np.zeros(2), np.array([0.8, 0.3]), np.zeros(2)
    u = ctrl.step(x, y_ref, u_ref, u)
    first = ctrl.last_solution
    np.testing.assert_array_equal(u, first.u[0])
    np.testing.assert_array_equal(ctrl.u_warm, np.vstack([first.u[1:], first.u[-1:]]))
    np.testing.assert_array_equal(ctrl.u_warm, shift(first.u))

    warm_iters, cold_iters = [], []
    for _ in range(8):
        x = model.f(x, u) + 1e-3 * rng.standard_normal(3)
        guess = ctrl.u_warm.copy()
        expected = BoxDDP(model, s).solve(x, y_ref, u_ref, u, u_init=guess)
        cold = BoxDDP(model, s).solve(x, y_ref, u_ref, u)
        u = ctrl.step(x, y_ref, u_ref, u)
        np.testing.assert_array_equal(ctrl.last_solution.u, expected.u)      # step() used the shifted guess
        warm_iters.append(ctrl.last_solution.iterations)
        cold_iters.append(cold.iterations)
    assert sum(warm_iters) < sum(cold_iters)

    ctrl.reset()
    assert ctrl.u_warm is None and ctrl.last_solution is None
    u_cold = ctrl.step(x, y_ref, u_ref, u)
    np.testing.assert_array_equal(u_cold, BoxDDP(model, s).solve(x, y_ref, u_ref, u).u[0])


# ------------------------------------------------------------------------ 5. bad settings


@pytest.mark.parametrize("kwargs, field", [
    ({"horizon": 0}, "horizon"),
    ({"horizon": 2.5}, "horizon"),
    ({"horizon": True}, "horizon"),
    ({"q": (1.0, -1.0)}, "q"),
    ({"r": (-0.1, 0.1)}, "r"),
    ({"r_du": (0.0, -1e-9)}, "r_du"),
    ({"q": (float("nan"), 1.0)}, "q"),
    ({"u_high": (1.0, float("nan"))}, "u_high"),
    ({"u_low": (float("-inf"), -1.0)}, "u_low"),
    ({"u_low": (0.5, -1.0), "u_high": (0.4, 1.0)}, "u_low"),
    ({"u_high": (1.0, 1.0, 1.0)}, "u_high"),
    ({"r": (0.1,)}, "r"),
    ({"q": ()}, "q"),
    ({"q": "ab"}, "q"),
    ({"max_iter": 0}, "max_iter"),
    ({"tol": -1.0}, "tol"),
    ({"tol": float("nan")}, "tol"),
    ({"mu0": -1.0}, "mu0"),
    ({"mu_factor": 1.0}, "mu_factor"),
    ({"ls_factor": 1.0}, "ls_factor"),
    ({"ls_steps": 0}, "ls_steps"),
])
def test_bad_settings_raise_naming_the_field(kwargs, field):
    with pytest.raises(ControlError, match=rf"^MPCSettings\.{field}: expected") as info:
        MPCSettings(**kwargs)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("kwargs, field", [
    ({"q": (1.0, 1.0, 1.0)}, "q"),
    ({"q": (1.0,)}, "q"),
])
def test_settings_that_do_not_fit_the_model_raise(kwargs, field):
    with pytest.raises(ControlError, match=rf"^MPCSettings\.{field}: expected 2 weights"):
        BoxDDP(Pendulum(), MPCSettings(**kwargs))


def test_settings_with_the_wrong_number_of_inputs_raise():
    model = LinearModel(np.eye(2), np.ones((2, 1)), (0, 1))
    with pytest.raises(ControlError, match=r"^MPCSettings\.r: expected 1 values"):
        BoxDDP(model, MPCSettings())


@pytest.mark.parametrize("call, name", [
    (lambda c: c.solve(np.zeros(2), [0.0, 0.0], [0.0, 0.0], [0.0, 0.0]), "x0"),
    (lambda c: c.solve(np.zeros(3), [0.0, 0.0, 0.0], [0.0, 0.0], [0.0, 0.0]), "y_ref"),
    (lambda c: c.solve(np.zeros(3), [0.0, 0.0], np.zeros((3, 2)), [0.0, 0.0]), "u_ref"),
    (lambda c: c.solve(np.zeros(3), [0.0, 0.0], [0.0, 0.0], [np.nan, 0.0]), "u_prev"),
    (lambda c: c.solve(np.zeros(3), [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], u_init=np.zeros(2)), "u_init"),
])
def test_bad_arguments_raise(call, name):
    with pytest.raises(ControlError, match=rf"^BoxDDP: {name}: expected"):
        call(BoxDDP(Pendulum(), MPCSettings(horizon=4)))


@pytest.mark.parametrize("seed", [0, 1])
def test_the_riccati_terminal_cost_makes_the_first_move_the_infinite_horizon_one(seed):
    """With ``P_T`` of :func:`lq_terminal` the horizon no longer matters on a linear model: the
    Riccati recursion stands still, the first-step gain is the same for 1 and 12 stages, and the
    DDP (bounds inactive, reference 0) gives ``u(0) = -K [x0; u_prev]`` with it."""
    from pipeline.control.design import lq_first_gain, lq_terminal

    rng = np.random.default_rng(seed)
    nx, nu = 4, 2
    A, B = np.eye(nx) + 0.15 * rng.standard_normal((nx, nx)), 0.5 * rng.standard_normal((nx, nu))
    q, r, r_du = (2.0, 0.5), (0.1, 0.3), (0.2, 0.05)
    P = lq_terminal(A, B, (0, 2), q, r, r_du)
    K1 = lq_first_gain(A, B, (0, 2), q, r, r_du, 1, terminal=P)
    K12 = lq_first_gain(A, B, (0, 2), q, r, r_du, 12, terminal=P)
    np.testing.assert_allclose(K1, K12, rtol=0, atol=1e-8)
    Az = np.block([[A, np.zeros((nx, nu))], [np.zeros((nu, nx + nu))]])
    Bz = np.vstack([B, np.eye(nu)])
    assert np.max(np.abs(np.linalg.eigvals(Az - Bz @ K1))) < 1.0  # the infinite-horizon LQ loop is stable
    H = 6
    s = MPCSettings(horizon=H, q=q, r=r, r_du=r_du, u_low=(-1e6, -1e6), u_high=(1e6, 1e6), max_iter=50)
    x0, u_prev = rng.standard_normal(nx), rng.standard_normal(nu)
    ddp = BoxDDP(LinearModel(A, B, (0, 2)), s)
    sol = ddp.solve(x0, np.zeros(2), np.zeros(nu), u_prev, terminal=(P, np.zeros(nx + nu)))
    assert sol.converged
    np.testing.assert_allclose(sol.u[0], -K1 @ np.concatenate([x0, u_prev]), rtol=0, atol=1e-7)
    plain = ddp.solve(x0, np.zeros(2), np.zeros(nu), u_prev)  # without it the short horizon's move differs
    assert np.max(np.abs(plain.u[0] - sol.u[0])) > 1e-4
    with pytest.raises(ControlError, match="terminal: expected a finite"):
        ddp.solve(x0, np.zeros(2), np.zeros(nu), u_prev, terminal=(np.eye(3), np.zeros(nx + nu)))
    with pytest.raises(ControlError, match="positive semi-definite"):
        ddp.solve(x0, np.zeros(2), np.zeros(nu), u_prev, terminal=(-np.eye(nx + nu), np.zeros(nx + nu)))


def test_the_integral_makes_the_mpc_offset_free_on_a_plant_with_a_weaker_main_rotor():
    """``design.mpc.ki`` (pipeline.control.closed_loop.mpc_integral_gains; docs/control.md, MPC): the
    datasheet gray box's MPC on a plant whose main rotor gives 20 % less thrust (a1, b1 x 0.8, the
    evaluation's perturbed truth) sags under a held elevation reference without it, and holds the
    reference with it; on the design's own plant the integral changes next to nothing."""
    import dataclasses

    from pipeline.control.closed_loop import make_controller, run_closed_loop
    from pipeline.control.design import design_controllers
    from pipeline.control.model import GrayBoxControlModel
    from pipeline.control.params import DesignParams, MPCParams

    from pipeline.plants.ce150 import CE150Params

    model, base = GrayBoxControlModel(substeps=2), CE150Params()
    weak = GrayBoxControlModel(dataclasses.replace(base, a1=0.8 * base.a1, b1=0.8 * base.b1), substeps=2)
    ref = np.tile([0.2, 0.0], (400, 1))
    mean_err = {}
    for ki in (0.0, 0.5):
        p = DesignParams(grid=(-0.1, 0.1, 0.3), delay_samples=0, mpc=MPCParams(ki=(ki, 0.0)))
        doc = design_controllers(model, p, "gray_box")["mpc"]
        assert doc["status"] == "accepted" and doc["ki"] == [ki, 0.0]
        for name, plant in (("own", model), ("weak", weak)):
            x0 = np.asarray(doc["operating_points"][2]["x0"], float)
            res = run_closed_loop(make_controller(doc, model), plant, x0, ref, 0.05, (1e-3, 1e-3), 0,
                                  np.array([-1.0, -1.0]), np.array([1.0, 1.0]), score_from=200)
            mean_err[ki, name] = float(np.mean(res.ref[200:, 0] - res.y[200:, 0]))
    assert mean_err[0.0, "weak"] > 0.02                       # it sags under the reference
    assert abs(mean_err[0.5, "weak"]) < 0.1 * mean_err[0.0, "weak"]  # offset-free
    assert abs(mean_err[0.5, "own"]) < 2e-3 and abs(mean_err[0.0, "own"]) < 2e-3, mean_err


def test_integral_gains_must_pair_outputs_with_inputs():
    from pipeline.control.closed_loop import mpc_integral_gains

    doc = {"output_index": [1, 5], "u_low": [-1.0, -1.0]}
    assert mpc_integral_gains(doc | {"ki": [0.0, 0.0]}) is None and mpc_integral_gains(doc) is None
    np.testing.assert_array_equal(mpc_integral_gains(doc | {"ki": [0.5, 0.0]}), [0.5, 0.0])
    with pytest.raises(ControlError, match=r"mpc: ki: expected 2 gains"):
        mpc_integral_gains(doc | {"ki": [0.5]})


@pytest.mark.parametrize("seed", range(3))
def test_the_reference_gain_is_how_the_first_input_moves_with_a_shifted_reference(seed):
    """``G`` of :func:`lq_first_gains` against the DDP on a linear model (bounds inactive, the Riccati
    terminal cost with its point's outputs at the reference): shifting the outputs' reference by
    ``dr`` moves the first input by ``G dr``, from any state; the horizon's terminal cost included."""
    from pipeline.control.design import lq_first_gains, lq_terminal

    rng = np.random.default_rng(seed)
    nx, nu, H = 4, 2, 6
    A, B = np.eye(nx) + 0.15 * rng.standard_normal((nx, nx)), 0.5 * rng.standard_normal((nx, nu))
    q, r, r_du, out = (2.0, 0.5), (0.1, 0.3), (0.2, 0.05), (0, 2)
    P = lq_terminal(A, B, out, q, r, r_du)
    K, G = lq_first_gains(A, B, out, q, r, r_du, H, terminal=P)
    s = MPCSettings(horizon=H, q=q, r=r, r_du=r_du, u_low=(-1e6, -1e6), u_high=(1e6, 1e6), max_iter=50)
    ddp = BoxDDP(LinearModel(A, B, out), s)
    x0, u_prev, dr = rng.standard_normal(nx), rng.standard_normal(nu), rng.standard_normal(2)
    z_T = np.zeros(nx + nu)
    z_T[list(out)] = dr
    sol = ddp.solve(x0, dr, np.zeros(nu), u_prev, terminal=(P, z_T))
    assert sol.converged
    np.testing.assert_allclose(sol.u[0], -K @ np.concatenate([x0, u_prev]) + G @ dr, rtol=0, atol=1e-7)
    K0, G0 = lq_first_gains(A, B, out, q, r, r_du, H)  # and without a terminal cost
    plain = ddp.solve(x0, dr, np.zeros(nu), u_prev)
    np.testing.assert_allclose(plain.u[0], -K0 @ np.concatenate([x0, u_prev]) + G0 @ dr, rtol=0, atol=1e-7)


def test_an_mpc_whose_integral_destabilises_the_loop_is_refused_naming_the_point():
    """The design stage checks the MPC's loop with its integral (:func:`mpc_extended_poles`): the
    default gain gives a stable loop with a pole per integrated output; a gain 200 times larger is
    refused, the point named."""
    from pipeline.control.design import design_controllers
    from pipeline.control.model import GrayBoxControlModel
    from pipeline.control.params import DesignParams, MPCParams

    model = GrayBoxControlModel(substeps=2)
    ok = design_controllers(model, DesignParams(grid=(-0.1, 0.1), delay_samples=0), "gray_box")["mpc"]
    plain = design_controllers(model, DesignParams(grid=(-0.1, 0.1), delay_samples=0, mpc=MPCParams(ki=(0.0, 0.0))),
                               "gray_box")["mpc"]
    assert ok["status"] == "accepted" and plain["status"] == "accepted"
    assert len(ok["points"][0]["poles"]) == len(plain["points"][0]["poles"]) + 1  # psi's integral (phi's gain is 0)
    bad = design_controllers(model, DesignParams(grid=(-0.1, 0.1), delay_samples=0, mpc=MPCParams(ki=(100.0, 0.0))),
                             "gray_box")["mpc"]
    assert bad["status"] == "refused" and "psi = -0.1" in bad["reason"], bad.get("reason")
