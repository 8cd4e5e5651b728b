"""One control step of the C controllers (pipeline/control/csrc) against the Python ones, same run.

    python benchmarks/deploy.py [--steps 1000] [--quick] [--repeat 7]

For each accepted LQI and MPC design of ``models/controllers`` (from the trained black box) and
``models/controllers/graybox`` (from the identified gray box): a closed loop of ``--steps``
samples (the evaluate stage's seeded reference after 5 s of settling, the design's own model as
the plant as in the deploy bundle's test vectors, encoder noise, the design's loop delay) with the Python controller
(:func:`pipeline.control.closed_loop.make_controller`, its MPC's DDP in C as the stage runs it)
records the measurements; the C controller (:mod:`pipeline.control.ccontrol`: EKF + LQI, EKF + MPC)
then replays them in one C call per run (``run``: no ctypes call per sample), so its time per step
is the C code's alone (the fastest of ``--repeat`` replays); so does the design's controller image in the device's float32 build
(:class:`pipeline.control.image.CImage`: ``rt_image.c``, ``-DRT_FLOAT``, what ``rigtwin deploy``
uploads and the virtual rig runs onboard). Prints the CPU, per design the Python, C (double) and
float32-image microseconds per step, the Python/C ratio and the largest input difference of the C
controller (double) closing the same loop with the same noise (``closed_loop_replay``, as the deploy
check: the open-loop replay of an EKF-based controller grows any rounding; a loop that does not
track can still separate at rounding level, the trained black box's MPC did), and as the last
line the CONTRACTS JSON ``{"bench": "deploy", "ekf_lqi_us", "ekf_mpc_us", "float32": {...}, ...}``
(the gray-box designs' C step, double precision, and the float32 image's, this machine; the target
for EKF + MPC is <= 50 us).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.machine import cpu_model  # noqa: E402


def _trace(doc, model, steps: int, seed: int = 0):
    """The Python controller in closed loop with its design's model as the plant (the deploy bundle's
    test vectors): measured outputs, references, inputs and the Python controller's microseconds per step."""
    from pipeline.control.on_rig import evaluation_reference
    from pipeline.deploy.bundle import closed_loop_vectors

    ref = evaluation_reference(steps - 100, 100, model.ts, seed, (-0.4, 0.4), (-1.0, 1.0))
    t0 = time.perf_counter()
    v = closed_loop_vectors(doc, model, ref, noise_std=(0.000886, 0.000886), seed=seed, u_low=(-1.0, -1.0),
                            u_high=(1.0, 1.0))
    return v, (time.perf_counter() - t0) / len(ref) * 1e6


def _best(make, Y, ref, repeat: int):
    """The fastest of ``repeat`` replays of ``Y``, ``ref`` by a controller fresh from ``make()`` (its
    construction not timed), in microseconds per step (a shared VM's scheduling only ever adds time)."""
    best = float("inf")
    for _ in range(repeat):
        ctrl = make()
        t0 = time.perf_counter()
        ctrl.run(Y, ref)
        best = min(best, (time.perf_counter() - t0) / len(Y) * 1e6)
    return best


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--quick", action="store_true", help="300 steps")
    ap.add_argument("--repeat", type=int, default=7, help="replays of each C run; the fastest is reported")
    args = ap.parse_args()
    from pipeline.control.ccontrol import CLQIController, CMPCController
    from pipeline.control.image import CImage, build_image
    from pipeline.control.on_rig import design_model, read_design
    from pipeline.deploy.bundle import closed_loop_replay

    steps = 300 if args.quick else args.steps
    rows, out, f32 = [], {}, {}
    image = CImage()
    for folder, mdir, tag in ((ROOT / "models" / "controllers" / "graybox", ROOT / "models" / "graybox", "gray box"),
                              (ROOT / "models" / "controllers", ROOT / "models" / "nnss", "black box")):
        for name, cls in (("lqi", CLQIController), ("mpc", CMPCController)):
            doc = read_design(folder / f"{name}.json")
            if doc.get("status") != "accepted":
                rows.append((f"EKF + {name.upper()} ({tag})", None, None, None, None))
                continue
            model = design_model(doc, mdir)
            v, py_us = _trace(doc, model, steps)
            Y, ref = v["y"], v["ref"]
            c_us = _best(functools.partial(cls, doc, model), Y, ref, args.repeat)
            # the C controller closing the same loop (not the open-loop replay, which grows any rounding)
            err = float(np.abs(closed_loop_replay(cls(doc, model).step, model.f, v) - v["u"]).max())
            image.load(build_image(doc, model))
            f_us = _best(lambda: image, Y, ref, args.repeat)  # CImage.run starts from reset
            rows.append((f"EKF + {name.upper()} ({tag})", py_us, c_us, f_us, err))
            if tag == "gray box":
                out[f"ekf_{name}_us"] = c_us
                f32[f"ekf_{name}_us"] = f_us
            out[f"{tag.replace(' ', '_')}_{name}"] = {"python_us": py_us, "c_us": c_us, "float32_image_us": f_us,
                                                      "max_abs_input_diff": err}
    print(f"one control step, {steps} closed-loop samples replayed; CPU: {cpu_model()}")
    print(f"{'controller':<28} {'Python us':>10} {'C us':>9} {'f32 us':>9} {'ratio':>7} {'max |du|':>10}")
    for label, py_us, c_us, f_us, err in rows:
        if py_us is None:
            print(f"{label:<28} refused design")
            continue
        print(f"{label:<28} {py_us:>10.1f} {c_us:>9.1f} {f_us:>9.1f} {py_us / c_us:>6.1f}x {err:>10.2e}")
    print(json.dumps({"bench": "deploy", "ekf_lqi_us": out.get("ekf_lqi_us"), "ekf_mpc_us": out.get("ekf_mpc_us"),
                      "precision": "double", "float32": f32, "steps": steps, "cpu": cpu_model(),
                      **{k: v for k, v in out.items() if isinstance(v, dict)}}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
