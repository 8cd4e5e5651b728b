"""Stage ``evaluate``: every accepted design in closed loop (seed paper 000, Tables 3-5, Figures 17/19/21).

``python -m pipeline.stages.evaluate PARAMS CONTROLLERS_DIR MODEL_DIR GRAYBOX_DIR METRICS_JSON OUT_DIR CLOSED_LOOP_DIR``

Each design of ``CONTROLLERS_DIR`` (the ``design`` stage's: from the black box, and in
``graybox/`` from the identified gray box) whose status is ``accepted`` runs in closed loop
(:func:`pipeline.control.closed_loop.run_closed_loop`) with the identified gray box of
``GRAYBOX_DIR`` as the plant — the seed's "simulation" — on the seeded reference of
``design.evaluate`` (random trapezoids on both axes, ``design.evaluate.sizes[profile]``
seconds, after ``design.evaluate.settle_s`` seconds of settling that the figures leave out: from
rest on the lower stop, as the rig, the elevation reference ramps up over
``design.evaluate.liftoff_s`` seconds to its first value and holds it: the loop lifts off and
settles), with measurement noise, each input acting the design's ``delay_samples`` later (the
loop it was designed for). LQI and MPC run on an EKF built on the model they were designed from. Writes ``METRICS_JSON`` (CONTRACTS ``control.json``: ``{CONTROLLER: {ENV: {mse_psi,
mse_phi, ve_um, ve_ut, step_ms, deadline_misses}}}``, ENV ``simulation`` for the black box's
designs and ``simulation_graybox_design`` for the gray box's; a refused design appears with
``status: refused`` and its reason, no figures) and ``OUT_DIR/traces.parquet`` (time, reference,
angles and inputs per run).

The same designs then run on the **virtual rig** (``rig`` and ``rig_graybox_design``; and
``rig_perturbed``, ``rig_perturbed_graybox_design`` on that truth with the fields of
``design.evaluate.perturbed_scale`` scaled, its YAML kept beside the recordings; an empty
``perturbed_scale`` leaves these out): a fresh
``rigtwin sim-rig`` process per run (from rest on the lower stop, the same noise stream, so a
run does not depend on the runs before it) with the ``rig.truth`` plant, seed
``design.evaluate.seed``, in lockstep (``--speed 0``), the controller on the host closing the
loop over the serial protocol (:func:`pipeline.control.on_rig.run_on_rig`, the code of
``rigtwin control``; protocol mode 3: the input computed from sample k acts from k + 1), every
run recorded to ``CLOSED_LOOP_DIR/<ENV>/<CONTROLLER>.mcap`` (``datasets/closed_loop``); its figures
come from the measured (encoder) angles, ``deadline_misses`` are the samples the device marked
late (none in lockstep by construction; ``step_ms`` is the host's compute time per step). A run
that does not complete (the controller's input not finite, the device's watchdog) is
``status: failed`` with the reason, no figures. The controllers of ``design.evaluate.realtime``
(default: the MPC) run once more on ``rig.truth`` in **real time** (``--speed 1``: ``rig_realtime``,
``rig_realtime_graybox_design``; a command later than its sample is applied late and counted in
``deadline_misses``, docs/protocol.md 7.8). Every accepted design of ``design.evaluate.deployed`` (default: all) then runs **deployed**
(``deployed``, ``deployed_graybox_design``, on ``rig.truth`` in lockstep): its controller image — the
bytes the deploy bundle ships — uploaded to a fresh virtual rig over the protocol's parameter upload
and run onboard in mode 4 through the device's float32 C (:func:`pipeline.control.on_rig.run_deployed`;
``replay_max_abs`` checks that the inputs the device applied are the C's). Traces and recordings hold
the settling too (``t < 0`` in ``traces.parquet``).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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
    closed_loop_dir: Path


def run(params: Path, paths: Paths) -> None:
    import numpy as np
    import polars as pl

    from pipeline.control.closed_loop import make_controller, run_closed_loop
    from pipeline.control.on_rig import evaluation_reference
    from pipeline.control.model import GrayBoxControlModel, from_dynamical_model
    from pipeline.control.params import DesignParams
    from pipeline.identification import load_graybox
    from pipeline.models import load_model
    from pipeline.plants.ce150 import CE150Nominal

    p = load_section(params, DesignParams)
    ev = p.evaluate
    sizes = sizes_for(ev.sizes, load_profile(params), f"{params}: design.evaluate")
    black = from_dynamical_model(load_model(paths.model_dir))
    gray_params = load_graybox(paths.graybox_dir)
    plant = GrayBoxControlModel(gray_params, ts=black.ts)  # the plant: RK4 in 10 steps per sample
    gray = GrayBoxControlModel(gray_params, ts=black.ts, substeps=2)  # the gray-box designs' own model, as designed
    rest = CE150Nominal(gray_params).initial_state()  # on the lower stop, rotors still
    n = int(round(sizes.duration_s / black.ts))
    settle = int(round(ev.settle_s / black.ts))
    liftoff = int(round(ev.liftoff_s / black.ts))
    ref = evaluation_reference(n, settle, black.ts, ev.seed, ev.psi_range, ev.phi_range, liftoff=liftoff)
    t = (np.arange(len(ref)) - settle) * black.ts
    designs = {folder: {name: _read_design(folder / f"{name}.json") for name in CONTROLLERS}
               for folder in (paths.controllers, paths.controllers / "graybox")}
    metrics: dict = {}
    frames = []
    for env, folder, model in (("simulation", paths.controllers, black),
                               ("simulation_graybox_design", paths.controllers / "graybox", gray)):
        for name in CONTROLLERS:
            doc = designs[folder][name]
            if doc.get("status") != "accepted":
                metrics.setdefault(name, {})[env] = {"status": "refused", "reason": doc.get("reason")}
                print(f"evaluate: {name} ({env}): not run, the design was refused: {doc.get('reason')}", flush=True)
                continue
            x0 = rest  # as the rig: from rest on the lower stop
            res = run_closed_loop(make_controller(doc, model), plant, x0, ref, black.ts, ev.noise_std, ev.seed,
                                  np.asarray(p.u_low), np.asarray(p.u_high),
                                  delay_samples=int(doc.get("delay_samples", 0)), score_from=settle)
            metrics.setdefault(name, {})[env] = res.metrics | {"status": "accepted"}
            frames.append(pl.DataFrame({"controller": name, "env": env, "t": t, "psi_ref": res.ref[:, 0],
                                        "phi_ref": res.ref[:, 1], "psi": res.y[:, 0], "phi": res.y[:, 1],
                                        "u_m": res.u[:, 0], "u_t": res.u[:, 1]}))
            m = res.metrics
            print(f"evaluate: {name} ({env}): MSE psi {m['mse_psi']:.3e} phi {m['mse_phi']:.3e} rad^2, V_E(du) "
                  f"{m['ve_um']:.3g} / {m['ve_ut']:.3g}, {m['step_ms']:.2f} ms per step", flush=True)
    with atomic_dir(paths.closed_loop_dir) as recordings:
        frames += _on_the_rig(params, paths, p, ref, settle, designs, black, gray, metrics, recordings)
        with atomic_dir(paths.out_dir) as tmp:
            if frames:
                pl.concat(frames, how="diagonal_relaxed").write_parquet(tmp / "traces.parquet")
    write_json(paths.metrics, metrics)


def _read_design(path: Path) -> dict:
    """A design document of the design stage; unreadable: one line naming the file."""
    from pipeline.control.model import ControlError
    from pipeline.control.on_rig import read_design

    try:
        return read_design(path)
    except ControlError as exc:
        raise RigtwinError(f"evaluate: {exc}") from None


def _on_the_rig(params: Path, paths: Paths, p: Any, ref: Any, settle: int, designs: dict, black: Any, gray: Any,
                metrics: dict, tmp: Path) -> list:
    """Every accepted design in closed loop with the virtual rig, host in the loop (module
    docstring): on ``rig.truth`` and on it perturbed by ``design.evaluate.perturbed_scale``."""
    import dataclasses

    from pipeline.plants.base import dump_params, load_params
    from pipeline.plants.ce150 import CE150TruthParams
    from pipeline.rig.params import RigParams

    rig = load_section(params, RigParams)
    frames: list = []
    base = CE150TruthParams() if rig.truth is None else load_params(CE150TruthParams, rig.truth, "rig.truth")
    perturbed = dataclasses.replace(base, **{k: getattr(base, k) * f for k, f in p.evaluate.perturbed_scale.items()})
    truths: list[tuple[str, str | None]] = [("", rig.truth)]
    if p.evaluate.perturbed_scale:  # none given: no perturbed column
        truth_file = tmp / "perturbed_truth.yaml"
        truth_file.write_text(dump_params(perturbed), encoding="utf-8")
        truths.append(("_perturbed", str(truth_file)))
    for suffix, truth in truths:
        frames += _rig_runs(suffix, truth, paths, p, ref, settle, designs, black, gray, metrics, tmp)
    if p.evaluate.realtime:
        frames += _rig_runs("_realtime", rig.truth, paths, p, ref, settle, designs, black, gray, metrics, tmp,
                            speed=1.0, controllers=p.evaluate.realtime)
    if p.evaluate.deployed:
        frames += _rig_runs("", rig.truth, paths, p, ref, settle, designs, black, gray, metrics, tmp, deployed=True,
                            controllers=p.evaluate.deployed)
    return frames


def _rig_runs(suffix: str, truth: str | None, paths: Paths, p: Any, ref: Any, settle: int, designs: dict, black: Any,
              gray: Any, metrics: dict, tmp: Path, *, speed: float = 0.0,
              controllers: tuple[str, ...] = CONTROLLERS, deployed: bool = False) -> list:
    """Every accepted design of ``controllers`` on one virtual rig (the truth ``truth``; ENV names end in
    ``suffix``) at ``speed`` (0: lockstep, 1: real time); ``deployed``: run onboard from its uploaded
    image (ENV ``deployed...``), not host in the loop."""
    import numpy as np
    import polars as pl

    from pipeline.control.model import ControlError
    from pipeline.control.on_rig import run_deployed, run_on_rig
    from pipeline.rig.logger import LoggerError
    from pipeline.rig.process import sim_rig

    frames = []
    prefix = "deployed" if deployed else f"rig{suffix}"
    run = run_deployed if deployed else run_on_rig
    for env, folder, model in ((prefix, paths.controllers, black),
                               (f"{prefix}_graybox_design", paths.controllers / "graybox", gray)):
        for name in controllers:
            doc = designs[folder][name]
            if doc.get("status") != "accepted":
                metrics.setdefault(name, {})[env] = {"status": "refused", "reason": doc.get("reason")}
                continue
            out = tmp / env / f"{name}.mcap"
            out.parent.mkdir(parents=True, exist_ok=True)
            try:
                with sim_rig(p.evaluate.seed, truth, speed=speed) as port:  # each run from rest, the same noise
                    m, res = run(doc, model, port, out, ref, settle, name=f"{name}-{env}", install_signals=False,
                                 metadata={"controller": name, "designed_from": env, "seed": str(p.evaluate.seed)})
            except (ControlError, LoggerError) as exc:
                metrics.setdefault(name, {})[env] = {"status": "failed", "reason": str(exc)}
                print(f"evaluate: {name} ({env}): failed: {exc}", flush=True)
                for stale in out.parent.glob(f"{name}.mcap*"):
                    stale.unlink()
                continue
            m = m | {"timing": "real time" if speed else "lockstep", "recording": f"{paths.closed_loop_dir.as_posix()}/{env}/{name}.mcap"}
            metrics.setdefault(name, {})[env] = m | {"status": "accepted"}
            frames.append(pl.DataFrame({"controller": name, "env": env, "t": (np.arange(len(ref)) - settle) * black.ts,
                                        "psi_ref": res.ref[:, 0], "phi_ref": res.ref[:, 1], "psi": res.y[:, 0],
                                        "phi": res.y[:, 1], "u_m": res.u[:, 0], "u_t": res.u[:, 1]}))
            where = (f"float32 C on the device, replayed within {m['replay_max_abs']:.2g}" if deployed else
                     f"host, {res.late} late")
            print(f"evaluate: {name} ({env}): MSE psi {m['mse_psi']:.3e} phi {m['mse_phi']:.3e} rad^2 (measured "
                  f"angles), V_E(du) {m['ve_um']:.3g} / {m['ve_ut']:.3g}, {m['step_ms']:.3f} ms per step, {where}",
                  flush=True)
    return frames


def main(argv: list[str] | None = None) -> int:
    return stage_main("evaluate", __doc__, run, Paths, argv)


if __name__ == "__main__":
    sys.exit(main())
