"""The field's peers beside rigtwin on the official benchmark splits, at an equal wall-time budget.

``python benchmarks/sysid_peers.py [--quick] [--budget S] [--benchmarks NAME ...] [--json-out F]``

For each benchmark (Cascaded Tanks, Silverbox, EMPS by default; ``--quick``: Cascaded Tanks with a
20 s budget) the official split comes from the loader through rigtwin's verified path
(:func:`pipeline.sysid.source.load_benchmark`), the validation record is the end of the training
record as in the benchmarks case (``cases/benchmarks/params.yaml``). Then, one after the other on
one thread each, with the same budget of wall-clock seconds of training:

- **rigtwin** ``nnss`` and ``pnarx`` with the case's setup (:func:`pipeline.sysid.fit.fit` with
  ``max_seconds``; constant learning rate, since the iteration count is open; the pipeline's
  stability check on the whole training record; ``pnarx``'s least-squares start and its
  output-error refinement count in its budget), seed 0;
- **deepSI** SUBNET (``deepsi==0.4.4``; nx 4, na = nb = min(20, n_init), T 50, Adam), seed 0;
- **SysIdentPy** polynomial NARX (``sysidentpy==0.9.0``; FROLS + least squares, degree and lags
  chosen on the validation record).

The peers run in their own environment (``.venv-peers``: ``make peers-venv``, from
benchmarks/peers-requirements.txt) because they pin older nonlinear-benchmarks and numpy than
rigtwin. Test sets are used for the printed RMSE only, never for a choice. Prints a table
(simulation RMSE in the benchmark's unit, training seconds, ours / peer) and, last, one JSON line
``{"bench": "sysid_peers", "budget_s", "cpu", "results": {TEST: {PEER: {"rmse", "seconds"}}}, "ratios": {TEST:
{OURS: {PEER: ours / peer}}}}`` (OURS: ``rigtwin_nnss``, ``rigtwin_pnarx``; a model of ours whose
training kept no weights within the budget, every candidate failing the long-record check, has
``rmse`` null, its reason in ``failed`` and null ratios); ``--json-out`` also writes the ``results`` to a file
(``reports/benchmarks_peers.json``: the peers column of the report).
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.sysid.case import _structure  # noqa: E402
from pipeline.sysid.catalog import BENCHMARKS  # noqa: E402
from pipeline.sysid.fit import FitSettings, SysidFitError, fit, score  # noqa: E402
from pipeline.sysid.models import build  # noqa: E402
from pipeline.sysid.params import BenchmarksParams, load_case_params  # noqa: E402
from pipeline.sysid.source import load_benchmark  # noqa: E402

PEERS_PYTHON = ROOT / ".venv-peers" / "bin" / "python"


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _split(name: str, params: BenchmarksParams, tmp: Path) -> tuple[Path, dict]:
    data = load_benchmark(name, None if params.data is None else Path(params.data))
    setup = params.setup[name]
    rec = data.train[0]
    cut = int(round(len(rec.y) * (1 - setup.val_fraction)))
    arrays = {"train_u": rec.u[:cut], "train_y": rec.y[:cut], "val_u": rec.u[cut - setup.n_past:],
              "val_y": rec.y[cut - setup.n_past:], "ts": np.array(rec.ts)}
    for key, t in data.tests.items():
        arrays[f"test__{key}__u"], arrays[f"test__{key}__y"] = t.u, t.y
        arrays[f"test__{key}__n_init"] = np.array(t.n_init)
    path = tmp / f"{name}.npz"
    np.savez(path, **arrays)
    return path, {"data": data, "cut": cut}


def _ours(name: str, params: BenchmarksParams, split: dict, budget: float, family: str = "nnss") -> dict:
    setup, rec = params.setup[name], split["data"].train[0]
    cut = split["cut"]
    lr = setup.lr_for(family)   # as the case's training (train_models)
    model = build(family, rec.ts, _structure(family, setup), setup.n_past)
    s = FitSettings(iterations=10**7, batch_size=setup.batch_size, horizon=setup.horizon, lr=lr,
                    lr_final=lr, val_every=params.val_every, seed=0, max_seconds=budget,
                    refine=setup.refine_for(family))
    t0 = time.monotonic()
    try:
        r = fit(model, [(rec.u[:cut], rec.y[:cut])], (rec.u[cut - setup.n_past:], rec.y[cut - setup.n_past:]), s,
                label=name, stability=(rec.u, rec.y))
    except SysidFitError as exc:   # no weights passed the checks within the budget: say so, keep going
        return {"seconds": time.monotonic() - t0, "failed": str(exc), "tests": {k: None for k in split["data"].tests}}
    # r.seconds: from the start of fit, its closed-form start included (as the peers' figure counts from their fit call)
    return {"seconds": r.seconds, "tests": {k: score(model, t.u, t.y, t.n_init) for k, t in split["data"].tests.items()}}


def _peer(driver: str, npz: Path, budget: float, extra: list[str], tmp: Path) -> dict:
    out = tmp / f"{driver}-{npz.stem}.json"
    cmd = [str(PEERS_PYTHON), str(ROOT / "benchmarks" / "peers" / f"{driver}.py"), str(npz), str(out),
           "--budget", str(budget), *extra]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=budget * 3 + 600)
    if r.returncode != 0:
        raise SystemExit(f"sysid_peers: {driver} failed ({r.returncode}): {r.stderr.strip().splitlines()[-1:]}")
    return json.loads(out.read_text())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--budget", type=float, default=None, help="training seconds per model (default 300; quick 20)")
    ap.add_argument("--benchmarks", nargs="+", default=None, choices=sorted(BENCHMARKS))
    ap.add_argument("--json-out", type=Path, default=None)
    a = ap.parse_args(argv)
    if not PEERS_PYTHON.exists():
        print(f"sysid_peers: {PEERS_PYTHON} is absent: `make peers-venv` creates the peers' environment "
              "(benchmarks/peers-requirements.txt)", file=sys.stderr)
        return 2
    budget = a.budget if a.budget is not None else (20.0 if a.quick else 300.0)
    names = a.benchmarks or (["cascaded_tanks"] if a.quick else ["cascaded_tanks", "silverbox", "emps"])
    params, _ = load_case_params(ROOT / "cases" / "benchmarks" / "params.yaml")
    results: dict[str, dict[str, dict]] = {}
    rows = []
    with tempfile.TemporaryDirectory(prefix="rigtwin-peers-") as tmp_:
        tmp = Path(tmp_)
        for name in names:
            b = BENCHMARKS[name]
            npz, split = _split(name, params, tmp)
            n_init = min(t.n_init for t in split["data"].tests.values())
            runs = {"rigtwin_nnss": _ours(name, params, split, budget),
                    "rigtwin_pnarx": _ours(name, params, split, budget, "pnarx"),
                    "deepsi_subnet": _peer("deepsi_driver", npz, budget, ["--na", str(min(20, n_init))], tmp),
                    "sysidentpy_frols": _peer("sysidentpy_driver", npz, budget, [], tmp)}
            for test in b.tests:
                results[test] = {}
                for peer, r in runs.items():
                    v = r["tests"][test]
                    diverged = v is not None and not math.isfinite(v)
                    results[test][peer] = {"rmse": None if v is None or diverged else v * b.scale,
                                           "seconds": round(r["seconds"], 1)}
                    if "failed" in r or diverged:
                        results[test][peer]["failed"] = r.get("failed", f"the free run over the test record diverges (RMSE {v})")
                for peer, v in results[test].items():
                    rows.append((test, peer, v["rmse"], b.unit, v["seconds"]))
    ours = ("rigtwin_nnss", "rigtwin_pnarx")
    ratios = {t: {o: {p: (r[o]["rmse"] / v["rmse"] if r[o]["rmse"] is not None and v["rmse"] is not None else None)
                      for p, v in r.items() if p not in ours} for o in ours}
              for t, r in results.items()}
    print(f"simulation RMSE on the official test sets, {budget:.0f} s of training each, one thread, {_cpu()}")
    print(f"{'test set':<34} {'model':<18} {'RMSE':>10} {'unit':<4} {'seconds':>8}")
    for test, peer, rmse, unit, sec in rows:
        shown = f"{rmse:>10.4g}" if rmse is not None else f"{'no model':>10}"
        print(f"{test:<34} {peer:<18} {shown} {unit:<4} {sec:>8.1f}")
    for test, r in ratios.items():
        for o, rr in r.items():
            print(f"{test}: {o} / " + ", ".join(f"{p} {v:.2f}" if v is not None else f"{p} -" for p, v in rr.items()))
    if a.json_out is not None:
        a.json_out.parent.mkdir(parents=True, exist_ok=True)
        a.json_out.write_text(json.dumps({"budget_s": budget, "cpu": _cpu(), "results": results}, indent=2) + "\n")
    print(json.dumps({"bench": "sysid_peers", "budget_s": budget, "cpu": _cpu(), "results": results, "ratios": ratios}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
