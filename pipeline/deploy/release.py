"""From the pipeline's artefacts to a verified bundle and ``deploy.json`` (the deploy stage's library function).

Contract: :func:`release` loads the designs of ``params.deploy.source`` (``black_box``: the
``design`` stage's ``models/controllers/*.json`` from the trained nnss model, as the seed; ``gray_box``:
``models/controllers/graybox/``), ships the accepted ones (a refused design is listed with its reason,
never shipped; none accepted is a :class:`~pipeline.deploy.bundle.BundleError`), makes the test
vectors (each controller in closed loop with the model it was designed on as the plant — the identified gray
box at 2 RK4 steps per sample: the bundle's own model step, so a target can run the same loop — over ``deploy.steps`` samples of a reference of seed ``deploy.seed``;
``deploy.model_points`` seeded one-step points of the model), writes the bundle
(:func:`~pipeline.deploy.bundle.build_bundle`) into ``out`` atomically — of the accepted designs those
whose float32 C, measured first through their controller images (:class:`~pipeline.control.image.CImage`:
the bundle's float32 C, bit for bit), is within ``deploy.max_rel_error`` — and, before the folder appears,
verifies it: the manifest's hashes, the float32 C against every vector (largest relative error at most
``deploy.max_rel_error``, else a BundleError and no bundle) and ``model.onnx`` under onnxruntime
against torch. Returns ``deploy.json`` (CONTRACTS): ``bundle_sha256`` (of ``manifest.json``),
``c_max_rel_error`` (and ``c_errors`` per vector; a design not shipped has its image's), ``onnx_max_rel_error``, ``c_step_us`` (``ekf_lqi``,
``ekf_mpc``, ``polynomial``: the float32 C's mean step on this machine over the vectors, the best of 7 runs; None for a
controller not shipped), ``flash_bytes``, ``ram_bytes`` (the Cortex-M4F build; None without the
cross-compiler), ``qemu`` (each shipped controller's vectors on QEMU's mps2-an386 Cortex-M4F: error,
instructions per step and the milliseconds they take at 168 MHz; held to ``deploy.max_rel_error`` too;
``reason`` where QEMU or the cross-compiler is missing), ``controllers`` and per controller
``meets_thresholds`` (its ``rig`` figures against ``deploy.thresholds``).
"""

from __future__ import annotations

import ctypes
import hashlib
import shutil
import time
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.atomic import atomic_dir
from pipeline.control.image import CImage, build_image
from pipeline.deploy.bundle import (MANIFEST, BundleError, build_bundle, c_error, closed_loop_replay, closed_loop_vectors,
                                    meets_thresholds, onnx_error, rel_error, thresholds_env)
from pipeline.deploy.codegen import CONTROLLERS
from pipeline.deploy.target import qemu_run

__all__ = ["release", "model_points", "lock_hashes", "STEP_KEYS"]

#: runs of the vectors each c_step_us is the best of (as benchmarks/deploy.py's --repeat)
TIMING_RUNS = 7
#: deploy.json's c_step_us key of each controller
STEP_KEYS = {"lqi": "ekf_lqi", "mpc": "ekf_mpc", "polynomial": "polynomial"}


def model_points(model: Any, n: int, seed: int, ops: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """``{"x", "u", "xn"}``: ``n`` seeded points around the design's operating points (each state within
    +-50 % of its range over the points plus 0.2, each input within its bounds) and one step of ``model``."""
    rng = np.random.default_rng(seed)
    X0 = np.array([op["x0"] for op in ops], float)
    U0 = np.array([op["u0"] for op in ops], float)
    lo, hi = X0.min(0), X0.max(0)
    half = 0.5 * (hi - lo) + 0.2
    x = rng.uniform(lo - half, hi + half, (n, X0.shape[1]))
    u = np.clip(U0.mean(0) + rng.uniform(-0.3, 0.3, (n, U0.shape[1])), -1.0, 1.0)
    return {"x": x, "u": u, "xn": np.array([model.f(a, b) for a, b in zip(x, u)])}


def lock_hashes(lock: Path, paths: list[str]) -> dict[str, Any]:
    """The DVC lock's hash of each of ``paths`` (as another stage's output), None where it has none."""
    import yaml

    try:
        data = yaml.safe_load(lock.read_text(encoding="utf-8")) or {}
    except (OSError, yaml.YAMLError):
        data = {}
    found: dict[str, Any] = {p: None for p in paths}
    for stage in (data.get("stages") or {}).values():
        for out in stage.get("outs") or []:
            if out.get("path") in found:
                found[out["path"]] = {k: out[k] for k in ("md5", "size", "nfiles") if k in out}
    return found


def _step_us(bundle: Path, name: str, vectors: dict[str, np.ndarray]) -> float:
    """One float32 C step's mean time over the vectors: ``rt_bundle_<name>_run`` in one call (no ctypes call
    per step), the best of :data:`TIMING_RUNS` runs (a shared machine's scheduling only ever adds time)."""
    from pipeline.cbuild import shared_library
    from pipeline.deploy.bundle import C_FLAGS

    lib = ctypes.CDLL(str(shared_library("rt_bundle", sorted((bundle / "c").glob("*.c")), C_FLAGS, error=BundleError,
                                         werror=True)))
    fp = ctypes.POINTER(ctypes.c_float)
    run = getattr(lib, f"rt_bundle_{name}_run")
    run.restype, run.argtypes = ctypes.c_int, [ctypes.c_int, fp, fp, fp]
    Y = np.ascontiguousarray(vectors["y"], np.float32)
    R = np.ascontiguousarray(vectors["ref"], np.float32)
    U = np.zeros((len(Y), vectors["u"].shape[1]), np.float32)
    best = np.inf
    for _ in range(TIMING_RUNS):
        t0 = time.perf_counter()
        run(len(Y), Y.ctypes.data_as(fp), R.ctypes.data_as(fp), U.ctypes.data_as(fp))
        best = min(best, time.perf_counter() - t0)
    return float(best / len(Y) * 1e6)


def release(out: Path, *, p: Any, design: Any, controllers: Path, model_dir: Path, graybox_dir: Path,
            metrics: dict[str, Any], lock: Path, root: Path, progress: Any = print) -> dict[str, Any]:
    """Write the verified bundle to ``out`` and return ``deploy.json`` (module docstring)."""
    from pipeline.control.model import GrayBoxControlModel, from_dynamical_model
    from pipeline.control.on_rig import evaluation_reference, read_design
    from pipeline.identification import load_graybox
    from pipeline.models import load_model
    from pipeline.plants.ce150 import STATE_UNITS

    torch_model = load_model(model_dir)
    gray_params = load_graybox(graybox_dir)
    ts = float(torch_model.ts)
    if p.source == "black_box":
        model, folder = from_dynamical_model(torch_model), controllers
    else:
        model = GrayBoxControlModel(gray_params, ts=ts, substeps=2)
        folder = controllers / "graybox"
    env = thresholds_env(p.source)
    designs, refused = {}, {}
    for name in CONTROLLERS:
        doc = read_design(folder / f"{name}.json")
        if doc.get("status") == "accepted":
            designs[name] = doc
        else:
            refused[name] = str(doc.get("reason"))
    if not designs:
        raise BundleError(f"deploy: {folder}: no accepted design to ship (refused: "
                          + "; ".join(f"{k}: {v}" for k, v in refused.items()) + ")")
    ev = design.evaluate
    ref = evaluation_reference(p.steps, 0, ts, p.seed, ev.psi_range, ev.phi_range)
    vectors = {}
    for name, doc in designs.items():
        progress(f"deploy: {name}: {p.steps} closed-loop samples of test vectors")
        vectors[name] = closed_loop_vectors(doc, model, ref, noise_std=ev.noise_std, seed=p.seed,
                                            u_low=design.u_low, u_high=design.u_high)
    first = next(iter(designs.values()))
    points = model_points(model, p.model_points, p.seed, first["operating_points"])
    control = metrics.get("control", {})
    gray_env = p.source == "gray_box"  # control.json's columns of the gray box's designs end in _graybox_design
    accepted_on = {"validation": metrics.get("validation"),
                   "control": {name: {e: m for e, m in (control.get(name) or {}).items()
                                      if e.endswith("_graybox_design") == gray_env} for name in designs}}
    names = {"ts": ts, "state_names": list(model.state_names), "input_names": list(model.input_names),
             "output_names": list(model.output_names),
             "units": {**{s: STATE_UNITS.get(s) for s in model.state_names}, **{u: "MU" for u in model.input_names}}}
    rel = [str(x) for x in (model_dir, graybox_dir, controllers)]
    lock_info = lock_hashes(lock, rel)

    def build(folder: Path, ship: list[str], why: dict[str, str]) -> dict[str, Any]:
        return build_bundle(folder, model=model, designs={k: designs[k] for k in ship}, refused={**refused, **why},
                            source=p.source, torch_model=torch_model, vectors={k: vectors[k] for k in ship},
                            model_points=points, metrics=accepted_on, lock=lock_info, names=names, plant="ce150",
                            root=root)

    progress("deploy: the float32 C against the test vectors")
    loader = CImage(werror=True)  # each design's image: the bundle's float32 C, bit for bit (tests/test_deploy.py)
    measured = {}
    for name, doc in designs.items():
        loader.load(build_image(doc, model, plant="ce150"), ts_us=int(round(ts * 1e6)))
        measured[name] = rel_error(closed_loop_replay(loader.step, model.f, vectors[name]), vectors[name]["u"])
    why = {k: (f"float32 C within {e:.3g} of Python on the test vectors (of each input's range): expected at most "
               f"deploy.max_rel_error = {p.max_rel_error:g}") for k, e in measured.items() if e > p.max_rel_error}
    ship = [k for k in designs if k not in why]
    if not ship:
        raise BundleError("deploy: no design's float32 C reproduces Python: " + "; ".join(f"{k}: {v}"
                                                                                           for k, v in why.items()))
    for k, v in why.items():
        progress(f"deploy: {k}: not shipped: {v}")
    with atomic_dir(out) as tmp:
        manifest, errors, onnx, qemu = _build_checked(tmp, build, ship, why, torch_model, p, progress)
        steps = {key: (_step_us(tmp, name, vectors[name]) if name in manifest["controllers"] else None)
                 for name, key in STEP_KEYS.items()}
        sha = hashlib.sha256((tmp / MANIFEST).read_bytes()).hexdigest()
    ship = list(manifest["controllers"])
    worst = max(errors.values())
    meets = {name: meets_thresholds(manifest, name, p.thresholds)[0] for name in ship}
    mem = manifest["memory"]
    c_errors = {**{k: e for k, e in measured.items() if k in why}, **{f"image_{k}": e for k, e in measured.items()},
                **errors}  # the refused designs' through their images
    return {"bundle_sha256": sha, "c_max_rel_error": worst, "c_errors": c_errors, "onnx_max_rel_error": onnx,
            "c_step_us": steps, "flash_bytes": mem["flash_bytes"], "ram_bytes": mem["ram_bytes"], "qemu": qemu,
            "memory": mem, "images": manifest["images"], "source": p.source, "controllers": sorted(ship), "refused": {**refused, **why},
            "meets_thresholds": meets, "thresholds_env": env, "test_vector_steps": p.steps,
            "files": len(manifest["files"]) + 1}


def _build_checked(tmp: Path, build: Any, ship: list[str], why: dict[str, str], torch_model: Any, p: Any,
                   progress: Any) -> tuple[dict[str, Any], dict[str, float], float, dict[str, Any]]:
    """Build the bundle of ``ship`` into ``tmp`` and check it (host C, ONNX, QEMU). A controller whose
    closed loop with the bundle's own float32 model step as the plant, on this machine or on the emulated
    Cortex-M4F (whose float32 libm is newlib's, not the host's), misses ``deploy.max_rel_error`` is dropped
    like one the host measured (its reason added to ``why``) and the bundle
    built again without it; none left is a :class:`BundleError`."""
    while True:
        manifest = build(tmp, ship, why)
        errors = c_error(tmp)
        if errors["model"] > p.max_rel_error:
            raise BundleError(f"deploy: the float32 C model differs from Python by {errors['model']:.3g} of its range "
                              f"on the test vectors: expected at most deploy.max_rel_error = {p.max_rel_error:g}; no "
                              "bundle written")
        # the bundle's compiled C with its own float32 model step as the plant (measured before with Python's)
        late = {name: (f"float32 C with its own model step as the plant within {errors[name]:.3g} of Python on the "
                       f"test vectors (of each input's range): expected at most deploy.max_rel_error = "
                       f"{p.max_rel_error:g}") for name in ship if errors[name] > p.max_rel_error}
        onnx = onnx_error(tmp, torch_model)
        if onnx > 1e-5:
            raise BundleError(f"deploy: model.onnx under onnxruntime differs from torch by {onnx:.3g}: expected at "
                              "most 1e-05; no bundle written")
        qemu: dict[str, Any] = {}
        if not late:
            progress("deploy: the test vectors on QEMU's mps2-an386 (Cortex-M4F)")
            qemu = qemu_run(tmp)
        late |= {name: (f"float32 C on the emulated Cortex-M4F within {q['max_rel_error']:.3g} of Python on the test "
                       f"vectors (of each input's range): expected at most deploy.max_rel_error = {p.max_rel_error:g}")
                for name, q in qemu.items() if isinstance(q, dict) and q["max_rel_error"] > p.max_rel_error}
        if not late:
            return manifest, errors, onnx, qemu
        why.update(late)
        ship = [k for k in ship if k not in late]
        for k, v in late.items():
            progress(f"deploy: {k}: not shipped: {v}")
        if not ship:
            raise BundleError("deploy: no design's float32 C reproduces Python in the bundle's closed loop: "
                              + "; ".join(f"{k}: {v}" for k, v in late.items()) + "; no bundle written")
        for child in tmp.iterdir():  # built again without them
            shutil.rmtree(child) if child.is_dir() else child.unlink()
