"""The controller image: one accepted design and its model as the bytes a device loads at run time.

Contract (the layout is docs/deploy.md "The controller image"; ``csrc/rt_image.c`` is the device's
loader):

* :func:`build_image` — the image of an accepted ``polynomial`` / ``lqi`` / ``mpc`` design document
  on its base model (:class:`~pipeline.control.model.MLPControlModel` or
  :class:`~pipeline.control.model.GrayBoxControlModel`): a 68-byte header (magic ``RTCI``, version,
  controller, model, Ts in us, flags, plant, the sha256 of the records, their count), one record per
  field of :mod:`pipeline.control.ctables`' tables (``u8`` name length, the name ``struct.field``,
  ``u8`` type 1 = int32 / 2 = float32 / 3 = float64, ``u32`` count, the values little-endian), and
  the CRC-32 (ISO-HDLC) of everything before it. The values are float32 — what a Cortex-M4F runs —
  except the polynomial controllers' (``poly.*``: float64, as ``rt_poly``'s ``rt_wide`` tables).
  Deterministic: the same design gives the same bytes.
* :func:`image_info` — the header of an image as a dict (controller, model, ts_us, flags, plant,
  digest, forced); a blob that is not an image is an :class:`ImageError`.
* :func:`with_flags` — the image with other header flags (``FORCED``: uploaded past the acceptance
  thresholds) and its CRC recomputed; the digest (of the records) stays.
* :class:`CImage` — ``rt_image.c`` with the kernels, built by :mod:`pipeline.cbuild` in float32
  (``-DRT_FLOAT``, the device's arithmetic; ``double=True`` for the tables' own check) and loaded
  through ctypes: :meth:`CImage.load` checks an image as a device does (a refusal is an
  :class:`ImageError` naming the field), :meth:`CImage.reset` / :meth:`CImage.step` /
  :meth:`CImage.run` run the loaded controller. This is the code the virtual rig runs onboard.
"""

from __future__ import annotations

import ctypes
import hashlib
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.control.model import ControlError, GrayBoxControlModel, MLPControlModel

__all__ = ["ImageError", "build_image", "image_info", "with_flags", "CImage", "CONTROLLER_CODES", "FORCED",
           "IMAGE_VERSION", "PLANT"]

MAGIC = b"RTCI"
IMAGE_VERSION = 3
HEADER = 68
FORCED = 1
PLANT = "ce150"
CONTROLLER_CODES = {"polynomial": 1, "lqi": 2, "mpc": 3}
MODEL_CODES = {"none": 0, "mlp": 1, "ce150": 2}
_HEAD = struct.Struct("<4sHBBII16s32sHH")
_ERRORS = {1: "truncated or a record runs past the end", 2: "CRC-32 mismatch", 3: "not a controller image (magic)",
           4: f"another image version (this loader reads {IMAGE_VERSION})", 5: "built for another plant",
           6: "built for another sample period", 7: "unknown controller or model", 8: "malformed record",
           9: "missing field", 10: "wrong number of values", 11: "value or index out of range",
           12: "more than this build holds"}
CSRC = Path(__file__).with_name("csrc")
SOURCES = tuple(CSRC / f for f in ("rt_mlp.c", "rt_ce150.c", "rt_model.c", "rt_ddp.c", "rt_lqi.c", "rt_mpc.c",
                                   "rt_image.c"))


class ImageError(ControlError):
    """An image that cannot be built, read or loaded (one line naming the field)."""


def _records(doc: dict[str, Any], model: Any) -> tuple[int, list[tuple[str, np.ndarray]]]:
    from pipeline.control.ctables import ddp_table, gray_table, lqi_tables, mlp_table, mpc_tables, poly_table

    name = doc.get("controller")
    out: list[tuple[str, Any]] = []

    def add(prefix: str, table: dict[str, Any]) -> None:
        out.extend((f"{prefix}.{k}", v) for k, v in table.items() if v is not None)

    model_code = MODEL_CODES["none"]
    if name != "polynomial":
        if isinstance(model, MLPControlModel):
            add("mlp", mlp_table(model))
            model_code = MODEL_CODES["mlp"]
        elif isinstance(model, GrayBoxControlModel):
            add("gray", gray_table(model))
            model_code = MODEL_CODES["ce150"]
        else:
            raise ImageError(f"image: model: expected an nnss or gray-box model, got {type(model).__name__}")
    if name == "polynomial":
        add("poly", poly_table(doc))
    elif name == "lqi":
        t = lqi_tables(doc, model)
        add("lqi", t["lqi"])
        add("ekf", {**t["noise"], "x_start": t["x_start"], "p0_var": t["p0_var"]})
    elif name == "mpc":
        t = mpc_tables(doc, model)
        mpc = dict(t["mpc"])
        mpc["terminal"] = int(mpc.get("P_T") is not None)
        mpc["integral"] = int(mpc.get("ki") is not None)
        if mpc["ki"] is None:
            mpc["ts"] = None
        add("ddp", ddp_table(t["settings"], list(doc["output_index"]),
                             bool(t["settings"].second_order) and isinstance(model, MLPControlModel)))
        add("mpc", mpc)
        add("model", {"delay": t["delay"]})
        add("ekf", {**t["noise"], "x_start": t["x_start"], "p0_var": t["p0_var"]})
    else:
        raise ImageError(f"image: controller: expected one of {sorted(CONTROLLER_CODES)}, got {name!r}")
    recs = []
    for key, v in out:
        a = np.asarray(v)
        if a.dtype.kind in "iub":
            recs.append((key, np.ascontiguousarray(a.ravel(), dtype="<i4")))
            continue
        f = np.ascontiguousarray(a.ravel(), dtype="<f8" if key.startswith("poly.") else "<f4")
        if not np.isfinite(f).all():
            raise ImageError(f"image: {key}: expected finite {'float64' if f.itemsize == 8 else 'float32'} values, "
                             f"got {a.ravel()[~np.isfinite(f)][:3]}")
        recs.append((key, f))
    return model_code, recs


def build_image(doc: dict[str, Any], model: Any, *, plant: str = PLANT, flags: int = 0) -> bytes:
    """The image of ``doc`` on ``model`` (module docstring)."""
    model_code, recs = _records(doc, model)
    body = bytearray()
    for key, a in recs:
        name = key.encode("ascii")
        kind = 1 if a.dtype.kind == "i" else (3 if a.dtype.itemsize == 8 else 2)
        body += struct.pack("<B", len(name)) + name + struct.pack("<BI", kind, a.size)
        body += a.tobytes()
    ts_us = int(round(float(doc["ts"]) * 1e6))
    plant_b = plant.encode("ascii")
    if len(plant_b) > 16:
        raise ImageError(f"image: plant: expected at most 16 ASCII characters, got {plant!r}")
    head = _HEAD.pack(MAGIC, IMAGE_VERSION, CONTROLLER_CODES[doc["controller"]], model_code, ts_us, flags, plant_b,
                      hashlib.sha256(bytes(body)).digest(), len(recs), 0)
    blob = head + bytes(body)
    return blob + struct.pack("<I", zlib.crc32(blob))


def image_info(blob: bytes, where: str = "image") -> dict[str, Any]:
    """The header of ``blob`` (module docstring)."""
    if len(blob) < HEADER + 4 or blob[:4] != MAGIC:
        raise ImageError(f"{where}: expected a controller image (magic RTCI, at least {HEADER + 4} bytes), got "
                         f"{len(blob)} bytes starting {bytes(blob[:4])!r}")
    if zlib.crc32(blob[:-4]) != struct.unpack_from("<I", blob, len(blob) - 4)[0]:
        raise ImageError(f"{where}: crc32: the image's CRC-32 does not match its bytes")
    magic, version, ctrl, model, ts_us, flags, plant, digest, n, _ = _HEAD.unpack_from(blob)
    names = {v: k for k, v in CONTROLLER_CODES.items()}
    return {"version": version, "controller": names.get(ctrl, f"unknown ({ctrl})"),
            "model": {v: k for k, v in MODEL_CODES.items()}.get(model, f"unknown ({model})"), "ts_us": ts_us,
            "flags": flags, "forced": bool(flags & FORCED), "plant": plant.rstrip(b"\0").decode("ascii", "replace"),
            "digest": digest.hex(), "records": n, "bytes": len(blob)}


def with_flags(blob: bytes, flags: int) -> bytes:
    """``blob`` with header flags ``flags`` and a new CRC (module docstring)."""
    image_info(blob)
    out = bytearray(blob[:-4])
    struct.pack_into("<I", out, 12, flags)
    return bytes(out) + struct.pack("<I", zlib.crc32(bytes(out)))


class CImage:
    """The device's image loader and onboard controller through ctypes (module docstring)."""

    def __init__(self, *, double: bool = False, werror: bool = False) -> None:
        from pipeline.cbuild import shared_library

        flags = ("-std=c99", "-O2") + (() if double else ("-DRT_FLOAT",))
        self.lib = ctypes.CDLL(str(shared_library("rt_image_f64" if double else "rt_image", SOURCES, flags,
                                                  error=ImageError, werror=werror)))
        self.real = np.float64 if double else np.float32
        self._fp = ctypes.POINTER(ctypes.c_double if double else ctypes.c_float)
        lib = self.lib
        lib.rt_image_size.restype = ctypes.c_size_t
        lib.rt_image_load.restype = ctypes.c_int
        lib.rt_image_load.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t, ctypes.c_char_p,
                                      ctypes.c_ulong]
        lib.rt_image_step.restype = ctypes.c_int
        lib.rt_image_step.argtypes = [ctypes.c_void_p, self._fp, self._fp, self._fp]
        lib.rt_image_run.restype = ctypes.c_int
        lib.rt_image_run.argtypes = [ctypes.c_void_p, ctypes.c_int, self._fp, self._fp, self._fp]
        lib.rt_image_reset.restype = None
        lib.rt_image_reset.argtypes = [ctypes.c_void_p]
        lib.rt_image_bad_field.restype = ctypes.c_char_p
        lib.rt_image_bad_field.argtypes = [ctypes.c_void_p]
        lib.rt_image_dims.restype = None
        lib.rt_image_dims.argtypes = [ctypes.c_void_p, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int)]
        lib.rt_image_usage.restype = None
        lib.rt_image_usage.argtypes = [ctypes.c_void_p] + [ctypes.POINTER(ctypes.c_size_t)] * 3
        self._mem = ctypes.create_string_buffer(int(lib.rt_image_size()))
        self._ptr = ctypes.cast(self._mem, ctypes.c_void_p)
        self.info: dict[str, Any] | None = None
        self.ny = self.nu = 0

    def _field(self, offset: int, size: int) -> bytes:
        return self._mem.raw[offset:offset + size]

    def load(self, blob: bytes, *, plant: str = PLANT, ts_us: int = 50_000, where: str = "image") -> dict[str, Any]:
        """Check and load ``blob`` as the device does; its header (:func:`image_info`) or an :class:`ImageError`."""
        self.info = None
        st = self.lib.rt_image_load(self._ptr, bytes(blob), len(blob), plant.encode("ascii"), ts_us)
        if st != 0:
            field = self._bad_field()
            raise ImageError(f"{where}: {field}: refused by the device's loader: {_ERRORS.get(st, f'code {st}')}")
        info = image_info(blob, where)
        self.ny, self.nu = self._dims()
        self.info = info
        return info

    def _bad_field(self) -> str:
        return (self.lib.rt_image_bad_field(self._ptr) or b"").decode("ascii", "replace") or "image"

    def _dims(self) -> tuple[int, int]:
        ny, nu = ctypes.c_int(), ctypes.c_int()
        self.lib.rt_image_dims(self._ptr, ctypes.byref(ny), ctypes.byref(nu))
        return ny.value, nu.value

    def usage(self) -> dict[str, int]:
        """What the loaded image takes of this build's arenas: ``reals``, ``ints``, ``work`` (reals)."""
        self._loaded()
        vals = [ctypes.c_size_t() for _ in range(3)]
        self.lib.rt_image_usage(self._ptr, *(ctypes.byref(v) for v in vals))
        return dict(zip(("reals", "ints", "work"), (int(v.value) for v in vals)))

    def _loaded(self) -> None:
        if self.info is None:
            raise ImageError("image: no image is loaded")

    def reset(self) -> None:
        self._loaded()
        self.lib.rt_image_reset(self._ptr)

    def step(self, y: Any, ref: Any) -> np.ndarray:
        """One sample of the loaded controller: the inputs for measured ``y`` and reference ``ref``."""
        self._loaded()
        yy = np.ascontiguousarray(y, dtype=self.real)
        rr = np.ascontiguousarray(ref, dtype=self.real)
        u = np.zeros(self.nu, dtype=self.real)
        st = self.lib.rt_image_step(self._ptr, yy.ctypes.data_as(self._fp), rr.ctypes.data_as(self._fp),
                                    u.ctypes.data_as(self._fp))
        if st != 0:
            raise ImageError(f"image: the onboard {self.info['controller']} step returned {st} (expected 0)")
        return u.astype(np.float64)

    def run(self, Y: Any, REF: Any) -> np.ndarray:
        """From reset, one sample per row of ``Y`` and ``REF``: the inputs (steps, nu)."""
        self._loaded()
        Y = np.ascontiguousarray(Y, dtype=self.real)
        REF = np.ascontiguousarray(REF, dtype=self.real)
        U = np.zeros((len(Y), self.nu), dtype=self.real)
        st = self.lib.rt_image_run(self._ptr, len(Y), Y.ctypes.data_as(self._fp), REF.ctypes.data_as(self._fp),
                                   U.ctypes.data_as(self._fp))
        if st != 0:
            raise ImageError(f"image: the onboard {self.info['controller']} run returned {st} (expected 0)")
        return U.astype(np.float64)
