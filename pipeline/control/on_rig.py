"""A designed controller on the rig, host in the loop: the ``evaluate`` stage's rig runs and ``rigtwin control``.

Contract:

* :func:`read_design` — a design document of the design stage from a file: unreadable, not a
  ``rigtwin-controller/`` document or (``accepted=True``) not accepted is one :class:`ControlError`
  line naming the file and the field.
* :func:`design_model` — the model a design document was made from, read from a folder: a
  trained model folder for a ``black_box`` design, an identified gray-box folder
  (``graybox.json``) for a ``gray_box`` one (the gray box as designed: RK4 in 2 steps per sample).
  A folder of the other kind, or a document of neither source, is a :class:`ControlError`.
* :func:`evaluation_reference` — the seeded reference of an evaluation with its settling: the
  first value held ``settle`` samples, then ``n`` samples of random trapezoids
  (:func:`pipeline.control.closed_loop.reference`); with ``liftoff`` (<= ``settle``) samples, the
  elevation's first ``liftoff`` samples ramp linearly from ``rest_psi`` (the rig's rest on its lower
  stop) to that first value: the loop lifts off along the ramp, not from a step.
* :func:`run_on_rig` — one accepted design in closed loop with the rig at ``port`` over the
  host-in-the-loop protocol (:func:`pipeline.rig.hostloop.run_host_loop`; docs/protocol.md 7.8),
  recorded to ``out``; returns the seed's figures over the samples after the settling
  (:func:`~pipeline.control.closed_loop.tracking_metrics` of the measured angles) with
  ``step_ms`` (the host's median compute time per step), ``deadline_misses`` (samples the device
  marked late), the link's lost frames and CRC errors, and the run. A refused design, a
  non-finite input or a device that stops the run (its watchdog) raise
  :class:`~pipeline.control.model.ControlError` / :class:`~pipeline.rig.logger.LoggerError` with the
  reason; the recording of a failed run is not left complete.
* :func:`run_deployed` — the same design **deployed**: its controller image
  (:func:`pipeline.control.image.build_image`, the bytes the deploy bundle ships) uploaded to the rig
  (:func:`pipeline.rig.upload.upload`, read back) and run onboard in mode 4, the device computing the
  inputs (docs/protocol.md 7.9); the same figures, ``deadline_misses`` 0 (no host in the loop),
  ``step_ms`` the float32 C step (:class:`~pipeline.control.image.CImage`) on this machine, and
  ``replay_max_abs``: the largest difference between the inputs the device applied and the float32 C
  replayed here on the recorded measurements (0 when the device ran this image), with the image's
  ``digest``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from pipeline.atomic import read_json
from pipeline.control.closed_loop import checked_step, make_controller, reference, tracking_metrics
from pipeline.control.model import ControlError, GrayBoxControlModel, from_dynamical_model
from pipeline.plants.ce150.constants import PSI_STOP

__all__ = ["read_design", "design_model", "evaluation_reference", "run_on_rig", "run_deployed"]


def read_design(path: str | Path, *, accepted: bool = False) -> dict[str, Any]:
    """The design document at ``path`` (module docstring)."""
    doc = read_json(path, error=ControlError, what="cannot read the design")
    if not isinstance(doc, dict) or not str(doc.get("format", "")).startswith("rigtwin-controller/"):
        raise ControlError(f"{path}: format: expected a design of the design stage (rigtwin-controller/1), got "
                           f"{doc.get('format') if isinstance(doc, dict) else type(doc).__name__!r}")
    if accepted and doc.get("status") != "accepted":
        raise ControlError(f"{path}: status: expected an accepted design, got {doc.get('status')!r} "
                           f"({doc.get('reason')})")
    return doc


def design_model(doc: dict[str, Any], folder: str | Path) -> Any:
    """The control model ``doc`` was designed from, out of ``folder`` (module docstring)."""
    folder = Path(folder)
    source = doc.get("source")
    if source == "gray_box":
        from pipeline.identification import load_graybox

        return GrayBoxControlModel(load_graybox(folder), ts=float(doc["ts"]), substeps=2)
    if source == "black_box":
        from pipeline.models import load_model

        if (folder / "graybox.json").is_file():
            raise ControlError(f"{folder}: a gray-box folder, but the design was made from the black box: "
                               "expected the trained model's folder (models/<family>)")
        return from_dynamical_model(load_model(folder))
    raise ControlError(f"design source: expected 'black_box' or 'gray_box', got {source!r}")


def evaluation_reference(n: int, settle: int, ts: float, seed: int, psi_range: tuple[float, float],
                         phi_range: tuple[float, float], *, liftoff: int = 0,
                         rest_psi: float = -PSI_STOP) -> np.ndarray:
    """(settle + n, 2): the settling (the reference's first value ``settle`` times, its elevation's
    first ``liftoff`` samples a ramp up from ``rest_psi``), then ``n`` scored samples."""
    if not 0 <= liftoff <= settle:
        raise ControlError(f"liftoff: expected 0 to settle = {settle} samples, got {liftoff}")
    scored = reference(n, ts, seed, psi_range, phi_range)
    settling = np.repeat(scored[:1], settle, axis=0)
    if liftoff:
        settling[:liftoff, 0] = np.linspace(rest_psi, scored[0, 0], liftoff)
    return np.vstack([settling, scored])


def run_on_rig(doc: dict[str, Any], model: Any, port: str, out: str | Path, ref: np.ndarray, settle: int, *,
               name: str, metadata: dict[str, str] | None = None, force: bool = False,
               install_signals: bool = True, baud: int = 921_600) -> tuple[dict[str, Any], Any]:
    """``(figures, HostLoopResult)`` of ``doc`` run on the rig at ``port`` (module docstring)."""
    from pipeline.rig.hostloop import run_host_loop

    _check_settle(settle, ref)
    step = checked_step(make_controller(doc, model), np.asarray(doc["u_low"], float), np.asarray(doc["u_high"], float))
    res = run_host_loop(port, step, ref, out, ts=float(doc["ts"]), name=name, metadata=metadata or {}, force=force,
                        install_signals=install_signals, baud=baud)
    return _figures(res, settle, step_ms=res.compute_ms, deadline_misses=res.late), res


def _check_settle(settle: int, ref: np.ndarray) -> None:
    if not 0 <= settle < len(ref) - 1:
        raise ControlError(f"settle: expected fewer settling samples than the reference's {len(ref)}, got {settle}")


def _figures(res: Any, settle: int, **extra: Any) -> dict[str, Any]:
    """The seed's figures of a rig run after its settling, the link's counts and ``extra``."""
    return tracking_metrics(res.ref[settle:], res.y[settle:], res.u[settle:]) | extra | {
        "frames_lost": res.stats.frames_lost, "crc_errors": res.stats.crc_errors}


def run_deployed(doc: dict[str, Any], model: Any, port: str, out: str | Path, ref: np.ndarray, settle: int, *,
                 name: str, metadata: dict[str, str] | None = None, force: bool = False,
                 install_signals: bool = True, baud: int = 921_600) -> tuple[dict[str, Any], Any]:
    """``(figures, HostLoopResult)`` of ``doc``'s image run onboard the rig at ``port`` (module docstring)."""
    import time

    from pipeline.control.image import CImage, build_image, image_info
    from pipeline.rig.hostloop import run_host_loop
    from pipeline.rig.upload import upload

    _check_settle(settle, ref)
    blob = build_image(doc, model)
    info = image_info(blob)
    upload(port, blob, kind=1, expect_digest=info["digest"], baud=baud, install_signals=install_signals)
    res = run_host_loop(port, None, ref, out, ts=float(doc["ts"]), name=name, metadata=metadata or {}, force=force,
                        install_signals=install_signals, baud=baud)
    loader = CImage()
    loader.load(blob, ts_us=info["ts_us"])
    t0 = time.perf_counter()
    replay = loader.run(res.y, res.ref)
    step_ms = (time.perf_counter() - t0) * 1e3 / len(res.y)
    # the device applies the output of sample k from k + 1 (docs/protocol.md 7.9), clipped to its limits
    lo, hi = np.asarray(doc["u_low"], float), np.asarray(doc["u_high"], float)
    gap = float(np.max(np.abs(res.u[1:] - np.clip(replay[:-1], lo, hi))))
    return _figures(res, settle, step_ms=step_ms, deadline_misses=0, replay_max_abs=gap, digest=info["digest"],
                    image_bytes=len(blob)), res
