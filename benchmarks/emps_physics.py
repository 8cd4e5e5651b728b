"""EMPS with a physical model: how far a 1-DOF rigid body with friction gets, chosen on validation.

    python benchmarks/emps_physics.py [--quick] [--json-out F]

The EMPS benchmark (Janot, Gautier & Brunot 2019) is a prismatic joint driven by a DC motor: its
reference model is ``M q'' = g_tau u - F_v q' - F_c sign(q') - offset``. None of rigtwin's neural
families beats the published LTI state-space baseline there (5.53 mm; the term-selected polynomial
NARX does, docs/benchmarks.md); this script measures what that physical structure gives on the same
official split, as a reference for the issue's EMPS target. Each variant integrates ``q' = v``, ``v' = theta . phi(v, q, u)`` with the
semi-implicit Euler step at the benchmark's Ts (1 ms), ``sign`` smoothed as ``tanh(v / 3 mm/s)``:

- ``coulomb``: ``phi = [u, v, tanh(v/eps), 1]`` (the reference model, divided by M);
- ``stribeck``: + ``tanh(v/eps) exp(-(v / 20 mm/s)^2)`` (friction falling from breakaway);
- ``asymmetric``: + ``max(tanh(v/eps), 0)`` (a different Coulomb level in each direction);
- ``spring``: + ``q`` (a position-dependent force, e.g. the cable).

``theta`` starts from the inverse-dynamics least squares (IDIM-LS: ``q'`` and ``q''`` from the
training part's position, zero-phase 4th-order Butterworth at 20 Hz and central differences) and is
then refined on the **output error** of the free run over the training part (``scipy.optimize.
least_squares``). The training part and the validation record are the benchmarks case's
(``cases/benchmarks/params.yaml``: the last ``val_fraction`` of the training record); a variant is
chosen by its validation RMSE only; the test RMSE (the initialisation window excluded, as the
benchmark's rules say) is printed for every variant, never used (``--quick``: the reference model only). Prints the table, the CPU and, last,
one JSON line ``{"bench": "emps_physics", "cpu", "variants": {NAME: {"theta", "train_mm", "val_mm",
"test_mm", "fit_seconds"}}, "chosen", "chosen_test_mm", "lti_ss_mm"}``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.machine import cpu_model  # noqa: E402

EPS = 3e-3          # m/s: the smoothing of sign(v)
V_STRIBECK = 0.02   # m/s

#: variant -> its features beyond the reference model's, as a function of (v, q)
VARIANTS: dict[str, Callable[[float, float], list[float]]] = {
    "coulomb": lambda v, q: [],
    "stribeck": lambda v, q: [np.tanh(v / EPS) * np.exp(-(v / V_STRIBECK) ** 2)],
    "asymmetric": lambda v, q: [max(np.tanh(v / EPS), 0.0)],
    "spring": lambda v, q: [q],
}


def features(variant: str, v: float, q: float, u: float) -> list[float]:
    """``phi(v, q, u)`` of ``variant`` (module docstring)."""
    return [u, v, float(np.tanh(v / EPS)), 1.0, *VARIANTS[variant](v, q)]


def simulate(variant: str, theta: np.ndarray, u: np.ndarray, q0: float, v0: float, ts: float) -> np.ndarray:
    """The free run's positions ``q(0 .. N-1)`` from ``q(0) = q0``, ``v(0) = v0`` under the inputs ``u``."""
    q, v = float(q0), float(v0)
    out = np.empty(len(u))
    for k in range(len(u)):
        out[k] = q
        v = v + ts * float(np.dot(theta, features(variant, v, q, float(u[k]))))
        if not np.isfinite(v):
            out[k:] = np.nan
            break
        q = q + ts * v
    return out


def idim_ls(variant: str, u: np.ndarray, q: np.ndarray, ts: float, cutoff_hz: float = 20.0) -> np.ndarray:
    """``theta`` by least squares on the inverse dynamics (``q'``, ``q''`` from the filtered position)."""
    from scipy.signal import butter, filtfilt

    b, a = butter(4, cutoff_hz * 2 * ts)
    qf, uf = filtfilt(b, a, q), filtfilt(b, a, u)
    v = np.gradient(qf, ts)
    acc = np.gradient(v, ts)
    phi = np.array([features(variant, vk, qk, uk) for vk, qk, uk in zip(v, qf, uf)])
    theta, *_ = np.linalg.lstsq(phi, acc, rcond=None)
    return theta


def fit_output_error(variant: str, u: np.ndarray, q: np.ndarray, ts: float) -> np.ndarray:
    """IDIM-LS, then ``theta`` refined on the free run's error over ``(u, q)`` (from rest at ``q[0]``)."""
    from scipy.optimize import least_squares

    theta0 = idim_ls(variant, u, q, ts)

    def residual(theta: np.ndarray) -> np.ndarray:
        r = simulate(variant, theta, u, q[0], 0.0, ts) - q
        return np.where(np.isfinite(r), r, 1.0)

    return least_squares(residual, theta0, x_scale=np.maximum(np.abs(theta0), 0.05), diff_step=1e-4).x


def rmse(variant: str, theta: np.ndarray, u: np.ndarray, q: np.ndarray, ts: float, n_init: int, scale: float) -> float:
    """Free-run RMSE of the record, the first ``n_init`` samples excluded. The run starts at its second
    sample with ``v(1) = (q(1) - q(0)) / Ts``, the velocity the semi-implicit step itself implies."""
    sim = np.concatenate([q[:1], simulate(variant, theta, u[1:], q[1], (q[1] - q[0]) / ts, ts)])
    return float(scale * np.sqrt(np.mean((sim[n_init:] - q[n_init:]) ** 2)))


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the reference model only")
    ap.add_argument("--json-out", type=Path, default=None)
    args = ap.parse_args()
    from pipeline.sysid.catalog import BENCHMARKS, PUBLISHED
    from pipeline.sysid.params import load_case_params
    from pipeline.sysid.source import load_benchmark

    params, _ = load_case_params(ROOT / "cases" / "benchmarks" / "params.yaml")
    setup, bench = params.setup["emps"], BENCHMARKS["emps"]
    data = load_benchmark("emps")
    train, test = data.train[0], data.tests["emps"]
    ts, n = train.ts, len(train.y)
    cut = int(round(n * (1.0 - setup.val_fraction)))
    u_tr, q_tr = train.u[:cut, 0], train.y[:cut, 0]
    u_va, q_va = train.u[cut:, 0], train.y[cut:, 0]
    rows = {}
    for variant in (["coulomb"] if args.quick else VARIANTS):
        t0 = time.perf_counter()
        theta = fit_output_error(variant, u_tr, q_tr, ts)
        rows[variant] = {"theta": [float(x) for x in theta], "fit_seconds": round(time.perf_counter() - t0, 1),
                         "train_mm": rmse(variant, theta, u_tr, q_tr, ts, 0, bench.scale),
                         "val_mm": rmse(variant, theta, u_va, q_va, ts, 0, bench.scale),
                         "test_mm": rmse(variant, theta, test.u[:, 0], test.y[:, 0], ts, test.n_init, bench.scale)}
        r = rows[variant]
        print(f"{variant:11s} train {r['train_mm']:6.2f} mm  val {r['val_mm']:6.2f} mm  test {r['test_mm']:6.2f} mm"
              f"  ({r['fit_seconds']} s)", flush=True)
    chosen = min(rows, key=lambda k: rows[k]["val_mm"])
    lti = float(PUBLISHED["emps"]["lti_ss"])
    print(f"cpu: {cpu_model()}")
    print(f"chosen on validation: {chosen}, test {rows[chosen]['test_mm']:.2f} mm; the LTI state-space baseline "
          f"{lti} mm (ratio {rows[chosen]['test_mm'] / lti:.2f})")
    doc = {"bench": "emps_physics", "cpu": cpu_model(), "variants": rows, "chosen": chosen,
           "chosen_test_mm": rows[chosen]["test_mm"], "lti_ss_mm": lti}
    if args.json_out:
        args.json_out.write_text(json.dumps(doc, indent=2) + "\n")
    print(json.dumps(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
