"""Stage ``evaluate``: every accepted design in closed loop (seed paper 000, Tables 3-5, Figures 17/19/21).

``python -m pipeline.stages.evaluate PARAMS CONTROLLERS_DIR MODEL_DIR GRAYBOX_DIR METRICS_JSON OUT_DIR``

Each design of ``CONTROLLERS_DIR`` (the ``design`` stage's: from the black box, and in
``graybox/`` from the identified gray box) whose status is ``accepted`` runs in closed loop
(:func:`pipeline.control.closed_loop.run_closed_loop`) with the identified gray box of
``GRAYBOX_DIR`` as the plant — the seed's "simulation" — on the seeded reference of
``design.evaluate`` (random trapezoids on both axes, ``design.evaluate.sizes[profile]``
seconds), with measurement noise. LQI and MPC run on an EKF built on the model they were
designed from. Writes ``METRICS_JSON`` (CONTRACTS ``control.json``: ``{CONTROLLER: {ENV: {mse_psi,
mse_phi, ve_um, ve_ut, step_ms, deadline_misses}}}``, ENV ``simulation`` for the black box's
designs and ``simulation_graybox_design`` for the gray box's; a refused design appears with
``status: refused`` and its reason, no figures) and ``OUT_DIR/traces.parquet`` (time, reference,
angles and inputs per run). The ``rig`` environment (the virtual rig through the serial
protocol, host in the loop) is not built yet (docs/control.md).
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.atomic import atomic_dir, write_json
from pipeline.config import load_profile, load_section, sizes_for
from pipeline.errors import RigtwinError
from pipeline.stages.common import stage_main

CONTROLLERS = ("polynomial", "lqi", "mpc")


@dataclass(frozen=True)
class Paths:
    controllers: Path
    model_dir: Path
    graybox_dir: Path
    metrics: Path
    out_dir: Path


def run(params: Path, paths: Paths) -> None:
    import numpy as np
    import polars as pl

    from pipeline.control.closed_loop import make_controller, reference, run_closed_loop
    from pipeline.control.model import GrayBoxControlModel, from_dynamical_model
    from pipeline.control.params import DesignParams
    from pipeline.identification import load_graybox
    from pipeline.models import load_model

    p = load_section(params, DesignParams)
    ev = p.evaluate
    sizes = sizes_for(ev.sizes, load_profile(params), f"{params}: design.evaluate")
    black = from_dynamical_model(load_model(paths.model_dir))
    gray_params = load_graybox(paths.graybox_dir)
    plant = GrayBoxControlModel(gray_params, ts=black.ts)  # the plant: RK4 in 10 steps per sample
    gray = GrayBoxControlModel(gray_params, ts=black.ts, substeps=2)  # the gray-box designs' own model, as designed
    n = int(round(sizes.duration_s / black.ts))
    ref = reference(n, black.ts, ev.seed, ev.psi_range, ev.phi_range)
    metrics: dict = {}
    frames = []
    for env, folder, model in (("simulation", paths.controllers, black),
                               ("simulation_graybox_design", paths.controllers / "graybox", gray)):
        for name in CONTROLLERS:
            path = folder / f"{name}.json"
            try:
                doc = json.loads(path.read_text(encoding="utf-8"))
            except (OSError, json.JSONDecodeError) as exc:
                raise RigtwinError(f"evaluate: {path}: cannot read the design: {exc}") from None
            if doc.get("status") != "accepted":
                metrics.setdefault(name, {})[env] = {"status": "refused", "reason": doc.get("reason")}
                print(f"evaluate: {name} ({env}): not run, the design was refused: {doc.get('reason')}", flush=True)
                continue
            x0 = np.asarray(doc["operating_points"][len(doc["operating_points"]) // 2]["x0"], float)
            x0[1] = ref[0, 0]
            res = run_closed_loop(make_controller(doc, model), plant, x0, ref, black.ts, ev.noise_std, ev.seed,
                                  np.asarray(p.u_low), np.asarray(p.u_high))
            metrics.setdefault(name, {})[env] = res.metrics | {"status": "accepted"}
            frames.append(pl.DataFrame({"controller": name, "env": env, "t": res.t, "psi_ref": res.ref[:, 0],
                                        "phi_ref": res.ref[:, 1], "psi": res.y[:, 0], "phi": res.y[:, 1],
                                        "u_m": res.u[:, 0], "u_t": res.u[:, 1]}))
            m = res.metrics
            print(f"evaluate: {name} ({env}): MSE psi {m['mse_psi']:.3e} phi {m['mse_phi']:.3e} rad^2, V_E(du) "
                  f"{m['ve_um']:.3g} / {m['ve_ut']:.3g}, {m['step_ms']:.2f} ms per step", flush=True)
    with atomic_dir(paths.out_dir) as tmp:
        if frames:
            pl.concat(frames).write_parquet(tmp / "traces.parquet")
    write_json(paths.metrics, metrics)


def main(argv: list[str] | None = None) -> int:
    return stage_main("evaluate", __doc__, run, Paths, argv)


if __name__ == "__main__":
    sys.exit(main())
