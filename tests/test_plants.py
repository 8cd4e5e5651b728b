"""CE 150 plant models: reference values, stops, RK4, parameter files, locks, the simulated rig.

Reference values are from docs/ce150_reference.md (sections 5.1-5.3, computed there from the
Humusoft model of section 2 rewritten in the TU Košice convention of section 4).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from pipeline.errors import ConfigError, RigtwinError
from pipeline.plants import (
    CE150Nominal,
    CE150Params,
    CE150Truth,
    CE150TruthParams,
    Plant,
    PlantError,
    TruthRig,
    dump_params,
    load_params,
    rk4_step,
)
from pipeline.plants.ce150 import PHI_STOP, PSI_STOP, STATE_NAMES, STATE_UNITS, TS

DEG = math.pi / 180.0


@pytest.fixture(scope="module")
def nominal() -> CE150Nominal:
    return CE150Nominal()


def quiet_truth(**over) -> CE150TruthParams:
    """Default truth without encoder noise (exact, reproducible readings)."""
    return dataclasses.replace(CE150TruthParams(), noise_counts_psi=0.0, noise_counts_phi=0.0, **over)


# -- signals and protocol --------------------------------------------------------------------


def test_signals_and_protocol():
    nominal, truth = CE150Nominal(), CE150Truth()
    assert isinstance(nominal, Plant) and isinstance(truth, Plant)
    assert [s.name for s in nominal.states] == ["omega_m", "psi", "dpsi", "omega_t", "dphi", "phi"]
    assert [s.unit for s in nominal.states] == ["MU", "rad", "rad/s", "MU", "rad/s", "rad"]
    assert STATE_UNITS == {"omega_m": "MU", "psi": "rad", "dpsi": "rad/s", "omega_t": "MU", "dphi": "rad/s", "phi": "rad"}
    assert tuple(STATE_UNITS) == STATE_NAMES == tuple(s.name for s in nominal.states)
    assert [s.name for s in truth.states] == [
        "omega_1", "domega_1", "omega_2", "domega_2", "z", "psi", "dpsi", "phi", "dphi",
    ]
    for plant in (nominal, truth):
        assert [(s.name, s.unit, s.low, s.high) for s in plant.inputs] == [
            ("u_m", "MU", -1.0, 1.0), ("u_t", "MU", -1.0, 1.0),
        ]
        assert [s.name for s in plant.outputs] == ["psi", "phi"]
    assert nominal.outputs[0].high == pytest.approx(45 * DEG)
    assert nominal.outputs[1].high == pytest.approx(130 * DEG)
    assert TS == 0.05


# -- ce150_reference.md 5.1: equilibria -----------------------------------------------------------------

# (Psi_TUKE [deg], u_M*, u_T*) — ce150_reference.md 5.1 table (JurCag dataset agrees at -45 and 0 deg).
EQUILIBRIA = [(0.0, 0.5610, 0.0299), (-45.0, 0.4652, 0.0249), (-30.0, 0.5192, 0.0277), (-15.0, 0.5507, 0.0294)]


@pytest.mark.parametrize("psi_deg, um, ut", EQUILIBRIA)
def test_equilibria_ce150_5_1(nominal, psi_deg, um, ut):
    x, u = nominal.equilibrium(psi_deg * DEG)
    assert u[0] == pytest.approx(um, abs=5e-4)
    assert u[1] == pytest.approx(ut, abs=5e-4)
    assert nominal.u_m_star(psi_deg * DEG) == pytest.approx(u[0])
    assert nominal.u_t_star(u[0]) == pytest.approx(u[1])
    np.testing.assert_allclose(nominal.derivatives(x, u), 0.0, atol=1e-12)  # a true steady state


def test_equilibrium_helpers_vectorised_and_checked(nominal):
    psi = np.array([e[0] for e in EQUILIBRIA]) * DEG
    np.testing.assert_allclose(nominal.u_m_star(psi), [e[1] for e in EQUILIBRIA], atol=5e-4)
    assert nominal.u_t_star(-0.5) == pytest.approx(-nominal.u_t_star(0.5))  # odd rotor law
    with pytest.raises(PlantError, match=r"psi: expected an angle in \[-0.7854, 0.7854\] rad, got 1.0"):
        nominal.equilibrium(1.0)


# -- ce150_reference.md 5.2: open loop ------------------------------------------------------------------


def test_open_loop_settles_at_minus_29_7_deg(nominal):
    # ce150_reference.md 5.2: u_M = 0.52, u_T = u_T*, from rest on the lower stop -> Psi = -29.7 deg.
    x = nominal.initial_state()
    u = np.array([0.52, nominal.u_t_star(0.52)])
    for _ in range(int(60 / TS)):
        x = nominal.step(x, u, TS)
    assert math.degrees(x[1]) == pytest.approx(-29.7, abs=0.1)
    assert abs(x[2]) < 1e-3


# -- ce150_reference.md 5.3: stability ------------------------------------------------------------------


def test_unstable_above_horizontal(nominal):
    # ce150_reference.md 5.3: at +5 deg, a 0.1 deg disturbance grows to ~7 deg after 5 s and reaches the
    # upper stop (+45 deg) after 10 s.
    x, u = nominal.equilibrium(5 * DEG)
    x[1] += 0.1 * DEG
    for _ in range(100):
        x = nominal.step(x, u, TS)
    assert math.degrees(x[1]) == pytest.approx(7.0, abs=0.5)
    for _ in range(100):
        x = nominal.step(x, u, TS)
    assert x[1] == pytest.approx(PSI_STOP, abs=1e-12)


@pytest.mark.parametrize("psi_deg, wn, zeta", [(-40, 2.37, 0.09), (-30, 2.09, 0.10), (-20, 1.73, 0.12), (-10, 1.23, 0.17)])
def test_linearised_elevation_mode(nominal, psi_deg, wn, zeta):
    # ce150_reference.md 5.3 table: omega_n = sqrt(tau_g |sin Psi| / I), zeta = B_psi / (2 I omega_n).
    x, u = nominal.equilibrium(psi_deg * DEG)
    A, _ = nominal.jacobians(x, u)
    ev = np.linalg.eigvals(A)
    pair = ev[np.abs(ev.imag) > 1e-9]
    assert len(pair) == 2
    assert abs(pair[0]) == pytest.approx(wn, abs=0.01)
    assert -pair[0].real / abs(pair[0]) == pytest.approx(zeta, abs=0.006)


def test_azimuth_time_constant(nominal):
    # ce150_reference.md 5.3: azimuth mechanical time constant I_phi / B_phi = 0.48 s.
    A, _ = nominal.jacobians(*nominal.equilibrium(0.0))
    assert -1.0 / A[4, 4] == pytest.approx(0.48, abs=0.005)


def test_jacobians_match_central_differences(nominal):
    rng = np.random.default_rng(3)
    for _ in range(5):
        x = np.array([rng.uniform(0.1, 0.9), rng.uniform(-0.7, 0.7), rng.normal(), rng.uniform(-0.5, 0.5), rng.normal(), rng.uniform(-2, 2)])
        u = rng.uniform(-0.9, 0.9, size=2)
        A, B = nominal.jacobians(x, u)
        h = 1e-6
        An = np.stack([(nominal.derivatives(x + h * e, u) - nominal.derivatives(x - h * e, u)) / (2 * h) for e in np.eye(6)], axis=-1)
        Bn = np.stack([(nominal.derivatives(x, u + h * e) - nominal.derivatives(x, u - h * e)) / (2 * h) for e in np.eye(2)], axis=-1)
        np.testing.assert_allclose(A, An, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(B, Bn, rtol=1e-6, atol=1e-6)
    # batched call equals the single calls
    X = np.stack([nominal.equilibrium(p)[0] for p in (-0.5, 0.0, 0.3)])
    U = X[:, [0, 3]]
    A, B = nominal.jacobians(X, U)
    assert A.shape == (3, 6, 6) and B.shape == (3, 6, 2)
    np.testing.assert_allclose(A[1], nominal.jacobians(X[1], U[1])[0])


def test_derivatives_broadcast(nominal):
    truth = CE150Truth()
    for plant, n in ((nominal, 6), (truth, 9)):
        rng = np.random.default_rng(0)
        X = rng.normal(size=(4, n)) * 0.3
        U = rng.uniform(0, 0.8, size=(4, 2))
        D = plant.derivatives(X, U)
        assert D.shape == (4, n)
        for k in range(4):
            np.testing.assert_allclose(D[k], plant.derivatives(X[k], U[k]))
        # one state, a batch of inputs
        assert plant.derivatives(X[0], U).shape == (4, n)
        np.testing.assert_allclose(plant.step(X[:2], U[:2], TS)[1], plant.step(X[1], U[1], TS))
    with pytest.raises(PlantError, match=r"expected a state of shape \(\.\.\., 6\), got \(5,\)"):
        nominal.derivatives(np.zeros(5), np.zeros(2))


def test_inputs_are_saturated(nominal):
    x = nominal.equilibrium(0.0)[0]
    np.testing.assert_array_equal(nominal.derivatives(x, [3.0, -7.0]), nominal.derivatives(x, [1.0, -1.0]))


# -- stops ------------------------------------------------------------------------------------


@pytest.mark.parametrize("plant", [CE150Nominal(), CE150Truth(quiet_truth())], ids=["nominal", "truth"])
def test_inelastic_stops(plant):
    n = len(plant.states)
    names = [s.name for s in plant.states]
    ipsi, idpsi, iphi, idphi = (names.index(k) for k in ("psi", "dpsi", "phi", "dphi"))
    x = np.zeros(n)
    x[ipsi], x[idpsi] = PSI_STOP - 0.01, 3.0  # flying into the upper stop
    x[iphi], x[idphi] = -PHI_STOP + 0.01, -4.0  # and into the negative azimuth stop
    x[0] = 1.0  # main rotor at full speed: thrust holds the body against the upper stop
    x[names.index("omega_t" if "omega_t" in names else "omega_2")] = -1.0  # tail pushes outward
    u = np.array([1.0, -1.0])  # pushing outward on both
    for _ in range(5):
        x = plant.step(x, u, TS)
        assert x[ipsi] == PSI_STOP and x[idpsi] == 0.0  # clamped, no bounce
        assert x[iphi] == -PHI_STOP and x[idphi] == 0.0
    # released (rotors slow down or reverse): the body leaves both stops inward
    u = np.array([0.0, 1.0])
    for _ in range(40):
        x = plant.step(x, u, TS)
    assert x[ipsi] < PSI_STOP - 0.05
    assert x[iphi] > -PHI_STOP + 0.05 and x[idphi] >= 0.0


def test_rest_on_lower_stop(nominal):
    x = nominal.initial_state()
    assert x[1] == -PSI_STOP
    for _ in range(20):
        x = nominal.step(x, [0.0, 0.0], TS)
    np.testing.assert_array_equal(x, nominal.initial_state())


# -- RK4 --------------------------------------------------------------------------------------


def test_rk4_fourth_order_on_the_plant(nominal):
    # A smooth trajectory away from the stops: halving dt divides the error by ~2^4 = 16.
    x0, u0 = nominal.equilibrium(-20 * DEG)
    x0 = x0 + np.array([0.05, 0.05, 0.2, 0.02, 0.3, 0.0])
    u = u0 + np.array([0.05, 0.02])

    def run(substeps: int) -> np.ndarray:
        return nominal.step(x0, u, 1.0, substeps=substeps)

    ref = run(400)
    e1 = np.abs(run(10) - ref).max()
    e2 = np.abs(run(20) - ref).max()
    assert 12 < e1 / e2 < 20, e1 / e2


def test_rk4_step_exact_on_polynomial():
    # x' = t^3 written autonomously: (x, t)' = (t^3, 1); RK4 integrates a cubic exactly.
    f = lambda x, u: np.stack([x[..., 1] ** 3, np.ones_like(x[..., 1])], axis=-1)  # noqa: E731
    x = rk4_step(f, np.array([0.0, 0.0]), np.zeros(0), 2.0)
    np.testing.assert_allclose(x, [2.0**4 / 4, 2.0])


# -- parameter files --------------------------------------------------------------------------


@pytest.mark.parametrize(
    "params",
    [
        CE150Params(),
        CE150Params(a1=0.1 + 0.2, k_c=1e-7, T_d=1 / 3),
        CE150TruthParams(),
        CE150TruthParams(psi_zero_count=-17, K_gy=-0.015, coupling_source="speed", noise_counts_psi=1 / 7),
        CE150TruthParams.humusoft(),
    ],
)
def test_yaml_round_trip_exact(tmp_path, params):
    text = dump_params(params)
    # the header names the public package (it is in every generated log; the package split kept it)
    assert text.startswith(f"# {type(params).__name__} (pipeline.plants.ce150)\n")
    assert load_params(type(params), __import__("yaml").safe_load(text)) == params
    path = tmp_path / "p.yaml"
    path.write_text(text)
    back = load_params(type(params), path)
    assert back == params
    assert dump_params(back) == text


def test_unknown_key_names_its_path(tmp_path):
    path = tmp_path / "truth.yaml"
    path.write_text("a1: 0.1\ncoulomb_phii: 0.001\n")
    with pytest.raises(ConfigError, match=r"truth\.yaml: truth\.coulomb_phii: unknown key; expected one of \[") as exc:
        load_params(CE150TruthParams, path, "truth")
    assert isinstance(exc.value, RigtwinError)
    with pytest.raises(ConfigError, match=r"^nominal\.Tm: unknown key"):
        load_params(CE150Params, {"Tm": 0.4}, "nominal")


@pytest.mark.parametrize(
    "text, pattern",
    [
        ("a1: fast\n", r"truth\.a1: expected a number, got 'fast'"),
        ("delay_samples: 1.5\n", r"truth\.delay_samples: expected an integer, got 1\.5"),
        ("coupling_source: torque\n", r"truth\.coupling_source: expected one of \['input', 'speed'\]"),
        ("I_phi: -0.004\n", r"CE150TruthParams\.I_phi: expected a finite number > 0, got -0\.004"),
        ("stiction_phi: 0.0001\n", r"CE150TruthParams\.stiction_phi: expected >= coulomb_phi"),
        ("dead_zone_m: 0.7\n", r"CE150TruthParams\.dead_zone_m: expected a value in \[0\.0, 0\.5\]"),
        ("- 1\n", r"expected a mapping of parameters, got list"),
        ("a1: [\n", r"not valid YAML"),
    ],
)
def test_bad_parameter_files(tmp_path, text, pattern):
    path = tmp_path / "truth.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError, match=pattern):
        load_params(CE150TruthParams, path, "truth")


def test_missing_file_and_empty_file(tmp_path):
    with pytest.raises(ConfigError, match="file not found"):
        load_params(CE150Params, tmp_path / "nope.yaml")
    (tmp_path / "empty.yaml").write_text("")
    assert load_params(CE150Params, tmp_path / "empty.yaml") == CE150Params()


def test_params_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        CE150Params().a1 = 1.0  # type: ignore[misc]


# -- truth ------------------------------------------------------------------------------------


def test_to_nominal_state():
    x9 = np.arange(9.0)
    np.testing.assert_array_equal(CE150Truth.to_nominal_state(x9), [0, 5, 6, 2, 8, 7])
    assert CE150Truth.to_nominal_state(np.zeros((3, 4, 9))).shape == (3, 4, 6)


def test_humusoft_truth_equals_nominal_in_steady_state(nominal):
    # The plain Humusoft form (ce150_reference.md 3.5) and the nominal form (section 4) share the steady
    # state: omega = u, tau_M(u_M*) = tau_g cos Psi (ce150_reference.md 5.1, "in both variants").
    truth = CE150Truth(CE150TruthParams.humusoft())
    x6, u = nominal.equilibrium(-30 * DEG)
    x9 = np.zeros(9)
    x9[[0, 2, 4, 5]] = u[0], u[1], u[0], x6[1]
    np.testing.assert_allclose(truth.derivatives(x9, u), 0.0, atol=1e-12)


def test_truth_locks():
    truth = CE150Truth(quiet_truth())
    x = truth.initial_state()
    u = np.array([0.7, 0.3])
    for _ in range(40):
        x = truth.step(x, u, TS, lock_psi=-0.2)
        assert x[5] == -0.2 and x[6] == 0.0
    assert x[7] > 0.05  # the azimuth is free and turns
    x = truth.initial_state()
    for _ in range(40):
        x = truth.step(x, u, TS, lock_phi=0.5)
        assert x[7] == 0.5 and x[8] == 0.0
    assert x[5] > -PSI_STOP + 0.05  # the elevation is free and lifts
    with pytest.raises(PlantError, match="lock_psi: expected an angle in"):
        truth.step(x, u, TS, lock_psi=2.0)


def test_truth_differs_from_nominal():
    # The default truth must not be the nominal model: from the same (mapped) state and input,
    # the accelerations differ (section 10 of ce150_reference.md; the size is measured by the benchmark).
    truth, nominal = CE150Truth(), CE150Nominal()
    x6, u = nominal.equilibrium(-20 * DEG)
    x9 = np.zeros(9)
    x9[[0, 2, 4, 5]] = u[0], u[1], u[0], x6[1]
    d9 = truth.derivatives(x9, u)
    assert abs(d9[6]) > 0.5  # truth falls at the nominal hover input (tau_g is 20 % larger)


# -- simulated rig ----------------------------------------------------------------------------


def drive(rig: TruthRig, n: int, u=(0.65, 0.05)) -> tuple[list, np.ndarray]:
    readings = []
    for _ in range(n):
        rig.apply(np.array(u))
        rig.advance()
        readings.append(rig.read_encoders())
    return readings, rig.true_state


def test_rig_deterministic_for_a_seed():
    a, b, c = TruthRig(CE150TruthParams(), seed=7), TruthRig(CE150TruthParams(), seed=7), TruthRig(CE150TruthParams(), seed=8)
    ra, xa = drive(a, 60)
    rb, xb = drive(b, 60)
    rc, _ = drive(c, 60)
    assert ra == rb
    np.testing.assert_array_equal(xa, xb)
    assert ra != rc  # other noise
    assert all(isinstance(v, int) for pair in ra for v in pair)


def test_rig_apply_saturates_and_reset():
    rig = TruthRig(CE150TruthParams(), seed=0)
    np.testing.assert_array_equal(rig.apply(np.array([1.7, -2.0])), [1.0, -1.0])
    with pytest.raises(PlantError, match="expected 2 finite inputs"):
        rig.apply(np.array([np.nan, 0.0]))
    rig.advance()
    rig.reset(psi0=-0.3)
    assert rig.true_state[5] == -0.3 and rig.k == 0
    assert rig.at_stop == (False, False)
    rig.reset()
    assert rig.at_stop == (True, False)
    np.testing.assert_array_equal(rig.nominal_state, CE150Truth.to_nominal_state(rig.true_state))


def test_encoder_quantisation():
    p = quiet_truth(counts_per_rev_psi=4096, counts_per_rev_phi=2000, phi_zero_count=100)
    rig = TruthRig(p, seed=0)
    assert rig.counts_per_rev_psi == 4096 and rig.counts_per_rev_phi == 2000
    assert rig.psi_zero_count == 512  # None -> zeroed on the lower stop: 4096 / 8 counts to 0 deg
    assert rig.read_encoders()[0] == 0  # resting on the lower stop, -45 deg
    rig.reset(psi0=0.0)
    assert rig.read_encoders() == (512, 100)
    step = 2 * math.pi / 4096
    for psi in np.linspace(-0.7, 0.7, 41):
        rig.reset(psi0=float(psi))
        c_psi, c_phi = rig.read_encoders()
        back, _ = rig.counts_to_rad(c_psi, c_phi)
        assert abs(back - psi) <= step / 2 + 1e-12
        assert rig.counts_to_rad(c_psi + 1, c_phi)[0] - back == pytest.approx(step)
    np.testing.assert_allclose(rig.counts_to_rad(np.array([100, 100]), np.array([100, 600]))[1], [0.0, 500 * 2 * math.pi / 2000])


def test_encoder_noise_is_in_counts():
    rig = TruthRig(dataclasses.replace(CE150TruthParams(), noise_counts_psi=2.0, noise_counts_phi=0.0), seed=1)
    rig.reset(psi0=0.0)
    counts = np.array([rig.read_encoders() for _ in range(4000)])
    assert np.std(counts[:, 0]) == pytest.approx(2.0, rel=0.1)  # rounding adds ~1/12 count²
    assert np.all(counts[:, 1] == 0)


@pytest.mark.parametrize("delay", [1, 3])
def test_delay_shifts_the_response(delay):
    base = TruthRig(quiet_truth(delay_samples=0), seed=0)
    late = TruthRig(quiet_truth(delay_samples=delay), seed=0)
    u = np.array([0.8, 0.1])
    xs0, xs1 = [], []
    for _ in range(40):
        base.apply(u), late.apply(u)
        base.advance(), late.advance()
        xs0.append(base.true_state)
        xs1.append(late.true_state)
    xs0, xs1 = np.array(xs0), np.array(xs1)
    np.testing.assert_array_equal(xs1[: delay - 1], np.tile(late.plant.initial_state(), (max(delay - 1, 0), 1)))
    np.testing.assert_allclose(xs1[delay:], xs0[:-delay], rtol=0, atol=1e-14)
    assert not np.allclose(xs1[delay - 1], xs0[delay - 1])


def test_rig_locks():
    rig = TruthRig(quiet_truth(), seed=0)
    rig.lock("phi", 0.4)
    assert rig.locks == {"psi": None, "phi": 0.4}
    drive(rig, 40)
    assert rig.true_state[7] == 0.4 and rig.true_state[8] == 0.0
    assert rig.true_state[5] > -PSI_STOP + 0.05
    rig.lock("phi", None)
    rig.lock("psi", 0.1)
    assert rig.true_state[5] == 0.1
    drive(rig, 20)
    assert rig.true_state[5] == 0.1 and rig.true_state[6] == 0.0
    assert rig.true_state[7] != 0.4  # azimuth released and moving
    with pytest.raises(PlantError, match="axis: expected 'psi' or 'phi', got 'theta'"):
        rig.lock("theta", 0.0)  # type: ignore[arg-type]
    with pytest.raises(PlantError, match="lock_psi: expected an angle"):
        rig.lock("psi", 1.2)


@pytest.mark.parametrize("which", ["nominal", "truth"])
@pytest.mark.parametrize("locks", [(None, None), (0.2, None), (None, -0.5)])
def test_scalar_path_equals_array_path(which, locks):
    """One state steps through Python floats, a batch through numpy: the same dynamics.

    The two backends share one definition of the right-hand side (``_rhs``); they may differ only
    by libm-vs-numpy rounding, so agreement is asserted to 1e-12 (relative) per step.
    """
    from pipeline.plants.ce150 import CE150Nominal, CE150Truth

    plant = CE150Nominal() if which == "nominal" else CE150Truth()
    n = len(plant.states)
    rng = np.random.default_rng(5)
    for _ in range(50):
        x = plant.initial_state() + rng.normal(0, 0.3, n)
        x[[i for i, s in enumerate(plant.states) if s.name == "psi"][0]] = rng.uniform(-0.78, 0.78)
        u = rng.uniform([-0.2, -0.5], [1.0, 0.5])
        one = plant.step(x, u, 0.05, lock_psi=locks[0], lock_phi=locks[1])
        batch = plant.step(x[None, :], u[None, :], 0.05, lock_psi=locks[0], lock_phi=locks[1])[0]
        np.testing.assert_allclose(one, batch, rtol=1e-12, atol=1e-12)
