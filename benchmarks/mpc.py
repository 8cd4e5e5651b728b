"""MPC solve time per control step: rigtwin's box-DDP against a reference NLP solver, same problem.

    python benchmarks/mpc.py [--model models/nnss | --graybox models/graybox] [--steps 100] [--quick]
                             [--march x86-64-v2,x86-64-v3]

The problem is the MPC of docs/control.md (``pipeline.control.mpc``): the model, horizon 10, the weights
its designs use (params.yaml's ``design.black_box.mpc`` for the trained model, ``design.mpc`` for the gray
box) and the bounds of ``design``, in closed loop on the model itself (the model is its own
plant, no noise) for ``--steps`` samples of a seeded random-trapezoid reference, warm started by
shifting. The baseline solves the same problem at every step from the same shifted guess: CasADi + IPOPT
(multiple shooting on the model rebuilt in CasADi) when ``casadi`` is installed (``pip install
casadi==3.8.2``; not a project dependency), else scipy's SLSQP (single shooting, exact adjoint
gradients). The project's solver runs twice, in C (:mod:`pipeline.control.cmpc`, where the model has a C
form: the nnss network, the gray box) and in NumPy. Prints the CPU, each solver's median / p95 / max ms
per step and closed-loop cost (sum of the stage costs along the run), and as the last line the CONTRACTS
JSON ``{"bench": "mpc", "median_ms", "p95_ms", "ipopt_median_ms", "ratio_vs_ipopt", "cost_ratio",
"solver", "numpy_median_ms", ...}`` (``median_ms``, ``p95_ms``, ``cost_ratio``: the C solver's where it
ran) (``ipopt_*`` null when IPOPT did not run; ``baseline`` names what did).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.machine import cpu_model  # noqa: E402


def _stage_cost(s, model, x_next: np.ndarray, u: np.ndarray, u_prev: np.ndarray, y_ref: np.ndarray,
                u_ref: np.ndarray) -> float:
    e = x_next[list(model.output_index)] - y_ref
    return float(e @ (np.asarray(s.q) * e) + (u - u_ref) @ (np.asarray(s.r) * (u - u_ref))
                 + (u - u_prev) @ (np.asarray(s.r_du) * (u - u_prev)))


def _slsqp_solver(model, s):
    from scipy.optimize import minimize

    H, nu = s.horizon, model.nu
    idx = list(model.output_index)
    q, r, rd = np.asarray(s.q), np.asarray(s.r), np.asarray(s.r_du)

    def solve(x0, y_ref, u_ref, u_prev, guess):
        def obj(flat):
            u = flat.reshape(H, nu)
            x, J, grads = np.asarray(x0, float), 0.0, []
            xs, As, Bs = [x], [], []
            for i in range(H):
                xn, A, B = model.f_and_jacobians(x, u[i]) if hasattr(model, "f_and_jacobians") else \
                    (model.f(x, u[i]), *model.jacobians(x, u[i]))
                As.append(A)
                Bs.append(B)
                x = xn
                xs.append(x)
            lam = np.zeros(model.nx)
            g = np.zeros((H, nu))
            for i in range(H - 1, -1, -1):
                e = xs[i + 1][idx] - y_ref
                J += e @ (q * e)
                dx = np.zeros(model.nx)
                dx[idx] = 2 * q * e
                lam = lam + dx
                up = u[i - 1] if i > 0 else u_prev
                du = u[i] - up
                J += (u[i] - u_ref) @ (r * (u[i] - u_ref)) + du @ (rd * du)
                g[i] += Bs[i].T @ lam + 2 * r * (u[i] - u_ref) + 2 * rd * du
                if i > 0:
                    g[i - 1] -= 2 * rd * du
                lam = As[i].T @ lam
            grads.append(g)
            return J, g.ravel()

        bounds = [(lo, hi) for _ in range(H) for lo, hi in zip(s.u_low, s.u_high)]
        res = minimize(obj, np.clip(guess, s.u_low, s.u_high).ravel(), jac=True, method="SLSQP", bounds=bounds,
                       options={"maxiter": 200, "ftol": 1e-10})
        return np.clip(res.x.reshape(H, nu), s.u_low, s.u_high)

    return "scipy SLSQP", solve


def _ipopt_solver(model, s):
    import casadi as ca

    from pipeline.control.model import MLPControlModel

    if not isinstance(model, MLPControlModel):
        raise ImportError("the CasADi baseline rebuilds the nnss network only")
    H, nx, nu = s.horizon, model.nx, model.nu
    act = {"sigmoid": lambda a: 1 / (1 + ca.exp(-a)), "tanh": ca.tanh}[model.activation]

    def f(x, u):
        cols = []
        for i, trig in zip(model.net_idx, model.trig):
            cols += [ca.sin(x[i]), ca.cos(x[i])] if trig else [x[i]]
        feats = ca.vertcat(*cols, u)
        h = (feats - model.mean_in) / model.std_in
        for W, b in zip(model.weights[:-1], model.biases[:-1]):
            h = act(ca.mtimes(ca.DM(W), h) + b)
        out = (ca.mtimes(ca.DM(model.weights[-1]), h) + model.biases[-1]) * model.std_out + model.mean_out
        xn = [None] * nx
        for j, i in enumerate(model.net_idx):
            xn[i] = out[j] + (x[i] if model.increments else 0)
        for i, iv in zip(model.int_idx, model.vel_idx):
            xn[i] = x[i] + model.ts * (0.5 * (x[iv] + xn[iv]) if model.integration == "mean" else xn[iv])
        return ca.vertcat(*xn)

    X, U = ca.SX.sym("X", nx, H + 1), ca.SX.sym("U", nu, H)
    P = ca.SX.sym("P", nx + 2 + nu + nu)  # x0, y_ref, u_ref, u_prev
    x0, yr, ur, up = P[:nx], P[nx:nx + 2], P[nx + 2:nx + 2 + nu], P[nx + 2 + nu:]
    J, g = 0, [X[:, 0] - x0]
    for i in range(H):
        g.append(X[:, i + 1] - f(X[:, i], U[:, i]))
        e = X[list(model.output_index), i + 1] - yr
        prev = up if i == 0 else U[:, i - 1]
        J += ca.dot(ca.DM(s.q) * e, e) + ca.dot(ca.DM(s.r) * (U[:, i] - ur), U[:, i] - ur) \
            + ca.dot(ca.DM(s.r_du) * (U[:, i] - prev), U[:, i] - prev)
    nlp = {"x": ca.vertcat(ca.vec(X), ca.vec(U)), "f": J, "g": ca.vertcat(*g), "p": P}
    solver = ca.nlpsol("mpc", "ipopt", nlp, {"ipopt.print_level": 0, "print_time": 0, "ipopt.tol": 1e-8})
    lbx = [-ca.inf] * (nx * (H + 1)) + list(np.tile(s.u_low, H))
    ubx = [ca.inf] * (nx * (H + 1)) + list(np.tile(s.u_high, H))

    def solve(x0v, y_ref, u_ref, u_prev, guess):
        xs = [np.asarray(x0v, float)]
        for i in range(H):
            xs.append(model.f(xs[-1], guess[i]))
        init = np.concatenate([np.stack(xs, 1).ravel(order="F"), guess.T.ravel(order="F")])
        res = solver(x0=init, p=np.concatenate([x0v, y_ref, u_ref, u_prev]), lbx=lbx, ubx=ubx, lbg=0, ubg=0)
        u = np.array(res["x"][nx * (H + 1):]).reshape(H, nu)
        return np.clip(u, s.u_low, s.u_high)

    return "CasADi + IPOPT (multiple shooting)", solve


def _closed_loop(model, s, ref, u_ref, solve_step):
    x = np.array([0.55, ref[0, 0], 0.0, 0.03, 0.0, 0.0])
    u_prev, times, cost = u_ref.copy(), [], 0.0
    for k in range(len(ref)):
        t0 = time.perf_counter()
        u = solve_step(x, ref[k], u_ref, u_prev)
        times.append(time.perf_counter() - t0)
        xn = model.f(x, u)
        cost += _stage_cost(s, model, xn, u, u_prev, ref[k], u_ref)
        x, u_prev = xn, u
    t = np.array(times[1:]) * 1e3  # the first solve is cold
    return {"median_ms": float(np.median(t)), "p95_ms": float(np.percentile(t, 95)), "max_ms": float(t.max()),
            "cost": cost}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--model", type=Path, default=ROOT / "models" / "nnss")
    ap.add_argument("--graybox", type=Path, default=None, help="use the identified gray box instead")
    ap.add_argument("--steps", type=int, default=100)
    ap.add_argument("--quick", action="store_true", help="20 steps")
    ap.add_argument("--march", default="", help="also time the C solver built for these -march= targets "
                    "(comma-separated, e.g. x86-64-v2,x86-64-v3; those this CPU cannot run are skipped)")
    args = ap.parse_args()
    from pipeline.config import load_section
    from pipeline.control.closed_loop import reference
    from pipeline.control.model import GrayBoxControlModel, from_dynamical_model
    from pipeline.control.mpc import BoxDDP, MPCSettings, shift
    from pipeline.control.params import DesignParams

    p = load_section(ROOT / "params.yaml", DesignParams)
    if args.graybox is not None:
        from pipeline.identification import load_graybox

        model = GrayBoxControlModel(load_graybox(args.graybox), substeps=2)
        name = f"gray box ({args.graybox})"
    else:
        from pipeline.models import load_model

        model = from_dynamical_model(load_model(args.model))
        name = f"nnss ({args.model})"
    m = p.for_source("gray_box" if args.graybox is not None else "black_box").mpc  # the weights its designs use
    s = MPCSettings(horizon=m.horizon, q=m.q, r=m.r, r_du=m.r_du, u_low=p.u_low, u_high=p.u_high, max_iter=m.max_iter)
    steps = 20 if args.quick else args.steps
    ref = reference(steps, model.ts, 0, (-0.3, 0.3), (-0.5, 0.5))
    u_ref = np.array([0.55, 0.03])
    from pipeline.control.cmpc import CBoxDDP, c_supported

    ddp = BoxDDP(model, s)
    numpy_run = _closed_loop(model, s, ref, u_ref, lambda x, r, ur, up: ddp.step(x, r, ur, up))
    if c_supported(model):
        cddp = CBoxDDP(model, s)
        ours, ours_name = _closed_loop(model, s, ref, u_ref, lambda x, r, ur, up: cddp.step(x, r, ur, up)), "C"
    else:  # a model without a C form
        ours, ours_name = numpy_run, "NumPy"
    try:
        base_name, base = _ipopt_solver(model, s)
        ipopt = True
    except ImportError:
        base_name, base = _slsqp_solver(model, s)
        ipopt = False
    warm = {"u": None}

    def base_step(x, r, ur, up):
        guess = np.tile(ur, (s.horizon, 1)) if warm["u"] is None else shift(warm["u"])
        warm["u"] = base(x, r, ur, up, guess)
        return warm["u"][0]

    theirs = _closed_loop(model, s, ref, u_ref, base_step)
    print(f"MPC per control step, {name}, horizon {s.horizon}, {steps} closed-loop steps; CPU: {cpu_model()}")
    print(f"{'solver':<40} {'median ms':>10} {'p95 ms':>8} {'max ms':>8} {'closed-loop cost':>17}")
    rows = [("rigtwin box-DDP (C)", ours)] if ours_name == "C" else []
    if ours_name == "C":
        from pipeline.training.native import target_runs_here

        for march in filter(None, args.march.split(",")):
            if not target_runs_here(march):
                print(f"-march={march}: skipped, this CPU cannot run it")
                continue
            other = CBoxDDP(model, s, march=march)
            rows.append((f"rigtwin box-DDP (C, -march={march})",
                         _closed_loop(model, s, ref, u_ref, lambda x, r, ur, up, o=other: o.step(x, r, ur, up))))
    for label, r in (*rows, ("rigtwin box-DDP (NumPy)", numpy_run), (base_name, theirs)):
        print(f"{label:<40} {r['median_ms']:>10.3f} {r['p95_ms']:>8.3f} {r['max_ms']:>8.3f} {r['cost']:>17.6g}")
    ratio = theirs["median_ms"] / ours["median_ms"]
    print(f"box-DDP ({ours_name}) vs {base_name}: {ratio:.2f}x faster (median), cost ratio "
          f"{ours['cost'] / theirs['cost']:.4f}; C vs NumPy box-DDP: "
          f"{numpy_run['median_ms'] / ours['median_ms']:.1f}x")
    print(json.dumps({"bench": "mpc", "median_ms": ours["median_ms"], "p95_ms": ours["p95_ms"], "solver": ours_name,
                      "numpy_median_ms": numpy_run["median_ms"],
                      "ipopt_median_ms": theirs["median_ms"] if ipopt else None,
                      "ratio_vs_ipopt": ratio if ipopt else None, "cost_ratio": ours["cost"] / theirs["cost"],
                      "baseline": base_name, "baseline_median_ms": theirs["median_ms"], "ratio_vs_baseline": ratio,
                      "model": name, "steps": steps, "cpu": cpu_model()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
