"""Box-constrained DDP model-predictive control (control-limited DDP, Tassa, Mansard & Todorov 2014).

Contract
--------
:class:`BoxDDP` minimises, over the inputs ``u(0) .. u(H-1)`` of a :class:`~pipeline.control.model.ControlModel`
with ``x(0) = x0`` and ``x(i+1) = f(x(i), u(i))``::

    J = sum_{i=1..H}   (y(i) - y_ref(i))^T Q    (y(i) - y_ref(i))       y(i) = x(i)[output_index]
      + sum_{i=0..H-1} (u(i) - u_ref(i))^T R    (u(i) - u_ref(i))
      + sum_{i=0..H-1} du(i)^T            R_du  du(i)                   du(i) = u(i) - u(i-1), u(-1) = u_prev

      + (z(H) - z_T)^T P_T (z(H) - z_T)                                z(H) = [x(H); u(H-1)]   (optional)

subject to ``u_low <= u(i) <= u_high`` (``Q``, ``R``, ``R_du`` diagonal: :class:`MPCSettings` ``q``, ``r``,
``r_du``). The terminal cost ``P_T`` (``terminal=(P_T, z_T)`` of :meth:`BoxDDP.solve` / :meth:`BoxDDP.step`)
is the cost-to-go of the problem's infinite tail on a linearisation (:func:`pipeline.control.design.
lq_terminal`, the Riccati solution): with it the horizon's first move is the infinite-horizon one where
no bound is active, so a short horizon does not lose stability. Every returned input lies inside the box exactly (inputs are clipped with ``np.clip``, so an
active bound is met to the last bit). ``y_ref`` row ``i-1`` is the reference of ``y(i)``; ``u_ref`` row
``i`` that of ``u(i)``; a single row is repeated over the horizon. :meth:`BoxDDP.solve` is one open-loop
solve; :meth:`BoxDDP.step` the receding-horizon law: it solves warm-started from the previous solution
shifted by one sample (seed paper 002 eq. 12: drop the first input, repeat the last), keeps the solution
and returns its first input; :meth:`BoxDDP.reset` clears the warm start (``BoxDDP.u_warm``, the initial
guess of the next :meth:`step`, ``None`` when cold). A cold start is ``u_ref`` clipped to the box.

The input-increment term ``R_du`` is handled by **augmenting the state** with the previous input:
``z(i) = [x(i); p(i)]``, ``p(i) = u(i-1)``, ``p(0) = u_prev``, ``z(i+1) = [f(x(i), u(i)); u(i)]``. The stage
cost ``l_i(z, u)`` then depends on ``(z(i), u(i))`` only, and the DDP below is the textbook one on
``n = nx + nu`` states (when ``R_du = 0`` the ``p`` rows of the value function stay zero).

Algorithm (DDP: exact second derivatives of the quadratic cost, the dynamics' curvature where the model has it)
--------------------------------------------------------------------------------------------------------------
1. **Initial rollout**: ``u = clip(u_init)``; simulate ``x``; cost ``J``.
2. **Linearise** ``A(i), B(i) = df/dx, df/du`` along ``(x, u)`` (one ``f_and_jacobians`` call a stage when
   the model has it, else ``jacobians``; the rollouts call ``f`` only). ``Fz = [[A, 0], [0, 0]]``,
   ``Fu = [[B], [I]]``. The stage cost's derivatives: ``lz = [2 C^T Q e(i); -2 R_du du(i)]`` (no ``x`` term at
   ``i = 0``), ``lu = 2 R (u(i) - u_ref(i)) + 2 R_du du(i)``, ``lzz = diag(2 C^T Q C, 2 R_du)``,
   ``luz = [0, -2 R_du]``, ``luu = 2 (R + R_du)``; ``C`` selects the outputs, ``e(i) = y(i) - y_ref(i)``.
   **Newton pass** (``MPCSettings.second_order``, the default, for a model with ``weighted_hessian``: the
   nnss network, delayed or not): the dynamics' curvature ``H(i) = d^2 (Vx(i+1) . f) / d[x, u]^2`` is
   added to ``Qxx``, ``Quu`` and ``Qux`` below (the full DDP of Mayne / Tassa; it converges in a few
   iterations where the Gauss-Newton pass, without it, converges linearly: on the trained model
   ~3-4 against ~50 for the same solution). Where the Newton pass fails (a free block of ``Quu`` not
   positive definite, or its line search finds no decrease) the same iteration retries with the
   Gauss-Newton pass before the regularisation is raised.
3. **Backward pass** from ``V_H`` (the output cost of ``x(H)``), for ``i = H-1 .. 0``::

       Qz  = lz  + Fz^T Vz'            Qu  = lu  + Fu^T Vz'
       Qzz = lzz + Fz^T Vzz' Fz        Quu = luu + Fu^T Vzz' Fu        Quz = luz + Fu^T Vzz' Fz

   The feedforward ``k`` solves the box QP ``min_d 0.5 d^T (Quu + mu I) d + Qu^T d`` over
   ``u_low - u(i) <= d <= u_high - u(i)`` by projected Newton (:func:`box_qp`, Tassa 2014 Algorithm 1,
   warm-started from the previous iteration's ``k``); the feedback ``K`` acts on the free inputs only:
   ``K_f = -(Quu + mu I)_ff^{-1} Quz_f``, ``K_c = 0`` on the clamped set (clamped: at a bound with the
   gradient pushing outward). A failed Cholesky of the free block (not positive definite) raises ``mu``
   and restarts the pass. The regularisation is on ``Quu`` (Tassa's ``regType`` 1), not on ``Vzz``. Then,
   with the unregularised ``Quu``::

       Vz  = Qz  + K^T Quu k + K^T Qu + Quz^T k
       Vzz = Qzz + K^T Quu K + K^T Quz + Quz^T K          (symmetrised)
       dV += (k^T Qu, 0.5 k^T Quu k)

4. **Converged?** If the predicted decrease ``-(dV1 + dV2)`` at full step is ``<= tol * J``, stop.
5. **Forward pass** with a backtracking line search ``alpha = 1, ls_factor, ls_factor^2, ...``
   (``ls_steps`` tries): ``u(i) = clip(u(i) + alpha k(i) + K(i) (z_new(i) - z(i)))``; accept when the
   actual decrease is at least ``ls_accept`` times the predicted ``-(alpha dV1 + alpha^2 dV2)``.
6. **Regularisation** (Levenberg-Marquardt, Tassa 2012 schedule): on a non-PD free block or a failed line
   search ``dmu = max(dmu * mu_factor, mu_factor)``, ``mu = max(mu * dmu, mu_min)``; stop unconverged above
   ``mu_max``. On an accepted step ``dmu = min(dmu / mu_factor, 1 / mu_factor)``, ``mu = mu * dmu`` (0 below
   ``mu_min``).
7. **Stop** when the relative cost decrease of an accepted step is ``< tol`` (converged) or after
   ``max_iter`` iterations (backward passes; not converged: the best inputs found are returned, inside
   the box, with ``converged = False``).

Gauss-Newton alone (a model without ``weighted_hessian``, e.g. the gray box, or ``second_order=False``)
converges linearly where the tracking residuals are large and the model curved; ``max_iter`` then
bounds the work. :mod:`pipeline.control.cmpc` runs the same iterations in C (``CBoxDDP``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.control.model import ControlError, ControlModel

__all__ = ["MPCSettings", "MPCSolution", "BoxDDP", "BoxQPResult", "box_qp", "shift"]

_W = "MPCSettings"


def _as_floats(name: str, value: Any) -> tuple[float, ...]:
    if isinstance(value, (str, bytes)):
        raise ControlError(f"{_W}.{name}: expected a sequence of numbers, got {value!r}")
    try:
        out = tuple(float(v) for v in value)
    except (TypeError, ValueError):
        raise ControlError(f"{_W}.{name}: expected a sequence of numbers, got {value!r}") from None
    if not out:
        raise ControlError(f"{_W}.{name}: expected at least one value, got {value!r}")
    if not all(math.isfinite(v) for v in out):
        raise ControlError(f"{_W}.{name}: expected finite values, got {out}")
    return out


def _check_int(name: str, value: Any, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ControlError(f"{_W}.{name}: expected an integer >= {low}, got {value!r}")


def _check_float(name: str, value: Any, low: float, high: float = math.inf, *, open_low: bool = False,
                 open_high: bool = False) -> None:
    ok = isinstance(value, (int, float, np.floating, np.integer)) and not isinstance(value, bool)
    ok = ok and math.isfinite(float(value)) and (value > low if open_low else value >= low)
    ok = ok and (value < high if open_high else value <= high)
    if not ok:
        lo, hi = ("(" if open_low else "[") + f"{low}", f"{high}" + (")" if open_high else "]")
        raise ControlError(f"{_W}.{name}: expected a finite number in {lo}, {hi}, got {value!r}")


@dataclass(frozen=True)
class MPCSettings:
    """Horizon, diagonal weights, input box and solver settings; the defaults fit the CE 150 (2 outputs, 2 inputs)."""

    horizon: int = 10                          # n_p, prediction horizon (steps)
    q: tuple[float, ...] = (1.0, 1.0)          # diag Q_MPC, one per model output
    r: tuple[float, ...] = (0.01, 0.01)        # diag R_MPC on u - u_ref, one per input
    r_du: tuple[float, ...] = (0.0, 0.0)       # diag weight on u(i) - u(i-1) (u(-1) = u_prev)
    u_low: tuple[float, ...] = (-1.0, -1.0)
    u_high: tuple[float, ...] = (1.0, 1.0)
    max_iter: int = 20                         # DDP iterations (backward passes)
    tol: float = 1e-6                          # relative cost decrease to stop
    mu0: float = 0.0                           # initial Levenberg-Marquardt regularisation on Quu
    mu_min: float = 1e-6
    mu_max: float = 1e10
    mu_factor: float = 1.6
    ls_steps: int = 10                         # line-search tries: alpha = ls_factor^j, j < ls_steps
    ls_factor: float = 0.5
    ls_accept: float = 1e-4                    # accept: actual decrease >= ls_accept * predicted
    qp_max_iter: int = 50                      # projected-Newton iterations of one box QP
    second_order: bool = True                  # the dynamics' curvature in the backward pass, where the model has it

    def __post_init__(self) -> None:
        _check_int("horizon", self.horizon, 1)
        for name in ("q", "r", "r_du", "u_low", "u_high"):
            object.__setattr__(self, name, _as_floats(name, getattr(self, name)))
        for name in ("q", "r", "r_du"):
            if min(getattr(self, name)) < 0:
                raise ControlError(f"{_W}.{name}: expected weights >= 0, got {getattr(self, name)}")
        nu = len(self.u_low)
        for name in ("u_high", "r", "r_du"):
            if len(getattr(self, name)) != nu:
                raise ControlError(f"{_W}.{name}: expected {nu} values (one per input, as u_low), "
                                   f"got {len(getattr(self, name))}")
        bad = [j for j in range(nu) if self.u_low[j] > self.u_high[j]]
        if bad:
            raise ControlError(f"{_W}.u_low: expected <= u_high, got u_low {self.u_low} > u_high {self.u_high} "
                               f"at input {bad[0]}")
        _check_int("max_iter", self.max_iter, 1)
        _check_int("ls_steps", self.ls_steps, 1)
        _check_int("qp_max_iter", self.qp_max_iter, 1)
        if not isinstance(self.second_order, bool):
            raise ControlError(f"{_W}.second_order: expected true or false, got {self.second_order!r}")
        _check_float("tol", self.tol, 0.0)
        _check_float("mu0", self.mu0, 0.0)
        _check_float("mu_min", self.mu_min, 0.0, open_low=True)
        _check_float("mu_max", self.mu_max, self.mu_min, open_low=True)
        _check_float("mu_factor", self.mu_factor, 1.0, open_low=True)
        _check_float("ls_factor", self.ls_factor, 0.0, 1.0, open_low=True, open_high=True)
        _check_float("ls_accept", self.ls_accept, 0.0, 1.0, open_high=True)

    def check_model(self, model: ControlModel) -> None:
        """Raise :class:`ControlError` unless the lengths fit ``model`` (``nu`` inputs, one ``q`` per output)."""
        ny = len(model.output_index)
        if len(self.q) != ny:
            raise ControlError(f"{_W}.q: expected {ny} weights (outputs {tuple(model.output_names)}), "
                               f"got {len(self.q)}")
        for name in ("r", "r_du", "u_low", "u_high"):
            if len(getattr(self, name)) != model.nu:
                raise ControlError(f"{_W}.{name}: expected {model.nu} values (inputs {tuple(model.input_names)}), "
                                   f"got {len(getattr(self, name))}")


@dataclass
class MPCSolution:
    """One solve: inputs ``u`` (H, nu), predicted states ``x`` (H+1, nx; ``x[0] = x0``), cost ``J``."""

    u: np.ndarray
    x: np.ndarray
    cost: float
    iterations: int
    converged: bool


# ---------------------------------------------------------------------------------------------- box QP


@dataclass
class BoxQPResult:
    """:func:`box_qp`'s answer: minimiser ``x`` (inside the box exactly), ``free`` set (bool), ``H_free_inv``
    the inverse of ``H[free][:, free]`` (from its Cholesky factor; ``None`` when all are clamped), ``ok``
    (``False``: that block is not positive definite, ``x`` is meaningless)."""

    x: np.ndarray
    free: np.ndarray
    H_free_inv: np.ndarray | None
    ok: bool


def _factor_inv(H: np.ndarray) -> np.ndarray | None:
    """``H^{-1}`` through the Cholesky factor ``L`` (``L^{-T} L^{-1}``); ``None`` if ``H`` is not positive definite."""
    try:
        Li = np.linalg.inv(np.linalg.cholesky(H))
    except np.linalg.LinAlgError:
        return None
    return Li.T @ Li


def _clamped(x: np.ndarray, grad: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """At a bound with the gradient pushing outward."""
    return ((x == lower) & (grad > 0)) | ((x == upper) & (grad < 0))


def box_qp(H: np.ndarray, g: np.ndarray, lower: np.ndarray, upper: np.ndarray, x0: np.ndarray,
           max_iter: int = 50) -> BoxQPResult:
    """``min 0.5 x^T H x + g^T x`` over ``lower <= x <= upper`` (``lower <= 0 <= upper``) by projected Newton.

    Tassa, Mansard & Todorov 2014, Algorithm 1: (0) if ``H`` is positive definite and its Newton point
    ``-H^{-1} g`` lies in the box, that is the answer (all inputs free); otherwise from ``clip(x0)``
    repeat: (1) gradient ``grad = g + H x``; clamped set = at a bound with ``grad`` pushing outward; stop
    when all are clamped or the free gradient vanishes; (2) factor ``H_ff`` when the free set changed (not
    positive definite: ``ok = False``); (3) Newton step on the free inputs with the clamped ones held,
    ``x_f <- -H_ff^{-1} (g_f + H_fc x_c)``; (4) projected Armijo backtracking (factor 0.6, sufficient
    decrease 0.1) along it; stop on a negligible improvement. The free set and factor returned go with
    the final ``x``.
    """
    Hinv = _factor_inv(H)
    if Hinv is not None:
        xn = -(Hinv @ g)
        if np.all(xn >= lower) and np.all(xn <= upper):
            return BoxQPResult(xn, np.ones(len(g), bool), Hinv, True)
    x = np.clip(x0, lower, upper)
    value = x @ g + 0.5 * x @ H @ x
    old_free: np.ndarray | None = None
    Hinv = None
    for _ in range(max_iter):
        grad = g + H @ x
        clamped = _clamped(x, grad, lower, upper)
        free = ~clamped
        if not free.any():
            break
        if old_free is None or not np.array_equal(free, old_free):
            Hinv = _factor_inv(H[np.ix_(free, free)])
            if Hinv is None:
                return BoxQPResult(x, free, None, False)
            old_free = free
        if np.linalg.norm(grad[free]) <= 1e-13 * (1.0 + np.abs(g).max()):
            break
        grad_c = g + H @ np.where(clamped, x, 0.0)     # gradient with the free inputs at 0
        search = np.zeros_like(x)
        search[free] = -(Hinv @ grad_c[free]) - x[free]
        slope = search @ grad
        if slope >= 0:
            break
        step = 1.0
        while True:
            xc = np.clip(x + step * search, lower, upper)
            vc = xc @ g + 0.5 * xc @ H @ xc
            if vc - value <= 0.1 * step * slope or step < 1e-20:
                break
            step *= 0.6
        if vc >= value:
            break
        improvement, x, value = value - vc, xc, vc
        if improvement <= 1e-15 * (1.0 + abs(value)):
            break
    free = ~_clamped(x, g + H @ x, lower, upper)
    if not free.any():
        return BoxQPResult(x, free, None, True)
    if old_free is None or not np.array_equal(free, old_free):
        Hinv = _factor_inv(H[np.ix_(free, free)])
        if Hinv is None:
            return BoxQPResult(x, free, None, False)
    return BoxQPResult(x, free, Hinv, True)


# ---------------------------------------------------------------------------------------------- DDP


def shift(u: np.ndarray) -> np.ndarray:
    """The warm start of the next sample (seed 002 eq. 12): drop ``u(0)``, repeat the last input."""
    return np.vstack([u[1:], u[-1:]])


def _hessian_of(model: Any) -> Any:
    """The model's ``weighted_hessian`` (``None`` when it has none: the backward pass is then Gauss-Newton)."""
    if not getattr(model, "has_hessian", True):
        return None
    return getattr(model, "weighted_hessian", None)


class BoxDDP:
    """Box-constrained DDP MPC of ``model`` with ``settings`` (see the module docstring)."""

    def __init__(self, model: ControlModel, settings: MPCSettings | None = None) -> None:
        settings = settings if settings is not None else MPCSettings()
        if not isinstance(settings, MPCSettings):
            raise ControlError(f"BoxDDP: expected MPCSettings, got {type(settings).__name__}")
        settings.check_model(model)
        self.model, self.settings = model, settings
        self.nx, self.nu, self.ny, self.H = model.nx, model.nu, len(model.output_index), settings.horizon
        self.u_low, self.u_high = np.asarray(settings.u_low, float), np.asarray(settings.u_high, float)
        self._out = np.asarray(model.output_index, int)
        self._q, self._r, self._rdu = (np.asarray(v, float) for v in (settings.q, settings.r, settings.r_du))
        self._build_constants()
        self._hessian = _hessian_of(model) if settings.second_order else None
        self._terminal: tuple[np.ndarray, np.ndarray] | None = None  # (P_T, z_T) of the solve in progress
        self.u_warm: np.ndarray | None = None          # initial guess of the next step(): the shifted solution
        self.last_solution: MPCSolution | None = None  # the latest step()'s solution

    # ---------------------------------------------------------------- public

    def reset(self) -> None:
        """Forget the warm start: the next :meth:`step` starts cold (``u_ref`` clipped to the box)."""
        self.u_warm, self.last_solution = None, None

    def step(self, x0: Any, y_ref: Any, u_ref: Any, u_prev: Any, terminal: Any = None) -> np.ndarray:
        """Receding horizon: solve from ``u_warm`` (the previous solution shifted by one sample, seed 002
        eq. 12; cold after :meth:`reset`), keep the solution, return its first input (nu,)."""
        sol = self.solve(x0, y_ref, u_ref, u_prev, self.u_warm, terminal=terminal)
        self.last_solution = sol
        self.u_warm = shift(sol.u)
        return sol.u[0].copy()

    def solve(self, x0: Any, y_ref: Any, u_ref: Any, u_prev: Any, u_init: Any = None, *,
              terminal: Any = None) -> MPCSolution:
        """One open-loop solve from ``x0`` (nx,); ``y_ref`` (H, ny) or (ny,), ``u_ref`` (H, nu) or (nu,),
        ``u_prev`` (nu,) the input applied last, ``u_init`` (H, nu) the initial guess (``None``: ``u_ref``),
        clipped to the box; ``terminal`` ``(P_T (n, n), z_T (n,))``, ``n = nx + nu``, or ``None``."""
        x0 = self._vector("x0", x0, self.nx)
        self._terminal = None if terminal is None else self._terminal_cost(terminal)
        ref = (self._rows("y_ref", y_ref, self.ny), self._rows("u_ref", u_ref, self.nu),
               self._vector("u_prev", u_prev, self.nu))
        guess = ref[1] if u_init is None else self._rows("u_init", u_init, self.nu, repeat=False)
        return self._iterate(x0, np.clip(guess, self.u_low, self.u_high), ref)

    def _iterate(self, x0: np.ndarray, u: np.ndarray, ref: tuple[np.ndarray, np.ndarray, np.ndarray]
                 ) -> MPCSolution:
        """The DDP iterations from the clipped guess ``u`` (the checked arguments of :meth:`solve`)."""
        s = self.settings
        x, cost = self._rollout(x0, u, ref)
        if not math.isfinite(cost):
            raise ControlError(f"BoxDDP: the initial guess gives a non-finite cost ({cost}) from x0 "
                               f"{x0.tolist()}")
        AB = self._linearise(x, u)
        k = np.zeros((self.H, self.nu))
        mu, dmu = s.mu0, 1.0
        passes = (True, False) if self._hessian is not None else (False,)
        for iterations in range(1, s.max_iter + 1):
            accepted = None
            for second in passes:                         # Newton first, Gauss-Newton where it fails
                bw = self._backward(x, u, AB, ref, mu, k, second)
                if bw is None:                            # a free block of Quu not positive definite
                    continue
                k, K, dV = bw
                if -(dV[0] + dV[1]) <= s.tol * cost:      # the local model sees nothing left to gain
                    return MPCSolution(u, x, cost, iterations, True)
                accepted = self._line_search(x0, x, u, k, K, dV, cost, ref)
                if accepted is not None:
                    break
            if accepted is None:
                mu, dmu = self._raise(mu, dmu)
                if mu > s.mu_max:
                    break
                continue
            dmu = min(dmu / s.mu_factor, 1.0 / s.mu_factor)
            mu = mu * dmu if mu * dmu > s.mu_min else 0.0
            x_new, u, cost_new = accepted
            decrease, x, cost = cost - cost_new, x_new, cost_new
            if decrease < s.tol * (cost + decrease):
                return MPCSolution(u, x, cost, iterations, True)
            AB = self._linearise(x, u)
        return MPCSolution(u, x, cost, iterations, False)

    # ---------------------------------------------------------------- steps of the algorithm

    def _raise(self, mu: float, dmu: float) -> tuple[float, float]:
        f = self.settings.mu_factor
        dmu = max(dmu * f, f)
        return max(mu * dmu, self.settings.mu_min), dmu

    def _build_constants(self) -> None:
        """Second derivatives of the stage cost in ``(z, u)``, ``z = [x; p]``, and the fixed parts of ``Fz, Fu``."""
        nx, nu, n = self.nx, self.nu, self.nx + self.nu
        C = np.zeros((self.ny, nx))
        C[np.arange(self.ny), self._out] = 1.0
        self._C = C
        self._Lxx = 2.0 * C.T @ (self._q[:, None] * C)
        self._Lzz0 = np.zeros((n, n))                      # stage 0: the x(0) term is a constant
        self._Lzz0[nx:, nx:] = np.diag(2.0 * self._rdu)
        self._Lzz = self._Lzz0.copy()                      # stages 1 .. H-1
        self._Lzz[:nx, :nx] = self._Lxx
        self._Luz = np.zeros((nu, n))
        self._Luz[:, nx:] = np.diag(-2.0 * self._rdu)
        self._Luu = np.diag(2.0 * (self._r + self._rdu))
        self._Fz = np.zeros((n, n))                        # [[A, 0], [0, 0]]: A per stage
        self._Fu = np.zeros((n, nu))                       # [[B], [I]]: B per stage
        self._Fu[nx:] = np.eye(nu)

    def _cost(self, x: np.ndarray, u: np.ndarray, ref: tuple[np.ndarray, np.ndarray, np.ndarray]) -> float:
        y_ref, u_ref, u_prev = ref
        e = x[1:, self._out] - y_ref
        du = np.diff(np.vstack([u_prev, u]), axis=0)
        J = float(np.sum(self._q * e * e) + np.sum(self._r * (u - u_ref) ** 2) + np.sum(self._rdu * du * du))
        if self._terminal is not None:
            P, zt = self._terminal
            ez = np.concatenate([x[-1], u[-1]]) - zt
            J += float(ez @ P @ ez)
        return J

    def _rollout(self, x0: np.ndarray, u: np.ndarray, ref: tuple[np.ndarray, np.ndarray, np.ndarray]
                 ) -> tuple[np.ndarray, float]:
        """States under the open-loop inputs ``u`` and the cost (``inf`` if the states blow up)."""
        x = np.empty((self.H + 1, self.nx))
        x[0] = x0
        f = self.model.f
        for i in range(self.H):
            x[i + 1] = f(x[i], u[i])
        return x, (self._cost(x, u, ref) if np.all(np.isfinite(x)) else math.inf)

    def _policy_rollout(self, x0: np.ndarray, x_bar: np.ndarray, u_bar: np.ndarray, k: np.ndarray,
                        K: np.ndarray, alpha: float, ref: tuple[np.ndarray, np.ndarray, np.ndarray]
                        ) -> tuple[np.ndarray, np.ndarray, float]:
        """Forward pass: ``u(i) = clip(u_bar(i) + alpha k(i) + K(i) (z(i) - z_bar(i)))`` through ``f``."""
        nx = self.nx
        x = np.empty((self.H + 1, nx))
        u = np.empty_like(u_bar)
        x[0] = x0
        dz = np.zeros(nx + self.nu)                        # z - z_bar; its p part is 0 at stage 0
        f = self.model.f
        for i in range(self.H):
            dz[:nx] = x[i] - x_bar[i]
            u[i] = np.clip(u_bar[i] + alpha * k[i] + K[i] @ dz, self.u_low, self.u_high)
            dz[nx:] = u[i] - u_bar[i]
            x[i + 1] = f(x[i], u[i])
        return x, u, (self._cost(x, u, ref) if np.all(np.isfinite(x)) else math.inf)

    def _line_search(self, x0: np.ndarray, x: np.ndarray, u: np.ndarray, k: np.ndarray, K: np.ndarray,
                     dV: tuple[float, float], cost: float, ref: tuple[np.ndarray, np.ndarray, np.ndarray]
                     ) -> tuple[np.ndarray, np.ndarray, float] | None:
        """Backtracking on ``alpha``: the first rollout whose decrease is ``>= ls_accept`` x the predicted one."""
        s, alpha = self.settings, 1.0
        for _ in range(s.ls_steps):
            x_new, u_new, cost_new = self._policy_rollout(x0, x, u, k, K, alpha, ref)
            predicted = -(alpha * dV[0] + alpha * alpha * dV[1])
            if cost_new < cost and cost - cost_new >= s.ls_accept * predicted:
                return x_new, u_new, cost_new
            alpha *= s.ls_factor
        return None

    def _linearise(self, x: np.ndarray, u: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
        """``(A(i), B(i))`` along the trajectory (``f_and_jacobians`` when the model has it: one call)."""
        fj = getattr(self.model, "f_and_jacobians", None)
        if fj is not None:
            return [fj(x[i], u[i])[1:] for i in range(self.H)]
        return [self.model.jacobians(x[i], u[i]) for i in range(self.H)]

    def _backward(self, x: np.ndarray, u: np.ndarray, AB: list, ref: tuple[np.ndarray, np.ndarray, np.ndarray],
                  mu: float, k_prev: np.ndarray, second: bool = False
                  ) -> tuple[np.ndarray, np.ndarray, tuple[float, float]] | None:
        """Gains ``k`` (H, nu), ``K`` (H, nu, nx+nu) and the predicted change ``dV = (dV1, dV2)``;
        ``None`` when a free block of ``Quu + mu I`` is not positive definite."""
        H, nx, nu = self.H, self.nx, self.nu
        y_ref, u_ref, u_prev = ref
        n = nx + nu
        k, K = np.zeros((H, nu)), np.zeros((H, nu, n))
        dV1 = dV2 = 0.0
        Fz, Fu = self._Fz.copy(), self._Fu.copy()
        Vz = np.zeros(n)
        Vz[:nx] = self._C.T @ (2.0 * self._q * (x[H, self._out] - y_ref[H - 1]))
        Vzz = np.zeros((n, n))
        Vzz[:nx, :nx] = self._Lxx
        if self._terminal is not None:
            P, zt = self._terminal
            Vz += 2.0 * P @ (np.concatenate([x[H], u[H - 1]]) - zt)
            Vzz += 2.0 * P
        reg = mu * np.eye(nu)
        lz = np.zeros(n)
        for i in range(H - 1, -1, -1):
            A, B = AB[i]
            Fz[:nx, :nx], Fu[:nx] = A, B
            d = u[i] - (u_prev if i == 0 else u[i - 1])
            lz[:nx] = self._C.T @ (2.0 * self._q * (x[i, self._out] - y_ref[i - 1])) if i > 0 else 0.0
            lz[nx:] = -2.0 * self._rdu * d
            lu = 2.0 * self._r * (u[i] - u_ref[i]) + 2.0 * self._rdu * d
            VzzFz, VzzFu = Vzz @ Fz, Vzz @ Fu
            Qz, Qu = lz + Fz.T @ Vz, lu + Fu.T @ Vz
            Qzz = (self._Lzz if i > 0 else self._Lzz0) + Fz.T @ VzzFz
            Quu = self._Luu + Fu.T @ VzzFu
            Quz = self._Luz + Fu.T @ VzzFz
            if second:                                    # + the dynamics' curvature, weighted by V_x(i+1)
                Hs = self._hessian(x[i], u[i], Vz[:nx])
                Qzz[:nx, :nx] += Hs[:nx, :nx]
                Quu = Quu + Hs[nx:, nx:]
                Quz[:, :nx] += Hs[nx:, :nx]
            qp = box_qp(Quu + reg, Qu, self.u_low - u[i], self.u_high - u[i], k_prev[i], self.settings.qp_max_iter)
            if not qp.ok:
                return None
            ki, Ki = qp.x, np.zeros((nu, n))
            if qp.H_free_inv is not None:
                Ki[qp.free] = -(qp.H_free_inv @ Quz[qp.free])
            k[i], K[i] = ki, Ki
            dV1 += ki @ Qu
            dV2 += 0.5 * ki @ Quu @ ki
            KtQuu = Ki.T @ Quu
            Vz = Qz + KtQuu @ ki + Ki.T @ Qu + Quz.T @ ki
            Vzz = Qzz + KtQuu @ Ki + Ki.T @ Quz + Quz.T @ Ki
            Vzz = 0.5 * (Vzz + Vzz.T)
        return k, K, (dV1, dV2)

    # ---------------------------------------------------------------- argument checks

    def _terminal_cost(self, terminal: Any) -> tuple[np.ndarray, np.ndarray]:
        n = self.nx + self.nu
        try:
            P, zt = terminal
        except (TypeError, ValueError):
            raise ControlError("BoxDDP: terminal: expected a pair (P_T, z_T) or None") from None
        P = np.asarray(P, float)
        if P.shape != (n, n) or not np.all(np.isfinite(P)):
            raise ControlError(f"BoxDDP: terminal: expected a finite ({n}, {n}) P_T, got shape {P.shape}")
        P = 0.5 * (P + P.T)
        if np.min(np.linalg.eigvalsh(P)) < -1e-9 * max(1.0, float(np.abs(P).max())):
            raise ControlError("BoxDDP: terminal: expected a positive semi-definite P_T")
        return P, self._vector("terminal z_T", zt, n)

    def _vector(self, name: str, value: Any, n: int) -> np.ndarray:
        v = np.asarray(value, float)
        if v.shape != (n,):
            raise ControlError(f"BoxDDP: {name}: expected shape ({n},), got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ControlError(f"BoxDDP: {name}: expected finite values, got {v.tolist()}")
        return v

    def _rows(self, name: str, value: Any, n: int, repeat: bool = True) -> np.ndarray:
        v = np.asarray(value, float)
        if repeat and v.shape == (n,):
            v = np.repeat(v[None], self.H, axis=0)
        if v.shape != (self.H, n):
            want = f"({self.H}, {n}) or ({n},)" if repeat else f"({self.H}, {n})"
            raise ControlError(f"BoxDDP: {name}: expected shape {want}, got {v.shape}")
        if not np.all(np.isfinite(v)):
            raise ControlError(f"BoxDDP: {name}: expected finite values")
        return v.copy()
