"""The controller bundle (pipeline.deploy): generated C that computes what Python computes, a manifest
that catches every change, the Cortex-M4F build.

Designs from the datasheet gray box (two samples of loop delay, as the pipeline's), their test vectors
a closed loop of 2,000 samples with the gray box (RK4 in 10 steps) as the plant. The generated tables
built with ``rt_real`` = double reproduce the Python model and controllers to rounding (1e-11 of each
signal's range): the generator writes the same numbers the host's ctypes wrappers use. In float32 the
model, the EKF + LQI, the polynomial controller (whose tables and arithmetic are double in every
build: its numerator's coefficients cancel) and the MPC in its real-time iteration (one DDP iteration
per sample, design.mpc.max_iter: 1) stay within 1e-4 (deploy.max_rel_error); run to convergence the
float32 DDP stops after other iterations than Python's and misses that bound (docs/deploy.md). Where the Debian cross-compiler and QEMU are installed the bundle
builds for a Cortex-M4F (its flash and RAM reported) and its vectors run on QEMU's mps2-an386 with
the host's float32 accuracy. A changed byte, a missing or unlisted file, a path out of the folder,
another plant or sample period: refused, naming the file.
"""

from __future__ import annotations

import hashlib
import json
import shutil
import struct
import zlib

import numpy as np
import pytest
import torch

from pipeline.control.design import design_controllers
from pipeline.control.model import GrayBoxControlModel
from pipeline.control.image import IMAGE_VERSION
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
    ref = evaluation_reference(STEPS, 0, 0.05, 5, (-0.4, 0.4), (-1.0, 1.0))
    vectors = {name: closed_loop_vectors(doc, model, ref, noise_std=(0.000886, 0.000886), seed=5,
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
    """The vectors' closed loop run again with the bundle's C built in double (controller and model step).
    The model's one step equals Python's to 1e-11; the loops only to the float32 measurements' floor: a
    state 1e-15 apart rounds an angle to the neighbouring float32 now and then, and the controllers'
    gains (the polynomial's coefficients reach 2e3) carry that ulp into the input — about 1e-5 of its
    range, under the float32 build's 1e-4 bound. (tests/test_control_ccontrol.py holds the same kernels
    to 1e-11 on the first 100 samples fed the same measurements.)"""
    errors = c_error(built[0], double=True)
    assert set(errors) == {"model", "polynomial", "lqi", "mpc", "image_polynomial", "image_lqi", "image_mpc"}
    assert errors["model"] <= 1e-11, errors
    assert max(v for k, v in errors.items() if k != "model") <= 1e-4, errors


def test_float32_model_and_every_controller_within_1e4(built):
    e = c_error(built[0])
    assert e["model"] <= 1e-6 and e["lqi"] <= 1e-4 and e["polynomial"] <= 1e-4, e
    assert e["mpc"] <= 1e-4 and e["image_mpc"] <= 1e-4, e  # the real-time iteration (design.mpc.max_iter 1)


def test_the_float32_mpc_run_to_convergence_is_measured_not_hidden(built, tmp_path):
    """The same bundle with its MPC run for up to 20 DDP iterations (the float32 and the double solver
    stop after different iterations): its error is measured as it is — above the real-time iteration's
    and still finite, a broken float build would give inf or nan."""
    from pipeline.deploy.release import model_points

    model = GrayBoxControlModel(substeps=2)
    doc = dict(design_controllers(model, DesignParams(), "gray_box")["mpc"], max_iter=20)
    ref = evaluation_reference(STEPS, 0, 0.05, 5, (-0.4, 0.4), (-1.0, 1.0))
    vectors = {"mpc": closed_loop_vectors(doc, model, ref, noise_std=(0.000886, 0.000886), seed=5,
                                          u_low=(-1.0, -1.0), u_high=(1.0, 1.0))}
    build_bundle(tmp_path, model=model, designs={"mpc": doc}, refused={}, source="gray_box", torch_model=_twin(),
                 vectors=vectors, model_points=model_points(model, 16, 5, doc["operating_points"]),
                 metrics={"control": {}}, lock={}, names={"ts": 0.05, "state_names": list(model.state_names)},
                 plant="ce150", root=tmp_path)
    e = c_error(tmp_path)
    assert np.isfinite(e["mpc"]) and e["mpc"] < 2e-2 and e["mpc"] > c_error(built[0])["mpc"], e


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


# ---------------------------------------------------------------------------------------------------
# The controller image: what `rigtwin deploy` uploads and the device's loader checks (docs/deploy.md)

TYPES = {1: "<i4", 2: "<f4", 3: "<f8"}


def _parse(blob: bytes):
    """(header fields, [(name, type, values)]) of an image, by docs/deploy.md's layout."""
    head = struct.unpack_from("<4sHBBII16s32sHH", blob)
    at, recs = 68, []
    for _ in range(head[8]):
        n = blob[at]
        name = blob[at + 1:at + 1 + n].decode()
        typ, count = struct.unpack_from("<BI", blob, at + 1 + n)
        vals = np.frombuffer(blob, TYPES[typ], count, at + 6 + n).copy()
        recs.append((name, typ, vals))
        at += 6 + n + np.dtype(TYPES[typ]).itemsize * count
    assert at == len(blob) - 4
    return head, recs


def _craft(recs, *, magic=b"RTCI", version=3, controller=2, model=2, ts_us=50_000, flags=0, plant=b"ce150"):
    """An image from records, written from docs/deploy.md's layout (not by pipeline.control.image)."""
    body = b"".join(struct.pack("<B", len(n)) + n.encode() + struct.pack("<BI", t, len(v))
                    + np.asarray(v, TYPES[t]).tobytes() for n, t, v in recs)
    blob = struct.pack("<4sHBBII16s32sHH", magic, version, controller, model, ts_us, flags, plant,
                       hashlib.sha256(body).digest(), len(recs), 0) + body
    return blob + struct.pack("<I", zlib.crc32(blob))


def _overrun(recs):
    """An image whose last record claims one value more than the image holds (CRC recomputed)."""
    blob = bytearray(_craft(recs + [("zz", 2, [1.0])])[:-4])
    struct.pack_into("<I", blob, len(blob) - 8, 2)  # name_len, "zz", type, count, 1 value: the count
    return bytes(blob) + struct.pack("<I", zlib.crc32(bytes(blob)))


@pytest.fixture(scope="module")
def images(built):
    from pipeline.control.image import build_image

    out, manifest, _, _ = built
    docs = {name: json.loads((out / "tables" / f"{name}.json").read_text()) for name in manifest["controllers"]}
    return {name: build_image(doc, GrayBoxControlModel(substeps=2)) for name, doc in docs.items()}


def test_the_images_follow_the_documented_layout_and_are_the_bundles(built, images):
    out, manifest, _, _ = built
    for name, blob in images.items():
        head, recs = _parse(blob)
        assert head[0] == b"RTCI" and head[1] == IMAGE_VERSION and head[4] == 50_000 and head[6].rstrip(b"\0") == b"ce150"
        assert _craft(recs, controller=head[2], model=head[3]) == blob  # the layout, byte for byte
        assert (out / manifest["images"][name]["file"]).read_bytes() == blob  # deterministic: the bundle's bytes
        assert manifest["images"][name]["digest"] == head[7].hex()
    assert {r[0] for r in _parse(images["lqi"])[1]} >= {"gray.a1", "lqi.K", "ekf.q_var", "ekf.x_start"}
    types = {name: t for name, t, _ in _parse(images["polynomial"])[1]}
    assert types["poly.q"] == 3 and types["poly.n_coef"] == 1  # the polynomial's tables in float64


def test_the_loaded_images_run_what_the_generated_c_runs(built):
    e = c_error(built[0])
    for name in ("polynomial", "lqi", "mpc"):  # the same float32 numbers through the same kernels
        assert e[f"image_{name}"] == e[name], e


LQI_CASES = [
    ("length", lambda h, r: _craft(r)[:60], "length: refused by the device's loader: truncated"),
    ("crc", lambda h, r: (lambda b: b[:100] + bytes([b[100] ^ 1]) + b[101:])(_craft(r)), "crc32: .*CRC-32 mismatch"),
    ("magic", lambda h, r: _craft(r, magic=b"RTCX"), "magic: .*not a controller image"),
    ("version", lambda h, r: _craft(r, version=IMAGE_VERSION + 1), "version: .*another image version"),
    ("plant", lambda h, r: _craft(r, plant=b"hover"), "plant: .*built for another plant"),
    ("ts", lambda h, r: _craft(r, ts_us=10_000), "ts_us: .*built for another sample period"),
    ("controller", lambda h, r: _craft(r, controller=9), "controller: .*unknown controller or model"),
    ("missing", lambda h, r: _craft([x for x in r if x[0] != "ekf.q_var"]), "ekf.q_var: .*missing field"),
    ("count", lambda h, r: _craft([(n, t, v[:-1] if n == "lqi.K" else v) for n, t, v in r]),
     "lqi.K: .*wrong number of values"),
    ("index", lambda h, r: _craft([(n, t, np.full_like(v, 9) if n == "lqi.out_idx" else v) for n, t, v in r]),
     "lqi.out_idx: .*out of range"),
    ("nan", lambda h, r: _craft([(n, t, np.full_like(v, np.nan) if n == "ekf.r_var" else v) for n, t, v in r]),
     "ekf.r_var: .*out of range"),
    ("grid", lambda h, r: _craft([(n, t, v[::-1] if n == "lqi.grid" else v) for n, t, v in r]), "lqi.grid: .*out of range"),
    ("unknown", lambda h, r: _craft(r + [("lqi.extra", 2, [1.0])]), "lqi.extra: .*malformed record"),
    ("duplicate", lambda h, r: _craft(r + [r[0]]), "records: .*malformed record"),
    ("overrun", lambda h, r: _overrun(r), "records: .*runs past the end"),
]


@pytest.mark.parametrize("case, make, match", LQI_CASES, ids=[c[0] for c in LQI_CASES])
def test_the_loader_refuses_a_bad_image_naming_the_field(images, case, make, match):
    from pipeline.control.image import CImage, ImageError

    head, recs = _parse(images["lqi"])
    loader = CImage()
    loader.load(images["lqi"])
    with pytest.raises(ImageError, match=match):
        loader.load(make(head, recs))
    with pytest.raises(ImageError, match="no image is loaded"):  # a refused image leaves nothing to run
        loader.step([0.0, 0.0], [0.0, 0.0])


def test_an_mpc_image_carries_its_offset_free_integral(images):
    """The MPC's image holds mpc.integral = 1 with ki and ts (docs/deploy.md): without ki the loader
    refuses it naming the field; with integral 0 (and neither) it loads the uncorrected MPC: the
    same inputs while the measured outputs equal the reference, others once an error integrates."""
    from pipeline.control.image import CImage, ImageError

    head, recs = _parse(images["mpc"])
    fields = {n: v for n, _, v in recs}
    assert int(fields["mpc.integral"][0]) == 1 and float(fields["mpc.ki"][0]) == pytest.approx(DesignParams().mpc.ki[0])
    loader = CImage()
    with pytest.raises(ImageError, match="mpc.ki: .*missing field"):
        loader.load(_craft([r for r in recs if r[0] != "mpc.ki"], controller=3))
    plain = _craft([(n, t, [0] if n == "mpc.integral" else v) for n, t, v in recs if n not in ("mpc.ki", "mpc.ts")],
                   controller=3)
    runs = {}
    for case, y in (("tracked", [0.1, 0.0]), ("offset", [0.0, 0.0])):  # measured; the reference is (0.1, 0)
        Y, REF = np.tile([y], (40, 1)), np.tile([[0.1, 0.0]], (40, 1))
        for name, blob in (("ki", images["mpc"]), ("plain", plain)):
            loader.load(blob)
            runs[case, name] = loader.run(Y, REF)
    # no error, nothing integrated: the same inputs to the bit; an error integrates and moves them
    np.testing.assert_array_equal(runs["tracked", "ki"], runs["tracked", "plain"])
    assert np.abs(runs["offset", "ki"] - runs["offset", "plain"]).max() > 1e-3


def test_an_image_needs_finite_tables():
    from pipeline.control.image import ImageError, build_image

    model = GrayBoxControlModel(substeps=2)
    docs = design_controllers(model, DesignParams(), "gray_box")
    doc = json.loads(json.dumps(docs["lqi"]))
    doc["points"][0]["K"][0][0] = float("inf")
    with pytest.raises(ImageError, match=r"image: lqi\.K: expected finite float32 values"):
        build_image(doc, model)


# ---------------------------------------------------------------------------------------------------
# Deploying to the (virtual) rig: upload, read-back, the controller onboard, interrupted uploads

@pytest.fixture
def rig_port(tmp_path):
    from pipeline.rig.process import sim_rig

    with sim_rig(0, None, speed=0.0, link_dir=tmp_path) as port:
        yield port


def _thresholds():
    from pipeline.deploy.params import DeployParams

    return DeployParams().thresholds


@pytest.mark.slow
def test_deploy_runs_the_image_onboard_bit_for_bit_and_the_recording_says_so(built, images, rig_port, tmp_path):
    from pipeline.control.closed_loop import make_controller
    from pipeline.control.image import CImage
    from pipeline.deploy.to_rig import deploy_to_rig
    from pipeline.logs.reader import read_log
    from pipeline.rig.hostloop import run_host_loop
    from pipeline.rig.upload import query

    assert query(rig_port).loaded == 0
    # the test bundle carries no control figures: below the thresholds, refused before anything is sent
    with pytest.raises(BundleError, match=r"lqi: the figures it was accepted on miss the thresholds \(no "
                                          r"rig_graybox_design figures in the manifest\); --force"):
        deploy_to_rig(built[0], rig_port, thresholds=_thresholds(), controller="lqi")
    assert query(rig_port).loaded == 0
    res = deploy_to_rig(built[0], rig_port, thresholds=_thresholds(), controller="lqi", force=True)
    st = query(rig_port)
    assert res.forced and st.loaded == 1 and st.label == "lqi" and st.flags & 1
    assert st.digest.hex() == res.digest == built[1]["images"]["lqi"]["digest"]
    ref = evaluation_reference(300, 20, 0.05, 3, (-0.3, 0.4), (-0.8, 0.8))
    run = run_host_loop(rig_port, None, ref, tmp_path / "deployed.mcap", ts=0.05, install_signals=False)
    assert run.deployed == {"controller": "lqi", "digest": res.digest, "bytes": str(res.bytes),
                            "crc32": f"{st.crc32:#010x}", "forced": "true"}
    assert np.ptp(run.y[:, 0]) > 0.05 and np.ptp(run.u[:, 0]) > 0.05  # it flew
    # the device applied the float32 C's output of sample k from k + 1: the same bits
    loader = CImage()
    loader.load(images["lqi"])
    doc = json.loads((built[0] / "tables" / "lqi.json").read_text())
    lo, hi = np.asarray(doc["u_low"]), np.asarray(doc["u_high"])
    assert np.array_equal(run.u[1:], np.clip(loader.run(run.y, ref)[:-1], lo, hi).astype(np.float32))
    # and that is the Python controller on the same measurements, to float32
    py = make_controller(doc, GrayBoxControlModel(substeps=2))
    want = np.array([py(y, r) for y, r in zip(run.y, ref)])
    assert np.max(np.abs(run.u[1:] - want[:-1])) <= 1e-4 * np.max(np.abs(want))
    meta = dict(read_log(tmp_path / "deployed.mcap").metadata)
    assert meta["deployed"]["digest"] == res.digest and meta["deployed"]["forced"] == "true"
    assert meta["experiment"]["mode"] == "deployed"


KILLED_HOST = """
import sys, zlib
from pipeline.rig import protocol as p
from pipeline.rig.upload import _open
session = _open(sys.argv[1], 921600)
blob = open(sys.argv[2], "rb").read()
session.request(p.ParamBegin(upload_id=77, kind=1, total_len=len(blob), crc32=zlib.crc32(blob)), "begin")
for i in range(3):
    session.request(p.ParamChunk(upload_id=77, offset=512 * i, data=blob[512 * i:512 * (i + 1)]), "chunk")
print("sent 3 chunks", flush=True)
sys.stdin.read()  # hold the port until killed
"""


@pytest.mark.slow
def test_an_upload_killed_mid_way_leaves_the_previous_controller_and_a_retry_succeeds(built, images, rig_port,
                                                                                      tmp_path):
    import os
    import signal
    import subprocess
    import sys

    from pipeline.rig.hostloop import run_host_loop
    from pipeline.rig.upload import UploadError, query, upload

    upload(rig_port, images["lqi"])
    lqi = query(rig_port).digest
    mpc_file = tmp_path / "mpc.rtci"
    mpc_file.write_bytes(images["mpc"])
    assert len(images["mpc"]) > 3 * 512  # the kill lands inside the upload
    host = subprocess.Popen([sys.executable, "-c", KILLED_HOST, rig_port, str(mpc_file)], stdout=subprocess.PIPE,
                            stdin=subprocess.PIPE, text=True)
    assert host.stdout.readline().strip() == "sent 3 chunks"
    os.kill(host.pid, signal.SIGKILL)
    host.wait()
    st = query(rig_port)
    assert st.digest == lqi and st.label == "lqi"  # still the previous controller
    ref = evaluation_reference(60, 0, 0.05, 4, (-0.2, 0.2), (-0.5, 0.5))
    assert run_host_loop(rig_port, None, ref, tmp_path / "after.mcap", ts=0.05,
                         install_signals=False).deployed["controller"] == "lqi"
    # a refused image (another sample period) is named and changes nothing either
    head, recs = _parse(images["mpc"])
    with pytest.raises(UploadError, match=r"ts_us: refused by the device's loader: built for another sample "
                                          r"period.*keeps the parameters it ran before"):
        upload(rig_port, _craft(recs, controller=3, ts_us=10_000))
    assert query(rig_port).digest == lqi
    # the retry, through the command line
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "deploy", str(built[0]), "--port", rig_port,
                        "--controller", "mpc", "--force"], capture_output=True, text=True, timeout=300,
                       cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert "deployed mpc" in r.stdout and "the device reports the same digest (forced)" in r.stdout
    n_chunks = -(-len((built[0] / "images" / "mpc.rtci").read_bytes()) // 512)  # the protocol's 512-byte chunks
    assert f"uploading: chunk {n_chunks}/{n_chunks}" in r.stderr and "--force past the thresholds" in r.stderr
    assert query(rig_port).digest.hex() == built[1]["images"]["mpc"]["digest"]


@pytest.mark.slow
def test_mode_4_without_an_image_and_a_controller_the_bundle_does_not_ship_are_refused(built, rig_port, tmp_path):
    import subprocess
    import sys

    from pipeline.rig.hostloop import run_host_loop
    from pipeline.rig.logger import LoggerError

    ref = evaluation_reference(40, 0, 0.05, 4, (-0.2, 0.2), (-0.5, 0.5))
    with pytest.raises(LoggerError, match="no controller image is active on the device: upload one with rigtwin "
                                          "deploy"):
        run_host_loop(rig_port, None, ref, tmp_path / "none.mcap", ts=0.05, install_signals=False)
    assert not (tmp_path / "none.mcap").exists()
    b = _copy(built, tmp_path)
    img = b / "images" / "lqi.rtci"
    good = img.read_bytes()
    img.write_bytes(good[:-1] + bytes([good[-1] ^ 1]))  # a tampered image: refused before any upload, naming it
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "deploy", str(b), "--port", rig_port, "--force"],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 2 and "images/lqi.rtci: sha256: expected" in r.stderr and "Traceback" not in r.stderr
    img.write_bytes(good)
    m = json.loads((b / "manifest.json").read_text())
    m["controllers"], m["refused"] = ["lqi"], {"mpc": "float32 C within 0.001 of Python"}
    (b / "manifest.json").write_text(json.dumps(m))
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "deploy", str(b), "--port", rig_port, "-c", "mpc"],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr
    assert "controller 'mpc': expected one the bundle ships, ['lqi'] (not shipped: float32 C within 0.001" in r.stderr


@pytest.mark.slow
def test_a_cable_pulled_mid_upload_is_one_error_the_device_keeps_its_controller_and_a_retry_succeeds(images,
                                                                                                     tmp_path):
    import os
    import time

    from pipeline.rig.process import sim_rig
    from pipeline.rig.upload import UploadError, query, upload

    # the sim-rig pulls its cable after acknowledging the 3rd chunk of an upload (the 4th of the session:
    # the first upload, of the LQI's 4 chunks, is the 1st..4th; so: the 1st chunk of the MPC's upload)
    with sim_rig(0, None, speed=0.0, link_dir=tmp_path, extra=["--drop-after-chunks", "5",
                                                                  "--drop-pause", "1.0"]) as port:
        link = os.lstat(port)
        first = (link.st_ino, link.st_ctime_ns)  # the symlink sim-rig re-creates when the cable is back
        upload(port, images["lqi"])
        lqi = query(port).digest
        with pytest.raises(UploadError, match=r"the upload was interrupted|no acknowledgement for chunk 2"):
            upload(port, images["mpc"])
        deadline = time.monotonic() + 30
        while not (os.path.lexists(port) and (os.lstat(port).st_ino, os.lstat(port).st_ctime_ns) != first):
            assert time.monotonic() < deadline, "the sim-rig's port did not come back"  # waits for the new link
            time.sleep(0.05)
        assert query(port).digest == lqi  # the previous controller
        res = upload(port, images["mpc"])
        assert res.label == "mpc" and query(port).digest.hex() == res.digest
