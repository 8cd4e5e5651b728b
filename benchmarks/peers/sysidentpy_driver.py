"""SysIdentPy's polynomial NARX (FROLS structure selection, least squares) on one benchmark split,
its degree and lags chosen on the validation record (runs in .venv-peers).

``python sysidentpy_driver.py SPLIT.npz OUT.json --budget S``

A grid of degree 1-3 x lags 1-5 is fitted on the training part in that order until the budget is
spent; each candidate is simulated freely over the validation record (the end of the training
record) and the one with the lowest validation RMSE is kept (a candidate whose simulation is not
finite is dropped: larger polynomial models diverge in free run). Only the kept model is
simulated on the test sets. Writes OUT.json like deepsi_driver.py.
"""

import argparse
import json
import sys
import time
import warnings

import numpy as np


def _sim(model, u, y, n):
    y0 = np.concatenate([y[:n], np.zeros(len(y) - n)]).reshape(-1, 1)
    with warnings.catch_warnings(), np.errstate(all="ignore"):
        warnings.simplefilter("ignore")
        yhat = model.predict(X=u.reshape(-1, 1), y=y0)[:, 0]
    return yhat


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("split")
    ap.add_argument("out")
    ap.add_argument("--budget", type=float, required=True)
    a = ap.parse_args()
    from sysidentpy.basis_function import Polynomial
    from sysidentpy.model_structure_selection import FROLS
    from sysidentpy.parameter_estimation import LeastSquares

    z = np.load(a.split)
    tu, ty, vu, vy = z["train_u"][:, 0], z["train_y"][:, 0], z["val_u"][:, 0], z["val_y"][:, 0]
    t0 = time.monotonic()
    best = (np.inf, None, None)
    tried = []
    for degree in (1, 2, 3):
        for lag in (1, 2, 3, 4, 5):
            if time.monotonic() - t0 > a.budget:
                break
            model = FROLS(order_selection=True, n_info_values=20, ylag=lag, xlag=lag, info_criteria="aic",
                          estimator=LeastSquares(), basis_function=Polynomial(degree=degree))
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model.fit(X=tu.reshape(-1, 1), y=ty.reshape(-1, 1))
            n = model.max_lag
            yhat = _sim(model, vu, vy, n)
            rmse = float(np.sqrt(np.mean((yhat[n:] - vy[n:]) ** 2)))
            if not np.isfinite(rmse):
                rmse = float("inf")
            tried.append({"degree": degree, "lag": lag, "val_rmse": rmse})
            if rmse < best[0]:
                best = (rmse, model, {"degree": degree, "lag": lag})
    seconds = time.monotonic() - t0
    model = best[1]
    tests = {}
    keys = sorted({k.split("__")[1] for k in z.files if k.startswith("test__")})
    for key in keys:
        u, y, n_init = z[f"test__{key}__u"][:, 0], z[f"test__{key}__y"][:, 0], int(z[f"test__{key}__n_init"])
        yhat = _sim(model, u, y, n_init)
        tests[key] = float(np.sqrt(np.mean((yhat[n_init:] - y[n_init:]) ** 2)))
    with open(a.out, "w") as fh:
        json.dump({"peer": "sysidentpy_frols", "settings": {"chosen": best[2], "tried": tried}, "seconds": seconds,
                   "iterations": len(tried), "tests": tests}, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
