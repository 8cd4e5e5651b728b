"""Model artefacts on disk, and the ONNX export of the one-step map.

A model folder holds ``config.json`` (``model.config()`` plus ``format``), ``weights.safetensors``
(the ``state_dict``; no pickles) and optionally ``metrics.json`` (a JSON object; a malformed one is a
:class:`ModelError` naming the file, never a traceback). :func:`save_model` writes them
into a temporary sibling folder and renames it into place, so a reader never sees half a model.
The same model gives the same bytes: the safetensors header is written in one order (its
``__metadata__`` keys sorted; the library's own writer orders them by a randomly seeded hash map).
:func:`load_model` needs only the family modules (:data:`pipeline.models.FAMILIES`).
"""

from __future__ import annotations

import copy
import json
import os
import struct
import warnings
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file
from safetensors.torch import save as safetensors_bytes

from pipeline.atomic import atomic_dir, atomic_path
from pipeline.models.base import DynamicalModel, ModelError

__all__ = ["FORMAT", "save_model", "load_model", "read_config", "model_info", "export_onnx", "weights_to_lists",
           "model_from_json"]

FORMAT = "rigtwin-model/1"
CONFIG_FILE, WEIGHTS_FILE, METRICS_FILE = "config.json", "weights.safetensors", "metrics.json"


def _families() -> dict[str, type[DynamicalModel]]:
    from pipeline.models import FAMILIES
    return FAMILIES


def save_model(model: DynamicalModel, directory: str | os.PathLike, metrics: dict | None = None) -> Path:
    """Write ``model`` to ``directory`` atomically (replacing an existing model folder)."""
    if not isinstance(model, DynamicalModel):
        raise ModelError(f"save_model: expected a DynamicalModel, got {type(model).__name__}")
    target = Path(directory)
    target.parent.mkdir(parents=True, exist_ok=True)
    cfg = {"format": FORMAT, **model.config()}
    with atomic_dir(target) as tmp:  # a failed save leaves the previous model folder
        (tmp / CONFIG_FILE).write_text(json.dumps(cfg, indent=2) + "\n")
        state = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
        (tmp / WEIGHTS_FILE).write_bytes(canonical_safetensors(
            safetensors_bytes(state, metadata={"family": model.family, "format": FORMAT})))
        if metrics is not None:
            (tmp / METRICS_FILE).write_text(json.dumps(metrics, indent=2) + "\n")
    return target


def canonical_safetensors(blob: bytes) -> bytes:
    """``blob`` (a safetensors file) with its header in one order: ``__metadata__`` first with its
    keys sorted, then the tensors by their data offsets; the data is unchanged."""
    n = struct.unpack_from("<Q", blob)[0]
    header = json.loads(blob[8:8 + n])
    meta = header.pop("__metadata__", None)
    ordered = {"__metadata__": dict(sorted(meta.items()))} if meta else {}
    ordered |= dict(sorted(header.items(), key=lambda kv: (kv[1]["data_offsets"], kv[0])))
    text = json.dumps(ordered, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)  # the format aligns the data to 8 bytes
    return struct.pack("<Q", len(text)) + text + blob[8 + n:]


def read_config(directory: str | os.PathLike) -> dict:
    """``config.json`` of a model folder, checked for its format and family."""
    path = Path(directory) / CONFIG_FILE
    try:
        cfg = json.loads(path.read_text())
    except FileNotFoundError:
        raise ModelError(f"{path}: no model config (expected {CONFIG_FILE} in the model folder)") from None
    except (OSError, json.JSONDecodeError) as e:
        raise ModelError(f"{path}: cannot read the model config: {e}") from None
    if not isinstance(cfg, dict):
        raise ModelError(f"{path}: expected a JSON object, got {type(cfg).__name__}")
    if cfg.get("format") != FORMAT:
        raise ModelError(f"{path}: format: expected {FORMAT!r}, got {cfg.get('format')!r}")
    fam = cfg.get("family")
    if fam not in _families():
        raise ModelError(f"{path}: unknown family {fam!r}; expected one of {sorted(_families())}")
    return cfg


def load_model(directory: str | os.PathLike) -> DynamicalModel:
    """The model saved in ``directory`` (float32 weights as saved, eval mode)."""
    cfg = read_config(directory)
    cfg_path = Path(directory) / CONFIG_FILE
    body = {k: v for k, v in cfg.items() if k != "format"}
    try:
        model = _families()[cfg["family"]].from_config(body)
    except ModelError as e:
        raise ModelError(f"{cfg_path}: {e}") from None
    wpath = Path(directory) / WEIGHTS_FILE
    try:
        state = load_file(str(wpath))
    except FileNotFoundError:
        raise ModelError(f"{wpath}: missing weights file") from None
    except Exception as e:  # safetensors raises its own error types for corrupt files
        raise ModelError(f"{wpath}: cannot read the weights: {e}") from None
    expected = model.state_dict()
    missing, extra = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or extra:
        raise ModelError(f"{wpath}: weights do not match the config: missing {missing}, unexpected {extra}")
    for k, v in state.items():
        if v.shape != expected[k].shape:
            raise ModelError(f"{wpath}: {k}: expected shape {tuple(expected[k].shape)}, got {tuple(v.shape)}")
    model.load_state_dict(state)
    model.to(next(iter(state.values())).dtype if state else torch.float32)
    return model.eval()


def weights_to_lists(model: DynamicalModel) -> dict[str, list]:
    """The ``state_dict`` as nested lists of floats (a JSON artefact such as ``models/tuned.json``)."""
    return {k: v.detach().cpu().double().tolist() for k, v in model.state_dict().items()}


def model_from_json(obj: dict, where: str = "model") -> DynamicalModel:
    """A model from ``{"config": model.config(), "state_dict": weights_to_lists(model)}`` (float32)."""
    if not (isinstance(obj, dict) and isinstance(obj.get("config"), dict) and isinstance(obj.get("state_dict"), dict)):
        raise ModelError(f"{where}: expected keys 'config' (a model config) and 'state_dict' (name -> nested lists)")
    cfg = obj["config"]
    fam = cfg.get("family")
    if fam not in _families():
        raise ModelError(f"{where}: config.family: expected one of {sorted(_families())}, got {fam!r}")
    try:
        model = _families()[fam].from_config({k: v for k, v in cfg.items() if k != "format"})
        expected = model.state_dict()
        state = {k: torch.tensor(v, dtype=torch.float32) for k, v in obj["state_dict"].items()}
    except (ModelError, TypeError, ValueError) as e:
        raise ModelError(f"{where}: {e}") from None
    missing, extra = sorted(set(expected) - set(state)), sorted(set(state) - set(expected))
    if missing or extra:
        raise ModelError(f"{where}: state_dict does not match the config: missing {missing}, unexpected {extra}")
    for k, v in state.items():
        if v.shape != expected[k].shape:
            raise ModelError(f"{where}: state_dict.{k}: expected shape {tuple(expected[k].shape)}, "
                             f"got {tuple(v.shape)}")
    model.load_state_dict(state)
    return model.eval()


def model_info(directory: str | os.PathLike) -> dict:
    """Summary for ``rigtwin model info DIR --json`` (docs/reference.md): family, parameters
    (trainable count), states, inputs, outputs, ts, input_delay (samples; 0 unless trained with
    ``train.input_delay``), plus parameter_counts and structure."""
    model = load_model(directory)
    counts = model.parameter_counts()
    info = {
        "family": model.family,
        "parameters": counts["trainable"],
        "states": list(model.state_names),
        "inputs": list(model.input_names),
        "outputs": list(model.output_names),
        "ts": model.ts,
        "input_delay": model.input_delay,
        "parameter_counts": counts,
        "structure": model.structure(),
    }
    mpath = Path(directory) / METRICS_FILE
    if mpath.exists():
        info["metrics"] = _read_metrics(mpath)
    return info


def _read_metrics(path: Path) -> dict:
    """``metrics.json`` of a model folder: a JSON object, else a :class:`ModelError` naming the file."""
    try:
        metrics = json.loads(path.read_text(encoding="utf-8"))
    except UnicodeDecodeError as e:
        raise ModelError(f"{path}: expected UTF-8 JSON, got undecodable bytes at byte {e.start}") from None
    except json.JSONDecodeError as e:
        raise ModelError(f"{path}: expected JSON, got invalid JSON at line {e.lineno} column {e.colno}: {e.msg}") from None
    except OSError as e:
        raise ModelError(f"{path}: cannot read the metrics: {e.strerror or e}") from None
    if not isinstance(metrics, dict):
        raise ModelError(f"{path}: expected a JSON object, got {type(metrics).__name__}")
    return metrics


class _OneStep(torch.nn.Module):
    def __init__(self, model: DynamicalModel) -> None:
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return self.model.step(x, u)


def export_onnx(model: DynamicalModel, path: str | os.PathLike, opset: int = 17, atol: float = 1e-5,
                batch: int = 4, seed: int = 0) -> Path:
    """Export the one-step map ``(x (B, nx), u (B, nu)) -> x_next (B, nx)`` (float32, dynamic
    batch) with the TorchScript exporter, then check it with onnxruntime against ``step`` on
    random inputs; raises :class:`ModelError` if they differ by more than ``atol``."""
    import onnxruntime as ort

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    m = _OneStep(copy.deepcopy(model)).float().eval()  # the caller's model keeps its dtype and mode
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(batch, model.nx, generator=g) * 0.3
    u = torch.rand(batch, model.nu, generator=g) * 2 - 1
    with atomic_path(path) as tmp:  # nothing under the final name unless it passed the check
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore", DeprecationWarning)  # the TorchScript exporter's notice
            torch.onnx.export(m, (x, u), str(tmp), input_names=["x", "u"], output_names=["x_next"],
                              dynamic_axes={"x": {0: "batch"}, "u": {0: "batch"}, "x_next": {0: "batch"}},
                              opset_version=opset, dynamo=False)
            ref = m(x, u).numpy()
        sess = ort.InferenceSession(str(tmp), providers=["CPUExecutionProvider"])
        got = sess.run(["x_next"], {"x": x.numpy(), "u": u.numpy()})[0]
        err = float(np.max(np.abs(got - ref)))
        if not np.isfinite(err) or err > atol:
            raise ModelError(f"{path}: ONNX export differs from torch by {err:.3g} (> atol {atol:g})")
    return path
