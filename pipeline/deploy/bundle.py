"""The controller bundle (``dist/bundle/``): built from the pipeline's artefacts, verified before any use.

Contract
--------
:func:`build_bundle` writes into an empty folder (the deploy stage's :func:`pipeline.atomic.atomic_dir`:
a failed build or verification leaves no bundle, never a half one):

* ``manifest.json`` (format :data:`FORMAT`): the software version and git revision, the plant, ``ts``,
  the state / input / output names and units, the source model (``black_box`` | ``gray_box``), the
  controllers shipped and those refused (with the design's reason), the metrics each was accepted on
  (``validation``, ``control``: the design's rows of ``control.json``), the DVC lock hashes of the
  inputs, the C code's memory (:func:`pipeline.deploy.target.memory`) and the sha256 and size of every
  other file;
* ``tables/<controller>.json``: the accepted design documents (every gain, coefficient, operating
  point, weight and covariance);
* ``model.onnx``: the trained twin (the nnss model), its one-step map ``(x, u) -> x_next`` (float32,
  batch 1, the weights inside the file; whichever model the designs came from);
* ``c/``: ``rt_control.h`` and the kernels (``pipeline/control/csrc``) with the generated
  ``rt_bundle.h`` / ``rt_bundle.c`` (:mod:`pipeline.deploy.codegen`) and the controller-image loader
  ``rt_image.h`` / ``rt_image.c``;
* ``images/<controller>.rtci``: each shipped controller as the image ``rigtwin deploy`` uploads
  (:mod:`pipeline.control.image`; the manifest's ``images`` gives its digest and size);
* ``test_vectors.npz``: ``model_x``, ``model_u``, ``model_xn`` (one step of the model at seeded
  points) and per controller ``<c>_y``, ``<c>_ref``, ``<c>_u``, ``<c>_x0``, ``<c>_noise``,
  ``<c>_loop``, ``<c>_bounds``: a closed-loop run of the Python controller with the bundle's model as
  the plant (:func:`closed_loop_vectors`: measured outputs, references, inputs, start state, noise).

:func:`verify_bundle` reads a bundle without executing anything from it (JSON and hashes only): a
missing or unlisted file, a changed byte, a path that leaves the folder, an unknown format, another
plant or sample period is a :class:`BundleError` naming the file. :func:`c_error` compiles the
bundle's C in float32 (``gcc -std=c99 -Wall -Wextra -Werror -O2 -DRT_FLOAT``), runs the test
vectors' closed loop again with the C controller and the C model step (ctypes;
:func:`closed_loop_replay`) and returns the largest error of each input, relative to that signal's
largest magnitude (per channel), and the same for each image loaded by the device's loader
(``image_<c>``); the model's error is that of one step at the model points; :func:`onnx_error` the same for ``model.onnx`` under onnxruntime.
"""

from __future__ import annotations

import copy
import hashlib
import shutil
import subprocess
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from pipeline.atomic import read_json, write_json
from pipeline.errors import RigtwinError

__all__ = ["BundleError", "build_bundle", "verify_bundle", "c_error", "onnx_error", "meets_thresholds",
           "thresholds_env", "rel_error", "closed_loop_replay", "FORMAT", "MANIFEST",
           "closed_loop_vectors"]

FORMAT = "rigtwin-bundle/1"
MANIFEST = "manifest.json"
CSRC = Path(__file__).resolve().parents[1] / "control" / "csrc"
C_FLAGS = ("-std=c99", "-O2", "-DRT_FLOAT")   # + -Wall -Wextra -Werror (pipeline.cbuild, werror=True)


class BundleError(RigtwinError, ValueError):
    """A bundle that cannot be built, or one that fails verification (names the file)."""


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def git_revision(root: Path) -> dict[str, Any]:
    """``{"commit", "dirty"}`` of the repository at ``root`` (None where it is not one or git is absent)."""
    try:
        commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=30,
                                check=True).stdout.strip()
        dirty = bool(subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                                    capture_output=True, text=True, timeout=30, check=True).stdout.strip())
        return {"commit": commit, "dirty": dirty}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def closed_loop_vectors(doc: dict[str, Any], model: Any, ref: np.ndarray, *, noise_std: Any, seed: int,
                        u_low: Any, u_high: Any, x0: Any = None) -> dict[str, np.ndarray]:
    """The test vectors of one design: the Python controller of ``doc`` (on ``model``) in closed loop
    with ``model`` itself as the plant over ``ref`` (:func:`pipeline.control.closed_loop.run_closed_loop`,
    the loop's delay ``doc["delay_samples"]``), so that a target can run the same loop with the bundle's
    own model step (:func:`closed_loop_replay`). Keys: ``y`` the measurements the controller got,
    ``ref``, ``u`` its inputs, ``x0`` the plant's start state (default: the middle operating point at the
    reference's first elevation), ``noise`` the measurement noise added to the true outputs, ``loop``
    ``[delay, output index 0, output index 1]`` and ``bounds`` ``[u_low, u_high]``. Measurements and
    references are float32 values (the device's input type: it gets its angles from encoder counts in
    float32), so the Python controller and the C see the same inputs."""
    from pipeline.control.closed_loop import make_controller, run_closed_loop

    law = make_controller(doc, model)
    seen: list[np.ndarray] = []
    ref = np.asarray(ref, np.float32).astype(float)

    def recording(y: np.ndarray, r: np.ndarray) -> np.ndarray:
        y32 = np.asarray(y, np.float32).astype(float)
        seen.append(y32)
        return law(y32, r)

    if x0 is None:
        x0 = np.asarray(doc["operating_points"][len(doc["operating_points"]) // 2]["x0"], float)
        x0[list(doc["output_index"])[0]] = ref[0, 0]
    idx, delay = tuple(doc["output_index"]), int(doc.get("delay_samples", 0))
    noise = np.random.default_rng(seed).normal(0.0, 1.0, (len(ref), 2)) * np.asarray(noise_std, float)
    res = run_closed_loop(recording, model, x0, ref, float(doc["ts"]), tuple(noise_std), seed, np.asarray(u_low),
                          np.asarray(u_high), idx, delay_samples=delay, noise=noise)
    return {"y": np.array(seen), "ref": np.asarray(ref, float), "u": res.u, "x0": np.asarray(x0, float),
            "noise": noise, "loop": np.array([delay, *idx], float), "bounds": np.array([u_low, u_high], float)}


def closed_loop_replay(step: Any, model_step: Any, v: dict[str, np.ndarray], real: Any = np.float64) -> np.ndarray:
    """The loop of :func:`closed_loop_vectors` again with another controller ``step(y, ref) -> u`` and plant
    ``model_step(x, u) -> x_next`` (the C's, in ``real`` arithmetic): the controller's inputs (steps, nu).
    A design's C is checked this way, in closed loop, not by feeding it the recorded measurements: an LQG
    controller may be unstable on its own (its estimator driven by its own inputs), and the open-loop
    replay of such a controller grows any rounding without bound even when the loop is stable. (Not
    :func:`~pipeline.control.closed_loop.run_closed_loop` itself: that loop forms the measurements in
    float64; the device adds the noise in its own arithmetic, ``real``, and so does this one — the
    polynomial controller's high gains turn that last-bit difference into 1e-4 of its input.)"""
    delay, idx = int(v["loop"][0]), [int(v["loop"][1]), int(v["loop"][2])]
    lo, hi = np.asarray(v["bounds"][0], real), np.asarray(v["bounds"][1], real)
    x = np.asarray(v["x0"], real)
    noise, ref = np.asarray(v["noise"], real), np.asarray(v["ref"], real)
    line = [np.zeros(len(lo), real) for _ in range(delay)]
    out = np.empty((len(ref), len(lo)))
    for k in range(len(ref)):
        y = np.asarray(x[idx] + noise[k], np.float32).astype(real)
        u = np.clip(np.asarray(step(y, ref[k]), real), lo, hi)
        out[k] = u
        line.append(u)
        x = np.asarray(model_step(x, line.pop(0)), real)
    return out


def _export_onnx(torch_model: Any, path: Path) -> None:
    import warnings

    import torch

    class OneStep(torch.nn.Module):
        def __init__(self, m: Any) -> None:
            super().__init__()
            self.m = m

        def forward(self, x: Any, u: Any) -> Any:
            return self.m.step(x, u)

    m = OneStep(copy.deepcopy(torch_model)).eval().float()
    x = torch.zeros(1, torch_model.nx)
    u = torch.zeros(1, torch_model.nu)
    with warnings.catch_warnings():  # the TorchScript exporter's deprecation notice
        warnings.simplefilter("ignore")
        torch.onnx.export(m, (x, u), str(path), input_names=["x", "u"], output_names=["x_next"], opset_version=17,
                          dynamo=False)


def build_bundle(out: Path, *, model: Any, designs: dict[str, dict[str, Any]], refused: dict[str, str], source: str,
                 torch_model: Any | None, vectors: dict[str, dict[str, np.ndarray]], model_points: dict[str, np.ndarray],
                 metrics: dict[str, Any], lock: dict[str, Any], names: dict[str, Any], plant: str,
                 root: Path) -> dict[str, Any]:
    """Write the bundle into the empty folder ``out`` (module docstring; the caller makes it atomic:
    :func:`pipeline.atomic.atomic_dir`); returns its manifest."""
    from pipeline import __version__
    from pipeline.deploy.codegen import generate
    from pipeline.deploy.target import memory

    if not designs:
        raise BundleError(f"deploy: no accepted design to ship from the {source.replace('_', ' ')} "
                          f"(refused: {'; '.join(f'{k}: {v}' for k, v in refused.items())})")
    tmp = Path(out)
    (tmp / "tables").mkdir()
    for name, doc in designs.items():
        write_json(tmp / "tables" / f"{name}.json", doc)
    c = tmp / "c"
    c.mkdir()
    for f in sorted(CSRC.iterdir()):
        if f.suffix in (".c", ".h"):
            shutil.copyfile(f, c / f.name)
    for fname, text in generate(model, designs, source).items():
        (c / fname).write_text(text, encoding="utf-8")
    from pipeline.control.image import build_image, image_info

    (tmp / "images").mkdir()
    images = {}
    for name, doc in designs.items():
        blob = build_image(doc, model, plant=plant)
        (tmp / "images" / f"{name}.rtci").write_bytes(blob)
        info = image_info(blob)
        images[name] = {"file": f"images/{name}.rtci", "digest": info["digest"], "bytes": len(blob)}
    arrays = {f"model_{k}": v for k, v in model_points.items()}
    for name, v in vectors.items():
        arrays |= {f"{name}_{k}": np.asarray(a, float) for k, a in v.items()}
    np.savez(tmp / "test_vectors.npz", **arrays)
    if torch_model is not None:
        _export_onnx(torch_model, tmp / "model.onnx")
    files = {p.relative_to(tmp).as_posix(): {"sha256": _sha256(p), "bytes": p.stat().st_size}
             for p in sorted(tmp.rglob("*")) if p.is_file()}
    manifest = {"format": FORMAT, "software": {"rigtwin": __version__, **git_revision(root)}, "plant": plant,
                **names, "source": source, "controllers": sorted(designs), "refused": refused,
                "accepted_on": metrics, "inputs": lock, "memory": memory(c), "images": images, "files": files}
    write_json(tmp / MANIFEST, manifest)
    return manifest


def thresholds_env(source: str) -> str:
    """The ``control.json`` column a bundle's designs are judged on: their run on the virtual rig."""
    return "rig_graybox_design" if source == "gray_box" else "rig"


def meets_thresholds(manifest: dict[str, Any], controller: str, thresholds: Any) -> tuple[bool, str]:
    """Whether ``controller``'s accepted rig figures in ``manifest`` meet ``thresholds`` (``mse_psi``,
    ``mse_phi`` upper bounds), and the figures in words."""
    env = thresholds_env(str(manifest.get("source")))
    m = ((manifest.get("accepted_on") or {}).get("control") or {}).get(controller, {}).get(env) or {}
    if m.get("mse_psi") is None or m.get("mse_phi") is None:
        return False, f"no {env} figures in the manifest"
    ok = m["mse_psi"] <= thresholds.mse_psi and m["mse_phi"] <= thresholds.mse_phi
    return ok, (f"{env}: MSE psi {m['mse_psi']:.3g} (threshold {thresholds.mse_psi:g}), MSE phi {m['mse_phi']:.3g} "
                f"(threshold {thresholds.mse_phi:g}) rad^2")


def _safe(rel: str, where: str) -> None:
    p = PurePosixPath(rel)
    if not rel or p.is_absolute() or ".." in p.parts or "\\" in rel or ":" in rel:
        raise BundleError(f"{where}: file {rel!r}: expected a relative path inside the bundle")


def verify_bundle(path: Path, *, plant: str | None = None, ts: float | None = None) -> dict[str, Any]:
    """The manifest of the bundle at ``path`` after every check (module docstring)."""
    path = Path(path)
    mf = path / MANIFEST
    if not mf.is_file():
        raise BundleError(f"{mf}: no such file: expected a bundle folder with {MANIFEST} (make repro writes dist/bundle)")
    manifest = read_json(mf, error=BundleError, what="not a JSON manifest", fmt=FORMAT)
    files = manifest.get("files")
    if not isinstance(files, dict) or not files:
        raise BundleError(f"{mf}: files: expected the table of the bundle's files, got {files!r}")
    for rel, entry in files.items():
        _safe(str(rel), str(mf))
        f = path / rel
        if not f.is_file():
            raise BundleError(f"{f}: missing: the manifest lists it")
        want = entry.get("sha256") if isinstance(entry, dict) else None
        got = _sha256(f)
        if got != want:
            raise BundleError(f"{f}: sha256: expected {want} (the manifest's), got {got}: the file was changed")
    extra = sorted(p.relative_to(path).as_posix() for p in path.rglob("*")
                   if p.is_file() and p.name != MANIFEST and p.relative_to(path).as_posix() not in files)
    if extra:
        raise BundleError(f"{path / extra[0]}: not in the manifest: expected only the files it lists")
    if plant is not None and manifest.get("plant") != plant:
        raise BundleError(f"{mf}: plant: expected {plant!r}, got {manifest.get('plant')!r}")
    if ts is not None and not (isinstance(manifest.get("ts"), (int, float)) and abs(manifest["ts"] - ts) <= 1e-12):
        raise BundleError(f"{mf}: ts: expected {ts!r} s, got {manifest.get('ts')!r}")
    return manifest


def rel_error(got: np.ndarray, want: np.ndarray) -> float:
    """Largest |got - want| of each channel (last axis) over that channel's largest |want|."""
    want = np.asarray(want, float).reshape(len(want), -1)
    got = np.asarray(got, float).reshape(want.shape)
    scale = np.maximum(np.max(np.abs(want), axis=0), 1e-12)
    return float(np.max(np.abs(got - want) / scale))


def c_error(path: Path, *, double: bool = False) -> dict[str, float]:
    """``{"model": e, CONTROLLER: e, ...}``: the float32 C against the test vectors (module docstring);
    ``double``: the same sources built with ``rt_real`` = double (the generated tables' own check)."""
    import ctypes

    from pipeline.cbuild import shared_library

    path = Path(path)
    manifest = verify_bundle(path)
    sources = sorted((path / "c").glob("*.c"))
    flags = tuple(f for f in C_FLAGS if f != "-DRT_FLOAT") if double else C_FLAGS
    lib = ctypes.CDLL(str(shared_library("rt_bundle", sources, flags, error=BundleError, werror=True)))
    fp = ctypes.POINTER(ctypes.c_double if double else ctypes.c_float)
    real = np.float64 if double else np.float32
    f32 = lambda a: np.ascontiguousarray(np.asarray(a, dtype=real))  # noqa: E731
    ptr = lambda a: a.ctypes.data_as(fp)  # noqa: E731
    v = np.load(path / "test_vectors.npz", allow_pickle=False)
    X, U = f32(v["model_x"]), f32(v["model_u"])
    XN = np.zeros_like(X)
    lib.rt_bundle_model_step.restype = None
    lib.rt_bundle_model_step.argtypes = [fp, fp, fp]
    for k in range(len(X)):
        lib.rt_bundle_model_step(ptr(X[k]), ptr(U[k]), XN[k].ctypes.data_as(fp))
    out = {"model": rel_error(XN, v["model_xn"])}
    def model_step(x: np.ndarray, u: np.ndarray) -> np.ndarray:
        x, u, xn = f32(x), f32(u), np.zeros(len(x), dtype=real)
        lib.rt_bundle_model_step(ptr(x), ptr(u), xn.ctypes.data_as(fp))
        return xn

    def vectors(name: str) -> dict[str, np.ndarray]:
        return {k: v[f"{name}_{k}"] for k in ("y", "ref", "u", "x0", "noise", "loop", "bounds")}

    for name in manifest["controllers"]:
        fn = getattr(lib, f"rt_bundle_{name}_step")
        fn.restype = ctypes.c_int
        fn.argtypes = [fp, fp, fp]
        getattr(lib, f"rt_bundle_{name}_reset")()
        vec = vectors(name)

        def step(y: np.ndarray, r: np.ndarray, fn: Any = fn, name: str = name, nu: int = vec["u"].shape[1]) -> np.ndarray:
            y, r, u = f32(y), f32(r), np.zeros(nu, dtype=real)
            st = fn(ptr(y), ptr(r), u.ctypes.data_as(fp))
            if st != 0:
                raise BundleError(f"{path / 'c'}: rt_bundle_{name}_step returned {st}: expected 0 on the test vectors")
            return u

        out[name] = rel_error(closed_loop_replay(step, model_step, vec, real), vec["u"])
    from pipeline.control.image import CImage

    loader = CImage(double=double, werror=True)
    for name, entry in (manifest.get("images") or {}).items():
        _safe(str(entry.get("file")), str(path / MANIFEST))
        loader.load((path / entry["file"]).read_bytes(), plant=str(manifest["plant"]),
                    ts_us=int(round(float(manifest["ts"]) * 1e6)), where=str(path / entry["file"]))
        vec = vectors(name)
        out[f"image_{name}"] = rel_error(closed_loop_replay(loader.step, model_step, vec, real), vec["u"])
    return out


def onnx_error(path: Path, torch_model: Any) -> float:
    """``model.onnx`` under onnxruntime against the torch model on the bundle's model test vectors."""
    import onnxruntime
    import torch

    path = Path(path)
    v = np.load(path / "test_vectors.npz", allow_pickle=False)
    sess = onnxruntime.InferenceSession(str(path / "model.onnx"), providers=["CPUExecutionProvider"])
    ref = copy.deepcopy(torch_model).eval().double()
    got, want = [], []
    with torch.no_grad():
        for x, u in zip(v["model_x"], v["model_u"]):
            xs, us = x[None].astype(np.float32), u[None].astype(np.float32)
            got.append(sess.run(None, {"x": xs, "u": us})[0][0])
            want.append(ref.step(torch.from_numpy(xs).double(), torch.from_numpy(us).double()).numpy()[0])
    return rel_error(np.array(got), np.array(want))
