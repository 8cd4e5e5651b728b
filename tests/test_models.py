"""Model families (pipeline.models): shapes, parameter counts against the seeds, save/load round
trips, ONNX export vs torch, autograd vs finite-difference Jacobians, the rnn_ff physics vs
CE150Nominal, and config errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from pipeline.errors import RigtwinError
from pipeline.models import (
    FAMILIES, MNNModel, ModelError, NARXModel, NNSSModel, RNNFFModel, RNNModel, build_model,
    export_onnx, load_model, model_info, save_model,
)
from pipeline.plants.ce150 import CE150Nominal, CE150Params

# Small structures keep the suite fast; the defaults are covered by the count tests.
CASES = {
    "nnss": lambda: NNSSModel(hidden=[16]),
    "nnss_inc_tanh_3l": lambda: NNSSModel(hidden=[12, 8, 6], activation="tanh", increments=True,
                                          integration="explicit"),
    "narx": lambda: NARXModel(),
    "mnn": lambda: MNNModel(),
    "rnn_ff": lambda: RNNFFModel(hidden=[8], velocity_limits={"dpsi": 5.0}),
    "rnn_ff_sub": lambda: RNNFFModel(hidden=[8, 8], substeps=3),
    "gru": lambda: RNNModel(cell="gru", hidden=8),
    "lstm": lambda: RNNModel(cell="lstm", hidden=8),
}


def _make(name: str, dtype=torch.float32) -> torch.nn.Module:
    torch.manual_seed(0)
    m = CASES[name]().to(dtype)
    if isinstance(m, RNNFFModel):  # make the residual non-zero so that it is exercised
        with torch.no_grad():
            for p in m.residual.parameters():
                p.normal_(0, 0.1)
    if isinstance(m, MNNModel):
        with torch.no_grad():
            m.beta_out.normal_(0, 0.3)
    return m


def _inputs(m, B: int = 4, H: int = 0, dtype=torch.float32, seed: int = 1):
    g = torch.Generator().manual_seed(seed)
    x = (torch.randn(B, m.nx, generator=g) * 0.3).to(dtype)
    u = (torch.rand(B, m.nu, generator=g) * 1.6 - 0.8).to(dtype)  # inside the saturation
    if H:
        return x, (torch.rand(B, H, m.nu, generator=g) * 1.6 - 0.8).to(dtype)
    return x, u


@pytest.mark.parametrize("name", list(CASES))
def test_step_and_simulate_shapes(name):
    m = _make(name)
    x, u = _inputs(m, B=5)
    assert m.step(x, u).shape == (5, m.nx)
    x0, useq = _inputs(m, B=5, H=7)
    traj = m.simulate(x0, useq)
    assert traj.shape == (5, 7, m.nx)
    # row 0 is x(1) = step(x0, u(0)); row 1 is the model fed its own prediction
    assert torch.allclose(traj[:, 0], m.step(x0, useq[:, 0]))
    assert torch.allclose(traj[:, 1], m.step(traj[:, 0], useq[:, 1]))
    assert m.observe(traj).shape == (5, 7, len(m.output_names))
    with pytest.raises(ModelError, match=r"x: expected shape \(B, %d\)" % m.nx):
        m.step(x[:, :-1], u)


def test_every_family_has_a_case():
    assert {type(CASES[n]()).family for n in CASES} == set(FAMILIES)


def test_narx_counts_seed_001():
    # Seed 001 Table 1: 11 = 1 input + 2 past inputs + 4 past values of 2 outputs, 20 hidden,
    # 2 outputs. Table 2: 260 weights = 11x20 + 20x2 (biases not counted); with 20 + 2 biases: 282.
    m = NARXModel()
    assert m.n_features == 11 and m.nx == 4 * 2 + 2
    c = m.parameter_counts()
    assert c["connection_weights"] == 260
    assert c["biases"] == 22
    assert c["trainable"] == 282


def test_mnn_counts_seed_001():
    # Seed 001 Table 2: 117 for the 3-10-2 MNN with 2 output memory neurons:
    # (3+3)x10 + (10+10)x2 = 100 connection weights + 3 + 10 + 2x2 = 17 memory coefficients.
    m = MNNModel()
    c = m.parameter_counts()
    assert (c["connection_weights"], c["memory_coefficients"]) == (100, 17)
    assert c["weights_seed_convention"] == 117
    # not in the seed's count: 2x2 output-memory weights beta, 10 + 2 biases
    assert c["output_memory_weights"] == 4 and c["biases"] == 12
    assert c["trainable"] == 117 + 4 + 12
    # memory coefficients stay in (0, 1)
    with torch.no_grad():
        m.alpha_h.fill_(50.0)
    assert torch.all(torch.sigmoid(m.alpha_h) <= 1)


def test_nnss_counts_seed_000_default():
    # Seed 000 3.2: 1 hidden layer, 132 sigmoid neurons. Net inputs: omega_m, sin psi, cos psi,
    # dpsi, omega_t, dphi, u_m, u_t = 8 (phi is integrated, not a net input); outputs: the 5
    # states but phi. Weights 8x132 + 132x5 = 1716, biases 132 + 5 = 137, total 1853.
    m = NNSSModel()
    c = m.parameter_counts()
    assert c["layers"] == [8, 132, 5]
    assert (c["connection_weights"], c["biases"], c["trainable"]) == (1716, 137, 1853)
    assert m.structure()["activation"] == "sigmoid"
    # Without integrated states: 9 -> 132 -> 6: 9x132 + 132x6 = 1980 weights, 138 biases.
    c = NNSSModel(integrated={}).parameter_counts()
    assert c["layers"] == [9, 132, 6] and (c["connection_weights"], c["biases"]) == (1980, 138)
    # 3 layers 36-24-12 (Table 1 ranges): 8x36 + 36x24 + 24x12 + 12x5 = 1500, 36+24+12+5 = 77
    c = NNSSModel(hidden=[36, 24, 12], activation="tanh").parameter_counts()
    assert (c["connection_weights"], c["biases"]) == (1500, 77)


def test_nnss_phi_integration_and_increments():
    m = _make("nnss").double()
    x, u = _inputs(m, dtype=torch.float64)
    xn = m.step(x, u)
    assert torch.allclose(xn[:, 5], x[:, 5] + m.ts * 0.5 * (x[:, 4] + xn[:, 4]))
    m2 = NNSSModel(hidden=[16], increments=True, integration="explicit").double()
    with torch.no_grad():
        for p in m2.net[-1].parameters():
            p.zero_()  # net output 0 -> increments 0 -> states kept
    xn2 = m2.step(x, u)
    assert torch.allclose(xn2[:, :5], x[:, :5])
    assert torch.allclose(xn2[:, 5], x[:, 5] + m2.ts * xn2[:, 4])


def test_nnss_psi_integrated_and_phi_seen():
    """train.integrated {phi: dphi, psi: dpsi}, blind []: psi is the integral of dpsi (so a steady
    state with dpsi = 0 holds psi exactly), and the net sees both angles (phi for the cable torque)."""
    torch.manual_seed(3)
    m = NNSSModel(hidden=[16], integrated={"phi": "dphi", "psi": "dpsi"}, blind=[]).double()
    assert m.parameter_counts()["layers"] == [9, 16, 6]  # omega_m, sin/cos psi, dpsi, omega_t, dphi, phi, u
    x, u = _inputs(m, dtype=torch.float64)
    xn = m.step(x, u)
    for i, iv in ((1, 2), (5, 4)):
        assert torch.allclose(xn[:, i], x[:, i] + m.ts * 0.5 * (x[:, iv] + xn[:, iv]), rtol=0, atol=1e-15)
    x2 = x.clone()
    x2[:, 5] += 0.5
    assert (m.step(x2, u)[:, 4] - xn[:, 4]).abs().max() > 1e-6  # phi reaches the net
    d = NNSSModel(hidden=[16]).double()  # the seed's: phi integrated and unseen
    assert d.blind == ("phi",) and d.parameter_counts()["layers"] == [8, 16, 5]
    with pytest.raises(RigtwinError, match="blind: state 'dpsi' is not integrated"):
        NNSSModel(blind=["dpsi"])


def test_a_model_s_input_delay_is_saved_and_checked(tmp_path):
    m = _make("nnss")
    assert "input_delay" not in m.config()  # 0: config.json as before
    m.input_delay = 2
    save_model(m, tmp_path / "model")
    assert load_model(tmp_path / "model").input_delay == 2 and model_info(tmp_path / "model")["input_delay"] == 2
    cfg = json.loads((tmp_path / "model" / "config.json").read_text())
    cfg["input_delay"] = -1
    (tmp_path / "model" / "config.json").write_text(json.dumps(cfg))
    with pytest.raises(RigtwinError, match=r"config.json: .*input_delay: expected an int >= 0 \(samples\), got -1"):
        load_model(tmp_path / "model")


def test_nnss_normalisation_is_inside():
    m = _make("nnss").double()
    x, u = _inputs(m, dtype=torch.float64)
    ref = m.step(x, u)
    # scaling the physical units of the outputs by the normaliser scales the outputs
    m.set_normalisation("outputs", [0.0] * 5, [2.0] * 5)
    assert torch.allclose(m.step(x, u)[:, :5], 2 * ref[:, :5])
    assert m.config()["normalisation"]["outputs"]["std"] == [2.0] * 5


def test_narx_delay_lines():
    m = _make("narx")
    B = 3
    y_past = torch.randn(B, 6, 2)
    u_past = torch.randn(B, 5, 1)
    x = m.delay_state(y_past, u_past)
    assert torch.equal(m.observe(x), y_past[:, -1])
    assert m.state_names[:4] == ("q[k]", "theta[k]", "q[k-1]", "theta[k-1]")
    assert m.state_names[-2:] == ("D_beta[k-1]", "D_beta[k-2]")
    u = torch.randn(B, 1)
    xn = m.step(x, u)
    assert torch.equal(xn[:, 2:8], x[:, 0:6])    # y lines shift by one
    assert torch.equal(xn[:, 8:9], u)            # u(k) enters the input line
    assert torch.equal(xn[:, 9:10], x[:, 8:9])


@pytest.mark.parametrize("name", list(CASES))
def test_save_load_identical(tmp_path, name):
    m = _make(name)
    if isinstance(m, NNSSModel):
        m.set_normalisation("inputs", list(np.linspace(-1, 1, m.n_features)), [0.5] * m.n_features)
    save_model(m, tmp_path / "model", metrics={"val_loss": 0.1})
    assert sorted(p.name for p in (tmp_path / "model").iterdir()) == ["config.json", "metrics.json", "weights.safetensors"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporaries left
    m2 = load_model(tmp_path / "model")
    assert type(m2) is type(m) and m2.config() == json.loads(json.dumps(m.config()))
    x0, useq = _inputs(m, H=5)
    with torch.no_grad():
        assert torch.equal(m2.simulate(x0, useq), m.simulate(x0, useq))
    # overwrite in place
    save_model(m2, tmp_path / "model")
    assert load_model(tmp_path / "model").config() == m2.config()


def test_weights_header_has_one_order(tmp_path):
    """safetensors' own writer orders ``__metadata__`` by a randomly seeded hash map (so two saves
    of one model could differ in bytes, and DVC's hash of models/ with them): the saved header is
    canonical: metadata keys sorted, tensors by offset, loadable, data untouched."""
    import struct

    from safetensors.torch import load_file
    from safetensors.torch import save as safetensors_bytes

    from pipeline.models.io import canonical_safetensors

    state = {"b": torch.arange(3.0), "a": torch.ones(2, 2)}
    shuffled = safetensors_bytes(state, metadata={"z": "1", "a": "2", "m": "3"})
    canon = canonical_safetensors(shuffled)
    n = struct.unpack_from("<Q", canon)[0]
    header = json.loads(canon[8:8 + n])
    assert list(header) == ["__metadata__", *sorted((k for k in header if k != "__metadata__"),
                                                    key=lambda k: header[k]["data_offsets"])]
    assert list(header["__metadata__"]) == ["a", "m", "z"] and (8 + n) % 8 == 0
    assert canon[8 + n:] == shuffled[8 + struct.unpack_from("<Q", shuffled)[0]:]
    assert canonical_safetensors(canon) == canon
    path = tmp_path / "w.safetensors"
    path.write_bytes(canon)
    loaded = load_file(str(path))
    assert all(torch.equal(loaded[k], v) for k, v in state.items())
    m = NARXModel(names={"inputs": ["u_m"], "outputs": ["psi", "phi"]}, ts=0.05)
    save_model(m, tmp_path / "narx")
    blob = (tmp_path / "narx" / "weights.safetensors").read_bytes()
    assert canonical_safetensors(blob) == blob


def test_model_info(tmp_path):
    m = NARXModel(names={"inputs": ["u_m"], "outputs": ["psi", "phi"]}, ts=0.05)
    save_model(m, tmp_path / "narx")
    info = model_info(tmp_path / "narx")
    assert info["family"] == "narx" and info["parameters"] == 282 and info["ts"] == 0.05
    assert info["inputs"] == ["u_m"] and info["outputs"] == ["psi", "phi"]
    assert info["states"][0] == "psi[k]" and len(info["states"]) == 10
    json.dumps(info)


@pytest.mark.parametrize("name", ["nnss", "narx", "mnn", "rnn_ff", "gru", "lstm"])
def test_onnx_matches_torch(tmp_path, name):
    ort = pytest.importorskip("onnxruntime")
    m = _make(name)
    path = export_onnx(m, tmp_path / f"{name}.onnx")
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    x, u = _inputs(m, B=7, seed=5)  # another batch size than the export's
    got = sess.run(["x_next"], {"x": x.numpy(), "u": u.numpy()})[0]
    with torch.no_grad():
        ref = m.step(x, u).numpy()
    np.testing.assert_allclose(got, ref, atol=1e-5, rtol=0)


def test_onnx_export_leaves_model_alone(tmp_path):
    m = _make("narx", torch.float64).train()
    export_onnx(m, tmp_path / "m.onnx")
    assert m.net[0].weight.dtype == torch.float64 and m.training


@pytest.mark.parametrize("name", list(CASES))
def test_jacobians_match_finite_differences(name):
    m = _make(name, torch.float64)
    x, u = _inputs(m, B=2, dtype=torch.float64)
    A, Bm = m.jacobians(x, u)
    assert A.shape == (2, m.nx, m.nx) and Bm.shape == (2, m.nx, m.nu)
    eps = 1e-6
    with torch.no_grad():
        for j in range(m.nx):
            d = torch.zeros_like(x)
            d[:, j] = eps
            fd = (m.step(x + d, u) - m.step(x - d, u)) / (2 * eps)
            torch.testing.assert_close(A[:, :, j], fd, atol=1e-6, rtol=1e-6)
        for j in range(m.nu):
            d = torch.zeros_like(u)
            d[:, j] = eps
            fd = (m.step(x, u + d) - m.step(x, u - d)) / (2 * eps)
            torch.testing.assert_close(Bm[:, :, j], fd, atol=1e-6, rtol=1e-6)


def test_rnn_ff_physics_equals_ce150_nominal():
    params = {"k_c": 0.002, "K_gy": 0.02}  # non-default values too, so every term is exercised
    m = RNNFFModel(params=params).double()
    plant = CE150Nominal(CE150Params(k_c=0.002, K_gy=0.02))
    rng = np.random.default_rng(0)
    x = rng.normal(0, 0.5, (64, 6))
    u = rng.uniform(-1.3, 1.3, (64, 2))  # beyond +-1: saturation on both sides
    got = m.physics_derivatives(torch.from_numpy(x), torch.from_numpy(u)).detach().numpy()
    np.testing.assert_allclose(got, plant.derivatives(x, u), rtol=1e-12, atol=1e-12)
    assert torch.equal(m.gains.detach(), torch.ones(15, dtype=torch.float64))


def test_rnn_ff_starts_as_physics_with_semi_implicit_step():
    m = RNNFFModel(velocity_limits={"dphi": 0.1}).double()  # residual's last layer is zero at init
    x = torch.tensor([[0.3, 0.1, 0.2, -0.2, 0.05, 0.4]], dtype=torch.float64)
    u = torch.tensor([[0.6, -0.4]], dtype=torch.float64)
    d = m.physics_derivatives(x, u)
    xn = m.step(x, u)
    ts = m.ts
    dpsi_n = x[0, 2] + ts * d[0, 2]
    dphi_n = (x[0, 4] + ts * d[0, 4]).clamp(-0.1, 0.1)
    assert torch.allclose(xn[0, 2], dpsi_n) and torch.allclose(xn[0, 4], dphi_n)
    assert torch.allclose(xn[0, 1], x[0, 1] + ts * 0.5 * (x[0, 2] + dpsi_n))
    assert torch.allclose(xn[0, 5], x[0, 5] + ts * 0.5 * (x[0, 4] + dphi_n))
    assert torch.allclose(xn[0, 0], x[0, 0] + ts * d[0, 0])


def test_rnn_encode_and_simulate_from_physical_state():
    m = _make("lstm")
    p0 = torch.randn(3, 6) * 0.2
    useq = torch.rand(3, 4, 2)
    assert torch.equal(m.simulate(p0, useq), m.simulate(m.encode(p0), useq))
    assert m.nx == 6 + 8 + 8 and m.state_names[6] == "h0" and m.state_names[-1] == "c7"


def test_mnn_initial_state_and_memory():
    m = _make("mnn")
    y0, u0 = torch.randn(2, 2), torch.randn(2, 1)
    x0 = m.initial_state(y0, u0)
    assert x0.shape == (2, m.nx) and torch.equal(m.observe(x0), y0)
    traj = m.simulate(x0, torch.randn(2, 6, 1))
    assert traj.shape == (2, 6, 19)


# -- errors -----------------------------------------------------------------------------------


def test_model_error_hierarchy():
    assert issubclass(ModelError, RigtwinError) and issubclass(ModelError, ValueError)


def test_unknown_family_in_file_names_file(tmp_path):
    save_model(NARXModel(), tmp_path / "m")
    cfg_path = tmp_path / "m" / "config.json"
    cfg = json.loads(cfg_path.read_text())
    cfg["family"] = "transformer"
    cfg_path.write_text(json.dumps(cfg))
    with pytest.raises(ModelError, match=r"config\.json: unknown family 'transformer'"):
        load_model(tmp_path / "m")
    with pytest.raises(ModelError, match=r"unknown family 'transformer'"):
        build_model({"family": "transformer"})


def test_unknown_keys_raise():
    cfg = NNSSModel(hidden=[4]).config()
    with pytest.raises(ModelError, match=r"unknown key 'colour'"):
        NNSSModel.from_config({**cfg, "colour": 1})
    with pytest.raises(ModelError, match=r"structure: unknown key 'hiden'"):
        build_model({**cfg, "structure": {**cfg["structure"], "hiden": [3]}})
    with pytest.raises(ModelError, match=r"normalisation: unknown key 'extra'"):
        build_model({**cfg, "normalisation": {**cfg["normalisation"], "extra": {}}})
    with pytest.raises(ModelError, match=r"names: unknown key 'units'"):
        build_model({**cfg, "names": {**cfg["names"], "units": []}})
    with pytest.raises(ModelError, match=r"activation: expected one of \['sigmoid', 'tanh'\], got 'relu'"):
        NNSSModel(activation="relu")
    with pytest.raises(ModelError, match=r"hidden: expected 1 to 3 layer sizes"):
        NNSSModel(hidden=[4, 4, 4, 4])
    with pytest.raises(ModelError, match=r"names.states: expected \['y\[k\]'"):
        NARXModel(names={"outputs": ["y"], "states": ["bogus"]})
    with pytest.raises(ModelError, match=r"params: unknown key 'mass'"):
        RNNFFModel(params={"mass": 1.0})


def test_corrupt_or_mismatched_weights(tmp_path):
    save_model(NARXModel(), tmp_path / "m")
    save_model(NARXModel(hidden=[5]), tmp_path / "other")
    (tmp_path / "other" / "config.json").replace(tmp_path / "m" / "config.json")
    with pytest.raises(ModelError, match=r"weights.safetensors: net\.0\.\w+: expected shape \(5"):
        load_model(tmp_path / "m")
    (tmp_path / "m" / "weights.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(ModelError, match=r"weights.safetensors: cannot read"):
        load_model(tmp_path / "m")
    with pytest.raises(ModelError, match=r"no model config"):
        load_model(tmp_path / "nothing")
