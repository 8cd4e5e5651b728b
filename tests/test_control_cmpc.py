"""The compiled MPC (pipeline.control.cmpc, csrc/): the C model and box-DDP compute what the Python ones do.

* The sources build with ``-Wall -Wextra -Werror`` (gcc, C99).
* The C one-step model and its Jacobians equal :class:`MLPControlModel`'s (1e-12) for both
  activations, increments or not, mean or explicit integration, one or two hidden layers, with
  and without input delay.
* The dynamics' curvature ``weighted_hessian`` (Python) equals central differences of the analytic
  Jacobians, and the C one equals it (1e-12).
* :class:`CBoxDDP` takes the same iterations to the same inputs as :class:`BoxDDP` (1e-9) on random
  instances with active bounds, input-increment weights and a terminal cost, Newton and
  Gauss-Newton passes, and over a warm-started closed loop.
* The C gray box (RK4 with the stops, saturated inputs, RK4-sensitivity Jacobians) equals the Python one
  (1e-12), inside the box and at the stops, with and without delay, and its MPC takes the same
  iterations.
* The solver choice: ``c`` on a model without a C form is refused naming it, ``auto`` falls back to
  NumPy there; a compiler that does not work is a one-line :class:`ControlError`.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.control.cmpc import CBoxDDP, CModel, c_supported, control_library, mpc_solver
from pipeline.control.model import ControlError, DelayedControlModel, GrayBoxControlModel, MLPControlModel
from pipeline.control.mpc import BoxDDP, MPCSettings
from pipeline.models.nnss import NNSSModel

HOVER_X = np.array([0.55, 0.0, 0.0, 0.03, 0.0, 0.0])
HOVER_U = np.array([0.55, 0.03])


def _mlp(seed: int = 0, hidden=(12, 8), activation: str = "tanh", increments: bool = False,
         integration: str = "mean", **kw) -> MLPControlModel:
    torch.manual_seed(seed)
    m = NNSSModel(hidden=list(hidden), activation=activation, increments=increments, integration=integration, **kw)
    if m.n_features == 8:
        m.set_normalisation("inputs", [0.5, 0, 0.9, 0, 0.03, 0, 0.5, 0.03], [0.02, 0.3, 0.05, 0.07, 0.05, 0.2, 0.02, 0.05])
        m.set_normalisation("outputs", [0.5, 0, 0, 0.03, 0], [0.02, 0.3, 0.07, 0.05, 0.2])
    else:  # the net sees (and predicts) phi too: integrated psi and phi, blind to none
        m.set_normalisation("inputs", [0.5, 0, 0.9, 0, 0.03, 0, 0, 0.5, 0.03],
                            [0.02, 0.3, 0.05, 0.07, 0.05, 0.2, 0.5, 0.02, 0.05])
        m.set_normalisation("outputs", [0.5, 0, 0, 0.03, 0, 0], [0.02, 0.3, 0.07, 0.05, 0.2, 0.5])
    return MLPControlModel.from_nnss(m.double())


def test_the_sources_build_without_warnings():
    lib = control_library(werror=True)
    assert lib.rt_model_nx is not None


VARIANTS = [dict(activation="tanh"), dict(activation="sigmoid", increments=True),
            dict(activation="sigmoid", integration="explicit", hidden=(16,)),
            dict(activation="tanh", increments=True, hidden=(6, 5, 4)),
            dict(activation="sigmoid", hidden=(10,), integrated={"phi": "dphi", "psi": "dpsi"}, blind=[])]


@pytest.mark.parametrize("kw", VARIANTS)
@pytest.mark.parametrize("delay", [0, 2])
def test_the_c_model_equals_the_python_model(kw, delay):
    base = _mlp(1, **kw)
    model = DelayedControlModel(base, delay) if delay else base
    c = CModel(model)
    rng = np.random.default_rng(delay)
    for _ in range(5):
        x = np.concatenate([HOVER_X + rng.normal(0, 0.2, 6), np.tile(HOVER_U, delay) + rng.normal(0, 0.1, 2 * delay)])
        u = HOVER_U + rng.normal(0, 0.2, 2)
        xn, A, B = c.step(x, u, jacobians=True)
        xp, Ap, Bp = model.f_and_jacobians(x, u)
        np.testing.assert_allclose(xn, xp, rtol=0, atol=1e-12)
        np.testing.assert_allclose(A, Ap, rtol=0, atol=1e-12)
        np.testing.assert_allclose(B, Bp, rtol=0, atol=1e-12)
        np.testing.assert_allclose(c.step(x, u), xp, rtol=0, atol=1e-12)
        assert np.abs(A).max() > 0.01 and np.abs(B).max() > 1e-4  # not trivially zero


@pytest.mark.parametrize("kw", VARIANTS)
@pytest.mark.parametrize("delay", [0, 2])
def test_the_weighted_hessian_is_the_curvature_in_python_and_c(kw, delay):
    base = _mlp(2, **kw)
    model = DelayedControlModel(base, delay) if delay else base
    rng = np.random.default_rng(10 + delay)
    x = np.concatenate([HOVER_X + rng.normal(0, 0.2, 6), np.tile(HOVER_U, delay) + rng.normal(0, 0.1, 2 * delay)])
    u, lam = HOVER_U + rng.normal(0, 0.2, 2), rng.normal(0, 1, model.nx)
    H = model.weighted_hessian(x, u, lam)
    n, h = model.nx + model.nu, 1e-6
    fd = np.zeros((n, n))       # central differences of the analytic Jacobians, weighted by lam
    for j in range(n):
        e = np.zeros(n)
        e[j] = h
        _, Ap, Bp = model.f_and_jacobians(x + e[:model.nx], u + e[model.nx:])
        _, Am, Bm = model.f_and_jacobians(x - e[:model.nx], u - e[model.nx:])
        fd[:, j] = lam @ (np.hstack([Ap, Bp]) - np.hstack([Am, Bm])) / (2 * h)
    np.testing.assert_allclose(H, fd, rtol=0, atol=1e-7 * max(1.0, np.abs(H).max()))
    assert np.abs(H).max() > 1e-3
    np.testing.assert_allclose(CModel(model).weighted_hessian(x, u, lam), H, rtol=0, atol=1e-12)


GRAY = dict(T_M=0.69, T_T=3.0, tau_g=0.026, K_r=0.00016)     # about the identified gray box


@pytest.mark.parametrize("delay", [0, 2])
def test_the_c_gray_box_equals_the_python_gray_box(delay):
    from pipeline.plants.ce150 import CE150Params

    base = GrayBoxControlModel(CE150Params(**GRAY), substeps=2)
    model = DelayedControlModel(base, delay) if delay else base
    c = CModel(model)
    rng = np.random.default_rng(delay)
    states = [HOVER_X + rng.normal(0, 0.2, 6) for _ in range(4)]
    states.append(np.array([0.1, -0.785, -0.5, 0.0, 0.3, 2.25]))     # at the stops, moving outward
    for x in states:
        z = np.concatenate([x, np.tile(HOVER_U, delay) + rng.normal(0, 0.1, 2 * delay)])
        u = HOVER_U + rng.normal(0, 0.5, 2)                         # sometimes outside [-1, 1]: saturated
        for got, want in zip(c.step(z, u, jacobians=True), model.f_and_jacobians(z, u)):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    s = MPCSettings(horizon=10, q=(100.0, 100.0), r=(1.0, 1.0), r_du=(1.0, 1.0), max_iter=15)
    z = np.concatenate([HOVER_X, np.tile(HOVER_U, delay)])
    py = BoxDDP(model, s).solve(z, [0.3, -0.5], HOVER_U, HOVER_U)
    cc = CBoxDDP(model, s).solve(z, [0.3, -0.5], HOVER_U, HOVER_U)
    assert cc.iterations == py.iterations > 1 and cc.converged == py.converged
    np.testing.assert_allclose(cc.u, py.u, rtol=0, atol=1e-9)


def _instance(rng, model, nx_base: int = 6):
    delay = (model.nx - nx_base) // 2
    x0 = np.concatenate([HOVER_X + rng.normal(0, 0.1, 6), np.tile(HOVER_U, delay)])
    y_ref = rng.uniform([-0.4, -1.0], [0.4, 1.0])
    return x0, y_ref


def _terminal(rng, n: int):
    M = rng.normal(0, 1, (n, n))
    return M @ M.T / n, rng.normal(0, 0.1, n)


@pytest.mark.parametrize("seed", range(6))
def test_the_c_solver_takes_the_python_solvers_iterations(seed):
    rng = np.random.default_rng(seed)
    base = _mlp(seed, **VARIANTS[seed % len(VARIANTS)])
    model = DelayedControlModel(base, seed % 3)
    s = MPCSettings(horizon=8, q=(100.0, 10.0), r=(0.1, 0.1), r_du=(1.0, 0.0) if seed % 2 else (0.0, 0.0),
                    u_low=(0.4, -0.3), u_high=(0.7, 0.3), max_iter=15, second_order=seed % 3 != 2)
    x0, y_ref = _instance(rng, model)
    terminal = _terminal(rng, model.nx + model.nu) if seed % 2 == 0 else None
    py = BoxDDP(model, s).solve(x0, y_ref, HOVER_U, HOVER_U, terminal=terminal)
    cc = CBoxDDP(model, s).solve(x0, y_ref, HOVER_U, HOVER_U, terminal=terminal)
    assert cc.iterations == py.iterations and cc.converged == py.converged
    np.testing.assert_allclose(cc.u, py.u, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cc.x, py.x, rtol=0, atol=1e-9)
    assert cc.cost == pytest.approx(py.cost, rel=1e-10)
    assert np.all(cc.u >= np.array(s.u_low)) and np.all(cc.u <= np.array(s.u_high))
    assert np.any((cc.u == np.array(s.u_low)) | (cc.u == np.array(s.u_high))) or seed % 2  # a bound is active


def test_a_warm_started_closed_loop_is_the_same_in_c():
    model = DelayedControlModel(_mlp(3, activation="sigmoid"), 2)
    s = MPCSettings(horizon=10, q=(100.0, 100.0), r=(1.0, 1.0), r_du=(1.0, 1.0), max_iter=10)
    py, cc = BoxDDP(model, s), CBoxDDP(model, s)
    x = model.extend(HOVER_X, np.tile(HOVER_U, (2, 1)))
    xc, u_py, u_c = x.copy(), HOVER_U.copy(), HOVER_U.copy()
    for k in range(30):
        ref = np.array([0.2, -0.5]) if k < 15 else np.array([-0.1, 0.4])
        u_py = py.step(x, ref, HOVER_U, u_py)
        u_c = cc.step(xc, ref, HOVER_U, u_c)
        np.testing.assert_allclose(u_c, u_py, rtol=0, atol=1e-9)
        np.testing.assert_allclose(cc.u_warm, py.u_warm, rtol=0, atol=1e-9)
        x, xc = model.f(x, u_py), model.f(xc, u_c)
    assert np.abs(x[[1, 5]] - [-0.1, 0.4]).max() < np.abs(HOVER_X[[1, 5]] - [-0.1, 0.4]).max()


class _Linear:
    """A model without a C form."""

    nx, nu, ts = 6, 2, 0.05
    state_names = ("a", "b", "c", "d", "e", "f")
    input_names, output_names, output_index = ("u1", "u2"), ("b", "f"), (1, 5)

    def f(self, x, u):
        return 0.9 * np.asarray(x) + np.concatenate([np.asarray(u), np.zeros(4)])

    def jacobians(self, x, u):
        return 0.9 * np.eye(6), np.vstack([np.eye(2), np.zeros((4, 2))])


def test_the_solver_choice():
    gray = GrayBoxControlModel()
    mlp = _mlp(0)
    s = MPCSettings()
    assert c_supported(mlp) and c_supported(DelayedControlModel(mlp, 1)) and c_supported(gray)
    assert not c_supported(_Linear())
    assert type(mpc_solver(mlp, s, "auto")) is CBoxDDP
    assert type(mpc_solver(gray, s, "auto")) is CBoxDDP
    assert type(mpc_solver(mlp, s, "numpy")) is BoxDDP
    assert type(mpc_solver(_Linear(), s, "auto")) is BoxDDP
    with pytest.raises(ControlError, match="_Linear"):
        mpc_solver(_Linear(), s, "c")
    with pytest.raises(ControlError, match="gray box has no curvature"):
        CModel(gray).weighted_hessian(HOVER_X, HOVER_U, np.ones(6))
    with pytest.raises(ControlError, match="solver: expected one of auto, c, numpy, got 'fast'"):
        mpc_solver(mlp, s, "fast")


def test_a_non_finite_start_is_refused():
    x0 = HOVER_X.copy()
    x0[4], x0[5] = 1e308, 1.797e308           # phi overflows when it integrates dphi
    for solver in (BoxDDP, CBoxDDP):
        with pytest.raises(ControlError, match="non-finite cost"), np.errstate(over="ignore", invalid="ignore"):
            solver(_mlp(0), MPCSettings()).solve(x0, [0, 0], HOVER_U, HOVER_U)


@pytest.fixture
def unbuilt():
    """The library forgotten before and after the test, so the test's environment decides its build."""
    control_library.cache_clear()
    yield
    control_library.cache_clear()


def test_a_missing_compiler_is_one_clear_error(tmp_path, monkeypatch, unbuilt):
    monkeypatch.setenv("RIGTWIN_CACHE_DIR", str(tmp_path))
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    with pytest.raises(ControlError, match="no-such-cc") as e:
        control_library()
    assert "\n" not in str(e.value)
    assert not list(tmp_path.glob("*.so"))


def test_an_unwritable_cache_is_one_clear_error(tmp_path, monkeypatch, unbuilt):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("RIGTWIN_CACHE_DIR", str(blocker / "cache"))
    with pytest.raises(ControlError, match="RIGTWIN_CACHE_DIR") as e:
        control_library()
    assert "\n" not in str(e.value)
