"""Stage ``design``: the seed's three controllers from the trained model (seed paper 000, section 4).

``python -m pipeline.stages.design PARAMS MODEL_DIR GRAYBOX_DIR OUT_DIR METRICS_JSON``

Designs the polynomial pole-placement, LQI and MPC controllers (:func:`pipeline.control.design.
design_controllers`, params ``design``; docs/control.md) from the trained black box of
``MODEL_DIR`` (an ``nnss`` model, as the seed) and, for comparison, from the identified gray box
of ``GRAYBOX_DIR``. Writes ``OUT_DIR/{polynomial,lqi,mpc}.json`` (the black box's designs: the
tables the deploy bundle ships), ``OUT_DIR/graybox/{polynomial,lqi,mpc}.json`` and
``METRICS_JSON`` (per controller and model: ``status`` accepted | refused, ``reason``,
``max_abs_pole``, the operating points' residual). A refused design (a closed-loop pole of the
linearised loop on or outside the unit circle at some operating point) is written with its
reason, and the deploy stage never ships it. ``design.delay_samples`` must be the host loop's
sample plus the gray box's identified input delay (``graybox.json`` ``input_delay``) and plus the
trained model's (``train.input_delay``, in its config.json): another value is a one-line error
naming both.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass
from pathlib import Path

from pipeline.atomic import atomic_dir, write_json
from pipeline.config import load_section
from pipeline.errors import RigtwinError
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    model_dir: Path
    graybox_dir: Path
    out_dir: Path
    metrics: Path


def run(params: Path, paths: Paths) -> None:
    from pipeline.control.design import check_loop_delay, design_controllers
    from pipeline.control.model import GrayBoxControlModel, from_dynamical_model
    from pipeline.control.params import DesignParams
    from pipeline.identification import load_graybox, load_graybox_delay
    from pipeline.models import load_model

    p = load_section(params, DesignParams)
    if not (paths.model_dir / "config.json").is_file():
        raise RigtwinError(f"design: {paths.model_dir}: no trained model (run the train stage first)")
    trained = load_model(paths.model_dir)
    black = from_dynamical_model(trained)
    gray = GrayBoxControlModel(load_graybox(paths.graybox_dir), ts=black.ts, substeps=2)  # as the identification fits it
    check_loop_delay(p, load_graybox_delay(paths.graybox_dir), str(params))
    check_loop_delay(p, trained.input_delay, str(params), "the trained model's input delay {d} (train.input_delay)")
    designs, seconds = {}, {}
    for source, model in (("black_box", black), ("gray_box", gray)):
        t0 = time.perf_counter()
        designs[source] = design_controllers(model, p.for_source(source), source)
        seconds[source] = round(time.perf_counter() - t0, 3)
    metrics: dict = {}
    with atomic_dir(paths.out_dir) as tmp:
        (tmp / "graybox").mkdir()
        for source, folder in (("black_box", tmp), ("gray_box", tmp / "graybox")):
            for name, doc in designs[source].items():
                write_json(folder / f"{name}.json", doc)
                metrics.setdefault(name, {})[source] = {
                    "status": doc["status"], "reason": doc["reason"], "max_abs_pole": doc["max_abs_pole"],
                    "points": len(doc["points"]),
                    "max_residual": max((op["residual"] for op in doc["operating_points"]), default=None),
                    "seconds": seconds[source]}
    write_json(paths.metrics, metrics)
    for name, by in metrics.items():
        line = ", ".join(f"{s} {m['status']}" + (f" (max |z| {m['max_abs_pole']:.4f})" if m["max_abs_pole"] is not None
                                                 else "") for s, m in by.items())
        print(f"design: {name}: {line}")
        for s, m in by.items():
            if m["reason"]:
                print(f"design: {name} from the {s.replace('_', ' ')}: {m['reason']}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("design", __doc__, run, Paths, argv)


if __name__ == "__main__":
    sys.exit(main())
