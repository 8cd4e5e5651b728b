"""Polynomial pole-placement control with feedforward and scheduling (seed paper 000, eqs. 5-13).

Contract:

* :func:`siso_plant` — the transfer function ``Y/U = B(z^-1) / A(z^-1)`` (eq. 5) of one loop from
  the linearisation at an operating point, restricted to that loop's states (CE 150 elevation:
  ``omega_m, psi, dpsi`` with ``u_m``; azimuth: ``omega_t, dphi, phi`` with ``u_t``): third order,
  ``A = 1 + a1 z^-1 + a2 z^-2 + a3 z^-3``, ``B = b1 z^-1 + b2 z^-2 + b3 z^-3``. The coupling
  between the loops is left out of the design and checked after it (below).
* :func:`design_loop` — the third-order controller ``Q/P`` (eq. 6, 11-12) with an integrator,
  ``P = (1 - z^-1)(1 + p1' z^-1 + p2' z^-2)``, ``Q = q0 + ... + q3 z^-3``, from the Diophantine
  equation ``A P + B Q = P*`` (eqs. 9-10) for the requested closed-loop poles (one Sylvester
  solve; six poles: a dominant pair from ``omega_n``, ``zeta`` mapped by ``z = exp(s Ts)``, and
  four at ``extra``). A near-singular Sylvester matrix (A and B almost share a root) is a
  :class:`ControlError` naming the point.
* :func:`closed_loop_poles` — the poles of the *full* linearised plant (both loops, their
  coupling) closed by both controllers; a design with a pole on or outside the unit circle at
  any operating point is refused by the design stage, naming the point.
* :func:`feedforward` — second-order polynomials of ``u0`` over the scheduling angle (eq. 13's
  ``u_ff``).
* :class:`PolynomialController` — the scheduled control law eq. 13: ``u = u_ff(psi) + u_fb``,
  ``u_fb(k) = sum q_i e(k-i) - sum p_i u_fb(k-i)`` with the coefficients interpolated linearly in
  ``psi`` between operating points (clamped at the grid's ends), the input saturated to its bounds
  and the stored ``u_fb`` history the *applied* input minus the feedforward (anti-windup). A loop
  with ``rate_ff`` adds ``rate_ff * (r(k) - r(k-1)) / Ts`` of its reference to its input's
  feedforward (0 at the first sample; not part of eq. 13: docs/control.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np
from scipy.signal import ss2tf

from pipeline.control.model import ControlError
from pipeline.control.operating import schedule_weights

__all__ = ["LoopSpec", "siso_plant", "desired_poles", "design_loop", "loop_poles", "closed_loop_poles", "feedforward", "feedforward_at",
           "PolynomialController"]


@dataclass(frozen=True)
class LoopSpec:
    """One loop: its output, input, the states of its subsystem, the requested poles and the
    reference-rate feedforward (input units per output unit/s; 0: none, the seed's law)."""

    output: str
    input: str
    states: tuple[str, ...]
    omega_n: float
    zeta: float
    extra: float
    rate_ff: float = 0.0


def siso_plant(A: np.ndarray, B: np.ndarray, state_names: Sequence[str], input_names: Sequence[str],
               loop: LoopSpec, cancel_tol: float = 0.05) -> tuple[np.ndarray, np.ndarray]:
    """``(a, b)``: ``A(z^-1) = 1 + a1 z^-1 + ... + an z^-n`` and ``B(z^-1) = b1 z^-1 + ... + bn z^-n``
    (``b[0] = 0``) of the loop's transfer function from the *full* linearised model (seed: ss2tf),
    with pole-zero pairs closer than ``cancel_tol`` cancelled (minreal): the order ``n`` that is left
    (CE 150: 3 for the elevation, 2-3 for the azimuth) sets the controller's."""
    j = list(input_names).index(loop.input)
    c = np.zeros((1, A.shape[0]))
    c[0, list(state_names).index(loop.output)] = 1.0
    num, den = ss2tf(A, B[:, j:j + 1], c, np.zeros((1, 1)))
    num = np.trim_zeros(np.where(np.abs(num.ravel()) < 1e-9 * np.abs(num).max(), 0.0, num.ravel()), "f")
    zeros, poles, gain = list(np.roots(num)), list(np.roots(den)), num[0]
    while zeros and poles:
        d = np.abs(np.subtract.outer(np.asarray(zeros), np.asarray(poles)))
        i, k = np.unravel_index(int(np.argmin(d)), d.shape)
        if d[i, k] >= cancel_tol:
            break
        zeros.pop(i)
        poles.pop(k)
    a = np.real(np.poly(poles)) if poles else np.ones(1)
    bz = gain * np.real(np.poly(zeros)) if zeros else np.array([gain])
    b = np.concatenate([np.zeros(len(a) - len(bz)), bz])  # z^n form; as z^-1 coefficients, b[0] = 0
    if len(a) < 2 or abs(b[0]) > 1e-12 * max(1.0, np.abs(b).max()):
        raise ControlError(f"{loop.output}/{loop.input}: expected a strictly proper loop of order >= 1, got "
                           f"numerator {np.round(bz, 6).tolist()} over denominator {np.round(a, 6).tolist()}")
    return a, b


def desired_poles(loop: LoopSpec, ts: float, n: int = 6) -> np.ndarray:
    """A dominant pair (``omega_n``, ``zeta``; ``z = exp(s Ts)``) and ``n - 2`` poles at ``extra``."""
    wn, zeta = loop.omega_n, loop.zeta
    if zeta >= 1.0:
        s = np.array([-wn * (zeta - np.sqrt(zeta * zeta - 1)), -wn * (zeta + np.sqrt(zeta * zeta - 1))], complex)
    else:
        wd = wn * np.sqrt(1 - zeta * zeta)
        s = np.array([-zeta * wn + 1j * wd, -zeta * wn - 1j * wd])
    return np.concatenate([np.exp(s * ts), np.full(n - 2, loop.extra, complex)])


def design_loop(a: np.ndarray, b: np.ndarray, poles: np.ndarray, where: str = "design") -> dict[str, list[float]]:
    """``{"p": [1, p1 .. pn], "q": [q0 .. qn]}`` solving ``A P + B Q = prod(1 - z_i z^-1)`` for a plant of
    order ``n`` (``len(a) - 1``) and ``2 n`` poles, ``P`` with the integrator ``(1 - z^-1)``."""
    n = len(a) - 1
    if len(poles) != 2 * n:
        raise ControlError(f"{where}: expected {2 * n} closed-loop poles for a plant of order {n}, got {len(poles)}")
    target = np.real(np.poly(poles))  # 1, c1 .. c2n
    ai = np.convolve(a, [1.0, -1.0])  # A (1 - z^-1): degree n + 1
    size = 2 * n + 1

    def shifted(poly: np.ndarray, k: int) -> np.ndarray:  # z^-k poly, as 2n + 1 coefficients
        out = np.zeros(size)
        out[k: k + len(poly)] = poly[: size - k]
        return out

    cols = [shifted(ai, k) for k in range(1, n)] + [shifted(b, j) for j in range(n + 1)]  # p1'..p(n-1)', q0..qn
    M = np.stack(cols, axis=1)[1:]  # the z^-1 .. z^-2n coefficients (z^0 is 1 on both sides)
    rhs = target[1:] - shifted(ai, 0)[1:]
    cond = np.linalg.cond(M)
    if not np.isfinite(cond) or cond > 1e12:
        raise ControlError(f"{where}: the Diophantine equation is singular (condition {cond:.3g}): the loop's A and B "
                           f"share a root, or B is zero; expected a coprime plant")
    sol = np.linalg.solve(M, rhs)
    p = np.convolve([1.0, -1.0], np.concatenate([[1.0], sol[: n - 1]]))
    return {"p": p.tolist(), "q": sol[n - 1:].tolist()}


def loop_poles(a: np.ndarray, b: np.ndarray, ctrl: dict[str, list[float]]) -> np.ndarray:
    """Roots (in z) of ``A P + B Q`` for one loop."""
    cl = np.polyadd(np.convolve(a, ctrl["p"]), np.convolve(b, ctrl["q"]))
    return np.roots(np.trim_zeros(cl, "b"))


def closed_loop_poles(A: np.ndarray, B: np.ndarray, state_names: Sequence[str], input_names: Sequence[str],
                      loops: Sequence[LoopSpec], ctrls: Sequence[dict[str, list[float]]]) -> np.ndarray:
    """Eigenvalues of the full linearised plant closed by every loop's controller (reference 0).

    Augmented state: the plant's deviation ``dx(k)``, then per loop its errors ``e(k-1 .. k-n)``
    and feedback inputs ``u_fb(k-1 .. k-n)`` (``n``: the loop controller's order)."""
    nx = A.shape[0]
    orders = [len(c["q"]) - 1 for c in ctrls]
    bases = list(np.cumsum([nx] + [2 * n for n in orders]))[:-1]
    size = nx + 2 * sum(orders)
    M = np.zeros((size, size))
    U = np.zeros((len(input_names), size))
    rows = []
    for loop, c, n, base in zip(loops, ctrls, orders, bases):
        q, p = np.asarray(c["q"]), np.asarray(c["p"])
        y = np.eye(nx)[list(state_names).index(loop.output)]
        r = np.zeros(size)  # u_fb(k) over X(k); e(k) = -y(k)
        r[:nx] = -q[0] * y
        r[base: base + n] = q[1:]
        r[base + n: base + 2 * n] = -p[1:]
        rows.append((r, y))
        U[list(input_names).index(loop.input)] += r
    M[:nx, :nx] = A
    M[:nx] += B @ U
    for (r, y), n, base in zip(rows, orders, bases):
        M[base, :nx] = -y                                   # e(k) becomes e(k-1)
        M[base + 1: base + n, base: base + n - 1] = np.eye(n - 1)
        M[base + n] = r                                     # u_fb(k) becomes u_fb(k-1)
        M[base + n + 1: base + 2 * n, base + n: base + 2 * n - 1] = np.eye(n - 1)
    return np.linalg.eigvals(M)


def feedforward(values: Sequence[float], u0: np.ndarray, degree: int = 2) -> list[list[float]]:
    """Per input, the polynomial coefficients (``np.polyval`` order) of ``u0`` against the angle."""
    v = np.asarray(values, float)
    deg = min(degree, len(v) - 1)
    return [np.polyfit(v, u0[:, j], deg).tolist() for j in range(u0.shape[1])]


def _padded(coeffs: list[list[list[float]]]) -> np.ndarray:
    """(loops, points, n) with every polynomial padded by trailing zeros to the longest: a loop
    whose plant order differs between operating points (2 here, 3 there) keeps one history length;
    a trailing zero coefficient leaves the controller unchanged."""
    n = max(len(c) for loop in coeffs for c in loop)
    return np.array([[list(c) + [0.0] * (n - len(c)) for c in loop] for loop in coeffs], float)


def feedforward_at(ff: Sequence[Sequence[float]], grid: Sequence[float], s: float) -> np.ndarray:
    """The inputs of :func:`feedforward`'s polynomials at angle ``s``, clamped to the grid's range."""
    s = float(np.clip(s, grid[0], grid[-1]))
    return np.array([np.polyval(c, s) for c in ff])


def _feedforward_at(doc: dict[str, Any]) -> str:
    at = doc.get("feedforward_at", "measured")  # a design written before the key: the seed's
    if at not in ("reference", "measured"):
        raise ControlError(f"polynomial: feedforward_at: expected reference or measured, got {at!r}")
    return at


@dataclass
class PolynomialController:
    """The scheduled law of eq. 13 (see the module docstring); ``step(y, ref) -> u``."""

    grid: np.ndarray                       # (G,) scheduling values
    loops: tuple[LoopSpec, ...]
    p: np.ndarray                          # (L, G, 4)
    q: np.ndarray                          # (L, G, 4)
    ff: list[list[float]]                  # per input, polynomial coefficients
    input_names: tuple[str, ...]
    output_names: tuple[str, ...]
    schedule: str
    u_low: np.ndarray
    u_high: np.ndarray
    feedforward_at: str = "measured"       # u_ff at the scheduling output's reference | its measurement
    ts: float = 0.0                        # sample time [s]: needed where a loop has a rate_ff
    _e: np.ndarray = field(init=False, repr=False)
    _ufb: np.ndarray = field(init=False, repr=False)
    _r_prev: np.ndarray | None = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if any(lp.rate_ff for lp in self.loops) and not self.ts > 0:
            raise ControlError(f"polynomial: a loop's rate_ff needs the sample time ts > 0, got {self.ts!r}")
        self.reset()

    @classmethod
    def from_design(cls, doc: dict[str, Any]) -> "PolynomialController":
        loops = tuple(LoopSpec(**{**l, "states": tuple(l["states"])}) for l in doc["loops"])
        pts = doc["points"]
        return cls(grid=np.array([pt["value"] for pt in pts]), loops=loops,
                   p=_padded([[pt["controllers"][i]["p"] for pt in pts] for i in range(len(loops))]),
                   q=_padded([[pt["controllers"][i]["q"] for pt in pts] for i in range(len(loops))]),
                   ff=doc["feedforward"], input_names=tuple(doc["input_names"]),
                   output_names=tuple(doc["output_names"]), schedule=doc["schedule"],
                   u_low=np.asarray(doc["u_low"], float), u_high=np.asarray(doc["u_high"], float),
                   feedforward_at=_feedforward_at(doc), ts=float(doc.get("ts", 0.0)))

    def reset(self) -> None:
        n = self.q.shape[2]  # coefficients per polynomial: the highest controller order + 1
        self._e = np.zeros((len(self.loops), n))
        self._ufb = np.zeros((len(self.loops), n))
        self._r_prev = None

    def coefficients(self, s: float) -> tuple[np.ndarray, np.ndarray]:
        """``(p, q)`` of every loop at scheduling value ``s`` (linear interpolation, clamped)."""
        i, j, w = schedule_weights(self.grid, s)
        return (1 - w) * self.p[:, i] + w * self.p[:, j], (1 - w) * self.q[:, i] + w * self.q[:, j]

    def u_ff(self, s: float) -> np.ndarray:
        return feedforward_at(self.ff, self.grid, s)

    def step(self, y: np.ndarray, ref: np.ndarray) -> np.ndarray:
        """The input for the measured outputs ``y`` and references ``ref`` (both in output order)."""
        y, ref = np.asarray(y, float), np.asarray(ref, float)
        sched = self.output_names.index(self.schedule)
        s = y[sched]
        p, q = self.coefficients(s)
        ff = self.u_ff(ref[sched] if self.feedforward_at == "reference" else s)
        for loop in self.loops:  # the reference-rate feedforward, part of the feedforward (anti-windup below)
            if loop.rate_ff and self._r_prev is not None:
                o = self.output_names.index(loop.output)
                ff[self.input_names.index(loop.input)] += loop.rate_ff * (ref[o] - self._r_prev[o]) / self.ts
        self._r_prev = ref.copy()
        u = ff.copy()
        fb = np.zeros(len(self.loops))
        for li, loop in enumerate(self.loops):
            o = self.output_names.index(loop.output)
            self._e[li] = np.roll(self._e[li], 1)
            self._e[li, 0] = ref[o] - y[o]
            fb[li] = q[li] @ self._e[li] - p[li, 1:] @ self._ufb[li, :-1]
            u[self.input_names.index(loop.input)] += fb[li]
        u_sat = np.clip(u, self.u_low, self.u_high)
        for li, loop in enumerate(self.loops):
            j = self.input_names.index(loop.input)
            self._ufb[li] = np.roll(self._ufb[li], 1)
            self._ufb[li, 0] = u_sat[j] - ff[j]  # anti-windup: the applied feedback
        return u_sat
