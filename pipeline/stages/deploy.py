"""Stage ``deploy``: the verified controller bundle ``dist/bundle/`` and ``reports/metrics/deploy.json``.

``python -m pipeline.stages.deploy PARAMS CONTROLLERS_DIR MODEL_DIR GRAYBOX_DIR VALIDATION_JSON CONTROL_JSON BUNDLE_DIR METRICS_JSON``

The accepted designs of ``deploy.source`` (``black_box``: ``CONTROLLERS_DIR/*.json``, designed from
the trained model of ``MODEL_DIR``, as the seed; ``gray_box``: ``CONTROLLERS_DIR/graybox/``) with
their model go into ``BUNDLE_DIR`` (docs/deploy.md): manifest, tables, ``model.onnx``, the C99
sources with the generated tables, test vectors. Before the folder appears the float32 C replays
every test vector (:func:`pipeline.deploy.release.release`); a bundle whose C misses
``deploy.max_rel_error`` is not written. ``METRICS_JSON`` (CONTRACTS ``deploy.json``): bundle_sha256,
c_max_rel_error, c_step_us (ekf_lqi, ekf_mpc), flash_bytes, ram_bytes (the Cortex-M4F build, null
without ``arm-none-eabi-gcc``), qemu (the vectors on QEMU's mps2-an386: error, instructions per step) and
whether each shipped controller's rig figures
(``CONTROL_JSON``, the evaluate stage's; ``VALIDATION_JSON`` is the validate stage's, both copied into the
manifest as the figures the bundle was accepted on) meet ``deploy.thresholds``. A line per step on stdout.
"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path

from pipeline.atomic import write_json
from pipeline.config import load_section
from pipeline.errors import RigtwinError
from pipeline.stages.common import stage_main


@dataclass(frozen=True)
class Paths:
    controllers: Path
    model_dir: Path
    graybox_dir: Path
    validation: Path
    control: Path
    bundle: Path
    metrics: Path


def _metrics(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise RigtwinError(f"deploy: {path}: expected the metrics file of an earlier stage: {exc}") from None


def run(params: Path, paths: Paths) -> None:
    from pipeline.control.params import DesignParams
    from pipeline.deploy.params import DeployParams
    from pipeline.deploy.release import release

    p = load_section(params, DeployParams)
    root = Path(params).resolve().parent
    metrics = {"validation": _metrics(paths.validation), "control": _metrics(paths.control)}
    out = release(paths.bundle, p=p, design=load_section(params, DesignParams), controllers=paths.controllers,
                  model_dir=paths.model_dir, graybox_dir=paths.graybox_dir, metrics=metrics, lock=root / "dvc.lock",
                  root=root, progress=lambda s: print(s, flush=True))
    write_json(paths.metrics, out)
    steps = ", ".join(f"{k} {v:.1f} us" for k, v in out["c_step_us"].items() if v is not None)
    mem = (f"{out['flash_bytes']} B flash, {out['ram_bytes']} B RAM on a Cortex-M4F" if out["flash_bytes"] is not None
           else out["memory"]["reason"])
    q = out["qemu"]
    emu = (q["reason"] if "reason" in q else "; ".join(
        f"{k} on QEMU's Cortex-M4F within {r['max_rel_error']:.2g}, {r['instructions_per_step']:.0f} instructions per "
        f"step ({r['ms_at_168mhz']:.2f} ms at 168 MHz)" for k, r in q.items()))
    print(f"deploy: {', '.join(out['controllers'])} from the {p.source.replace('_', ' ')} -> {paths.bundle}: float32 C "
          f"within {out['c_max_rel_error']:.2g} of Python on the test vectors; {steps} per step here; {mem}; {emu}; "
          f"rig thresholds met: {out['meets_thresholds']}")


def main(argv: list[str] | None = None) -> int:
    return stage_main("deploy", __doc__, run, Paths, argv)


if __name__ == "__main__":
    sys.exit(main())
