"""Benchmark: how wrong the nominal CE 150 model is on the virtual rig's truth.

Runs the stand-in data-collection controller (pipeline.experiments.controller, mode 0, both
axes) in closed loop on :class:`~pipeline.plants.ce150.TruthRig` (default truth parameters,
encoder feedback) with random references — trapezoids in the ranges of the ``interactions``
experiment design (psi in [-35, 30] deg, phi in [-100, 100] deg), or steps every 8 s as in
docs/ce150_reference.md section 10 (``--reference step``). Then, from every sample's *true*
state mapped onto the nominal 6-state vector (no EKF), it predicts 10 steps (0.5 s) ahead with
the nominal model and the logged (saturated, undelayed) inputs, and reports the MSE of the
10th-step prediction against the true angles, in rad², beside the seed paper's Table 2 gray-box
figures (0.097460 / 0.121542). The same is done for the plain Humusoft 9-state truth
(ce150_reference.md section 10, first row) for contrast.

Prints a table and, as the last line, one JSON object ``{"bench": "plant_mismatch", ...}``.
``--quick`` simulates 150 s per truth (< 1 minute); ``--ablate`` adds a row per group of truth
effects switched off on its own (how much each contributes).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import numpy as np

from pipeline.experiments.controller import DataCollectionController
from pipeline.plants import CE150Nominal, CE150Truth, CE150TruthParams, TruthRig, load_params

SEED_TABLE2 = {"psi": 0.097460, "phi": 0.121542}  # seed paper 000, Table 2, gray-box row
HORIZON = 10

#: --ablate: each group of truth effects switched off on its own (the values that remove it).
ABLATIONS: dict[str, dict[str, object]] = {
    "manual a1, a2, tau_g, I_phi, B_phi": dict(a1=0.105, a2=0.033, tau_g=0.0383, I_phi=0.00414, B_phi=0.00869),
    "no elevation-dependent azimuth": dict(inertia_elev_fraction=0.0, tail_arm_cos_weight=0.0, reaction_cos_weight=0.0),
    "no cable": dict(k_cable=0.0),
    "no Coulomb/stiction": dict(coulomb_psi=0.0, stiction_psi=0.0, coulomb_phi=0.0, stiction_phi=0.0),
    "no dead zones": dict(dead_zone_m=0.0, dead_zone_t=0.0),
    "symmetric thrust": dict(reverse_thrust_m=1.0, reverse_thrust_t=1.0),
    "no CoG offset": dict(cog_offset=0.0),
    "no encoder noise": dict(noise_counts_psi=0.0, noise_counts_phi=0.0),
    "no delay": dict(delay_samples=0),
}


def references(kind: str, n: int, ts: float, rng: np.random.Generator) -> np.ndarray:
    """Random references (n, 2) [rad]: trapezoids (interactions design ranges) or 8 s steps."""
    out = np.zeros((n, 2))
    ranges = [(-35.0, 30.0), (-100.0, 100.0)]
    holds = [(4.0, 12.0), (8.0, 20.0)]
    ramps = [(0.5, 3.0), (2.0, 8.0)]
    for axis in range(2):
        lo, hi = (math.radians(v) for v in ranges[axis])
        k, value = 0, 0.0 if axis == 1 else lo
        while k < n:
            target = rng.uniform(lo, hi)
            if kind == "step":
                ramp, hold = 0, int(round(8.0 / ts))
            else:
                ramp = int(round(rng.uniform(*ramps[axis]) / ts))
                hold = int(round(rng.uniform(*holds[axis]) / ts))
            seg = np.concatenate([np.linspace(value, target, ramp + 1)[1:], np.full(hold, target)])
            out[k : k + len(seg), axis] = seg[: n - k]
            k += len(seg)
            value = target
    return out


def closed_loop(params: CE150TruthParams, seconds: float, seed: int, kind: str) -> dict[str, np.ndarray]:
    """Closed loop on the truth rig: true states X (n, 9), inputs U (n, 2), references R."""
    rig = TruthRig(params, seed=seed)
    ctrl = DataCollectionController(CE150Nominal(), ts=rig.ts)
    n = int(round(seconds / rig.ts))
    refs = references(kind, n, rig.ts, np.random.default_rng(seed + 1000))
    X, U, Y = np.zeros((n, 9)), np.zeros((n, 2)), np.zeros((n, 2))
    for k in range(n):
        psi, phi = rig.counts_to_rad(*rig.read_encoders())
        u = ctrl.step(psi, phi, float(refs[k, 0]), float(refs[k, 1]))
        X[k], Y[k] = rig.true_state, (psi, phi)
        U[k] = rig.apply(np.array(u))
        rig.advance()
    return {"X": X, "U": U, "R": refs, "Y": Y}


def n_step_mse(X: np.ndarray, U: np.ndarray, horizon: int = HORIZON, skip: int = 0) -> tuple[float, float]:
    """MSE (psi, phi) [rad²] of the nominal model's ``horizon``-step prediction from true states."""
    nominal = CE150Nominal()
    starts = np.arange(skip, len(X) - horizon)
    xh = CE150Truth.to_nominal_state(X[starts])
    for j in range(horizon):
        xh = nominal.step(xh, U[starts + j], 0.05)
    err = nominal.output(xh) - CE150Truth(CE150TruthParams()).output(X[starts + horizon])
    mse = np.mean(err**2, axis=0)
    return float(mse[0]), float(mse[1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="150 s per truth (< 1 minute)")
    parser.add_argument("--seconds", type=float, default=None, help="simulated time per truth [s]")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--reference", choices=["trapezoid", "step"], default="trapezoid")
    parser.add_argument("--truth", type=Path, default=None, help="truth parameter YAML (default: built-in)")
    parser.add_argument("--ablate", action="store_true", help="also switch each truth effect off in turn")
    args = parser.parse_args(argv)
    seconds = args.seconds or (150.0 if args.quick else 600.0)
    default = load_params(CE150TruthParams, args.truth, "truth") if args.truth else CE150TruthParams()
    truths = {
        "default truth": default,
        # the plain Humusoft form, but with the truth's main-motor time constant: with the
        # manual's T1 = 0.3 s the stand-in controller cannot hold the elevation (docs/plants.md)
        "Humusoft form only": dataclasses.replace(CE150TruthParams.humusoft(), T1=CE150TruthParams().T1),
    }
    if args.ablate:
        truths.update({label: dataclasses.replace(default, **over) for label, over in ABLATIONS.items()})
    results: dict[str, dict[str, float]] = {}
    t0 = time.perf_counter()
    for label, params in truths.items():
        run = closed_loop(params, seconds, args.seed, args.reference)
        skip = int(round(5.0 / 0.05))  # leave out the lift-off from the lower stop
        mse_psi, mse_phi = n_step_mse(run["X"], run["U"], skip=skip)
        track = run["R"][skip:, 0] - run["X"][skip:, 5]
        results[label] = {
            "mse_psi": mse_psi,
            "mse_phi": mse_phi,
            "rms_track_psi_deg": math.degrees(float(np.sqrt(np.mean(track**2)))),
        }
    wall = time.perf_counter() - t0
    print(f"nominal model, {HORIZON}-step-ahead prediction from the true state; "
          f"{seconds:.0f} s closed loop per truth, {args.reference} references, seed {args.seed}")
    w = max(len(label) for label in results) + 2
    print(f"{'truth':<{w}}{'MSE psi [rad^2]':>17}{'MSE phi [rad^2]':>17}{'RMS psi track [deg]':>22}")
    for label, r in results.items():
        print(f"{label:<{w}}{r['mse_psi']:>17.5f}{r['mse_phi']:>17.5f}{r['rms_track_psi_deg']:>22.2f}")
    print(f"{'seed paper Table 2':<{w}}{SEED_TABLE2['psi']:>17.5f}{SEED_TABLE2['phi']:>17.5f}{'':>22}")
    d, h = results["default truth"], results["Humusoft form only"]
    print(json.dumps({
        "bench": "plant_mismatch",
        "horizon": HORIZON,
        "seconds": seconds,
        "reference": args.reference,
        "seed": args.seed,
        "mse_psi": d["mse_psi"],
        "mse_phi": d["mse_phi"],
        "seed_mse_psi": SEED_TABLE2["psi"],
        "seed_mse_phi": SEED_TABLE2["phi"],
        "humusoft_mse_psi": h["mse_psi"],
        "humusoft_mse_phi": h["mse_phi"],
        "rms_track_psi_deg": d["rms_track_psi_deg"],
        "ablation": {k: [v["mse_psi"], v["mse_phi"]] for k, v in results.items() if k in ABLATIONS},
        "wall_s": round(wall, 2),
    }))


if __name__ == "__main__":
    main()
