"""The controller bundle (pipeline.deploy): generated C that computes what Python computes, a manifest
that catches every change, the Cortex-M4F build.

Designs from the datasheet gray box (two samples of loop delay, as the pipeline's), their test vectors
a closed loop of 2,000 samples with the gray box (RK4 in 10 steps) as the plant. The generated tables
built with ``rt_real`` = double reproduce the Python model and controllers to rounding (1e-11 of each
signal's range): the generator writes the same numbers the host's ctypes wrappers use. In float32 the
model and the EKF + LQI stay within 1e-4 (deploy.max_rel_error); the polynomial controller and the MPC do not
(docs/deploy.md: the polynomial's numerator amplifies float32 rounding of the measurement by its
|q|_1, ~5e3 on the azimuth loop; the DDP's float32 solution is ~1e-3 off) and are measured, not
shipped, by the deploy stage. Where the Debian cross-compiler and QEMU are installed the bundle
builds for a Cortex-M4F (its flash and RAM reported) and its vectors run on QEMU's mps2-an386 with
the host's float32 accuracy. A changed byte, a missing or unlisted file, a path out of the folder,
another plant or sample period: refused, naming the file.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
import torch

from pipeline.control.design import design_controllers
from pipeline.control.model import GrayBoxControlModel
from pipeline.control.on_rig import evaluation_reference
from pipeline.control.params import DesignParams
from pipeline.deploy.bundle import BundleError, build_bundle, c_error, closed_loop_vectors, onnx_error, verify_bundle
from pipeline.deploy.target import ARM_CC, QEMU, memory, qemu_run
from pipeline.models.nnss import NNSSModel

STEPS = 2000


def _twin() -> NNSSModel:
    torch.manual_seed(0)
    m = NNSSModel(hidden=[12], activation="sigmoid")
    m.set_normalisation("inputs", [0.5, 0, 0.9, 0, 0.03, 0, 0.5, 0.03], [0.02, 0.3, 0.05, 0.07, 0.05, 0.2, 0.02, 0.05])
    m.set_normalisation("outputs", [0.5, 0, 0, 0.03, 0], [0.02, 0.3, 0.07, 0.05, 0.2])
    return m


@pytest.fixture(scope="module")
def built(tmp_path_factory):
    from pipeline.deploy.release import model_points

    model = GrayBoxControlModel(substeps=2)
    docs = design_controllers(model, DesignParams(), "gray_box")
    assert all(d["status"] == "accepted" for d in docs.values()), {k: d.get("reason") for k, d in docs.items()}
    plant = GrayBoxControlModel()
    ref = evaluation_reference(STEPS, 0, 0.05, 5, (-0.4, 0.4), (-1.0, 1.0))
    vectors = {name: closed_loop_vectors(doc, model, plant, ref, noise_std=(0.000886, 0.000886), seed=5,
                                         u_low=(-1.0, -1.0), u_high=(1.0, 1.0)) for name, doc in docs.items()}
    twin = _twin()
    out = tmp_path_factory.mktemp("bundle")
    manifest = build_bundle(out, model=model, designs=docs, refused={}, source="gray_box", torch_model=twin,
                            vectors=vectors, model_points=model_points(model, 64, 5, docs["lqi"]["operating_points"]),
                            metrics={"control": {}}, lock={}, names={"ts": 0.05, "state_names": list(model.state_names)},
                            plant="ce150", root=out)
    return out, manifest, twin, vectors


def test_the_vectors_are_a_closed_loop_that_moves(built):
    _, _, _, vectors = built
    for name, v in vectors.items():
        assert v["y"].shape == (STEPS, 2) and v["u"].shape == (STEPS, 2) and v["ref"].shape == (STEPS, 2)
        assert np.ptp(v["y"][:, 0]) > 0.3 and np.ptp(v["u"][:, 1]) > 0.05, name  # it tracks the trapezoids


def test_the_generated_tables_reproduce_python_in_double(built):
    errors = c_error(built[0], double=True)
    assert set(errors) == {"model", "polynomial", "lqi", "mpc"}
    assert max(errors.values()) <= 1e-11, errors


def test_float32_model_and_lqi_within_1e4_polynomial_and_mpc_measured(built):
    e = c_error(built[0])
    assert e["model"] <= 1e-6 and e["lqi"] <= 1e-4, e
    # not shipped at deploy.max_rel_error = 1e-4 (module docstring); the bound catches a broken float build
    assert 1e-4 < e["polynomial"] < 2e-2 and e["mpc"] < 2e-2, e


def test_the_onnx_model_equals_torch(built):
    out, manifest, twin, _ = built
    assert "model.onnx" in manifest["files"]
    assert onnx_error(out, twin) <= 1e-5


def test_the_manifest_lists_every_file_with_its_hash(built):
    out, manifest, _, _ = built
    on_disk = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file() and p.name != "manifest.json")
    assert sorted(manifest["files"]) == on_disk
    assert {"c/rt_bundle.c", "c/rt_bundle.h", "c/rt_control.h", "test_vectors.npz", "tables/lqi.json"} <= set(on_disk)
    assert verify_bundle(out, plant="ce150", ts=0.05)["controllers"] == ["lqi", "mpc", "polynomial"]
    c = (out / "c" / "rt_bundle.c").read_text()
    assert "malloc" not in c and "printf" not in c and manifest["software"]["rigtwin"]


def _copy(built, tmp_path):
    dst = tmp_path / "b"
    shutil.copytree(built[0], dst)
    return dst


@pytest.mark.parametrize("case, match", [
    ("byte", r"c/rt_bundle\.c: sha256: expected .* the file was changed"),
    ("missing", r"tables/mpc\.json: missing: the manifest lists it"),
    ("extra", r"c/evil\.c: not in the manifest"),
    ("dotdot", r"file '\.\./outside': expected a relative path inside the bundle"),
    ("absolute", r"file '/etc/passwd': expected a relative path inside the bundle"),
    ("plant", r"manifest\.json: plant: expected 'ce150', got 'hover'"),
    ("ts", r"manifest\.json: ts: expected 0\.05 s, got 0\.01"),
    ("format", r"manifest\.json: format: expected 'rigtwin-bundle/1', got 'rigtwin-bundle/0'"),
    ("json", r"manifest\.json: not a JSON manifest"),
])
def test_a_tampered_bundle_is_refused_naming_the_file(built, tmp_path, case, match):
    b = _copy(built, tmp_path)
    mf = b / "manifest.json"
    m = json.loads(mf.read_text())
    if case == "byte":
        p = b / "c" / "rt_bundle.c"
        data = bytearray(p.read_bytes())
        data[len(data) // 2] ^= 1
        p.write_bytes(bytes(data))
    elif case == "missing":
        (b / "tables" / "mpc.json").unlink()
    elif case == "extra":
        (b / "c" / "evil.c").write_text("int x;\n")
    elif case in ("dotdot", "absolute"):
        m["files"]["../outside" if case == "dotdot" else "/etc/passwd"] = {"sha256": "0" * 64}
    elif case == "plant":
        m["plant"] = "hover"
    elif case == "ts":
        m["ts"] = 0.01
    elif case == "format":
        m["format"] = "rigtwin-bundle/0"
    if case == "json":
        mf.write_text("{not json")
    elif case not in ("byte", "missing", "extra"):
        mf.write_text(json.dumps(m))
    with pytest.raises(BundleError, match=match):
        verify_bundle(b, plant="ce150", ts=0.05)


def test_no_manifest_is_one_line(tmp_path):
    with pytest.raises(BundleError, match=r"manifest\.json: no such file: expected a bundle folder"):
        verify_bundle(tmp_path)


@pytest.mark.skipif(shutil.which(ARM_CC) is None, reason=f"{ARM_CC} not installed (Debian: gcc-arm-none-eabi)")
def test_the_bundle_builds_for_a_cortex_m4f_and_its_memory_is_reported(built):
    m = memory(built[0] / "c")
    assert m["reason"] is None and "-mfloat-abi=hard" in m["flags"]
    assert 5_000 < m["flash_bytes"] < 200_000 and 0 < m["ram_bytes"] < 64_000   # an STM32F4 has 1 MiB / 192 KiB
    assert built[1]["memory"]["flash_bytes"] == m["flash_bytes"]


def test_memory_without_the_cross_compiler_says_why(built, monkeypatch):
    import pipeline.deploy.target as target

    monkeypatch.setattr(target.shutil, "which", lambda name: None)
    m = memory(built[0] / "c")
    assert m["flash_bytes"] is None and "not installed" in m["reason"]


@pytest.mark.skipif(shutil.which(ARM_CC) is None or shutil.which(QEMU) is None,
                    reason=f"{ARM_CC} / {QEMU} not installed (Debian: gcc-arm-none-eabi qemu-system-arm)")
def test_the_vectors_run_on_an_emulated_cortex_m4f(built):
    q = qemu_run(built[0], steps=150)
    assert set(q) == {"polynomial", "lqi", "mpc"} and all(r["steps"] == 150 for r in q.values())
    assert q["lqi"]["max_rel_error"] <= 1e-4, q           # the float32 FPU build, as on the host
    assert 1_000 < q["lqi"]["instructions_per_step"] < q["mpc"]["instructions_per_step"], q  # the DDP costs more
    assert q["lqi"]["ms_at_168mhz"] < 50.0                 # well inside the 50 ms sample


def test_qemu_missing_says_why(built, monkeypatch):
    import pipeline.deploy.target as target

    monkeypatch.setattr(target.shutil, "which", lambda name: None)
    assert "not installed" in qemu_run(built[0])["reason"]
