"""deepSI's SUBNET on one benchmark split, under a wall-clock budget (runs in .venv-peers).

``python deepsi_driver.py SPLIT.npz OUT.json --budget S --seed K [--nx N --na A --T T --batch B]``

SPLIT.npz (written by benchmarks/sysid_peers.py from the official loader's split): ``train_u/y``,
``val_u/y`` (the end of the training record), ``ts``, and per test set ``test__<key>__u/y/n_init``.
deepSI 0.4.4's ``fit`` has an iteration count but no time budget: the loss function raises
KeyboardInterrupt once the budget is spent, and ``fit`` then keeps its best-validation model
(its own behaviour on Ctrl-C). Its checkpoints (cloudpickle) go to a scratch HOME, never read.
Writes OUT.json: ``{peer, settings, seconds, iterations, tests: {key: rmse}}`` (loader units).
"""

import argparse
import json
import os
import sys
import tempfile
import time

import numpy as np


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("split")
    ap.add_argument("out")
    ap.add_argument("--budget", type=float, required=True)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--nx", type=int, default=4)
    ap.add_argument("--na", type=int, default=20)
    ap.add_argument("--T", type=int, default=50)
    ap.add_argument("--batch", type=int, default=256)
    a = ap.parse_args()
    os.environ["HOME"] = tempfile.mkdtemp(prefix="deepsi-home-")   # ~/.deepSI-checkpoints lands here
    import torch
    torch.set_num_threads(1)
    torch.manual_seed(a.seed)
    import deepSI as dsi
    from nonlinear_benchmarks import Input_output_data

    z = np.load(a.split)
    ts = float(z["ts"])
    train = Input_output_data(u=z["train_u"][:, 0], y=z["train_y"][:, 0], sampling_time=ts)
    val = Input_output_data(u=z["val_u"][:, 0], y=z["val_y"][:, 0], sampling_time=ts)
    nu, ny, norm = dsi.get_nu_ny_and_auto_norm(train)
    model = dsi.SUBNET(nu, ny, norm, nx=a.nx, nb=a.na, na=a.na)
    t0 = time.monotonic()
    counter = {"its": 0}

    def loss(model, *batch):
        if time.monotonic() - t0 > a.budget:
            raise KeyboardInterrupt
        counter["its"] += 1
        return dsi.fitting.compute_NMSE(model, *batch)

    import contextlib
    import io
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
        dsi.fit(model, train, val, n_its=10**9, T=a.T, batch_size=a.batch, val_freq=100, loss_fun=loss)
    seconds = time.monotonic() - t0
    tests = {}
    keys = sorted({k.split("__")[1] for k in z.files if k.startswith("test__")})
    for key in keys:
        u, y, n = z[f"test__{key}__u"][:, 0], z[f"test__{key}__y"][:, 0], int(z[f"test__{key}__n_init"])
        if a.na > n:
            print(f"deepsi_driver: na {a.na} exceeds the test window {n}", file=sys.stderr)
            return 2
        sim = model.simulate(Input_output_data(u=u, y=np.concatenate([y[:n], np.zeros(len(y) - n)]), sampling_time=ts))
        tests[key] = float(np.sqrt(np.mean((sim.y[n:] - y[n:]) ** 2)))
    with open(a.out, "w") as fh:
        json.dump({"peer": "deepsi_subnet", "settings": vars(a), "seconds": seconds, "iterations": counter["its"],
                   "tests": tests}, fh)
    return 0


if __name__ == "__main__":
    sys.exit(main())
