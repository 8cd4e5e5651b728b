"""The Lynx hover plant, its flight tests and the flight data recorder (pipeline/plants/hover, docs/hover.md)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from pipeline.errors import ConfigError, LogError, OutputExistsError
from pipeline.logs.conventions import fixed_stream
from pipeline.logs.writer import LogWriter
from pipeline.plants.base import Plant, PlantError, dump_params, load_params
from pipeline.plants.hover import (
    CHANNELS,
    DESIGNS,
    LYNX_A,
    LYNX_B,
    LYNX_C,
    FlightRecordError,
    HoverParams,
    LynxHover,
    discretise,
    flight_system,
    read_fdr,
    sas_gain,
    simulate,
    with_actuator_lag,
    write_fdr,
    zoh,
)
from pipeline.plants.hover.model import _A_BOOK, _B_BOOK, FT
from pipeline.plants.hover.recorder import LAYOUT, TOPIC, _metadata, _stamps

# Open-loop eigenvalues of the Lynx hover model, Skogestad & Postlethwaite, Multivariable Feedback
# Control, 2nd ed. (Wiley 2005), helicopter case study; computed from the book's A (measured, 3 decimals):
# roll subsidence, three real modes, a stable and the unstable hover oscillation.
BOOK_EIGENVALUES = np.array([-11.497, -2.304, -0.710, -0.292, -0.159 + 0.599j, -0.159 - 0.599j,
                             0.234 + 0.551j, 0.234 - 0.551j])
#: max |lambda| of the bare model's ZOH at 26 Hz (same source and measurement): exp(0.234 / 26)
BOOK_RADIUS_26HZ = 1.009

QUIET = {"gust_std_u": 0.0, "gust_std_v": 0.0, "gust_std_w": 0.0,
         **{f"noise_{c.name}": 0.0 for c in CHANNELS}}


def _sorted(ev: np.ndarray) -> np.ndarray:
    return ev[np.lexsort((ev.imag, np.round(ev.real, 6)))]


def _peak(record, name: str) -> float:
    return float(np.max(np.abs(record.truth[name])))


# --- model --------------------------------------------------------------------------------------------------
def test_open_loop_eigenvalues_match_the_book():
    np.testing.assert_allclose(_sorted(np.linalg.eigvals(LYNX_A)), _sorted(BOOK_EIGENVALUES), atol=1e-3)
    # SI is a similarity transform of the book's imperial model: same eigenvalues to rounding
    np.testing.assert_allclose(_sorted(np.linalg.eigvals(LYNX_A)), _sorted(np.linalg.eigvals(_A_BOOK)), atol=1e-12)


def test_si_conversion_scales_velocity_rows_and_columns():
    assert LYNX_A[5, 0] == pytest.approx(-32.10360718 * FT)          # -g cos(theta0) [m/s^2 per rad]
    assert LYNX_A[2, 5] == pytest.approx(0.10678053 / FT)            # L_u per m/s
    assert LYNX_A[7, 7] == pytest.approx(-0.29051352)                # Z_w: 1/s, unchanged
    np.testing.assert_allclose(LYNX_B[5:], _B_BOOK[5:] * FT)
    np.testing.assert_allclose(LYNX_C[0, 5:], [0.0595, 0.05329, -0.9968])  # m/s out per m/s in
    assert not LYNX_A.flags.writeable


def test_fully_controllable():
    n = LYNX_A.shape[0]
    ctrb = np.hstack([np.linalg.matrix_power(LYNX_A, k) @ LYNX_B for k in range(n)])
    assert np.linalg.matrix_rank(ctrb) == 8


def test_zoh_at_26_hz_has_the_books_radius():
    ad, bd = discretise(1.0 / 26.0)
    assert ad.shape == (8, 8) and bd.shape == (8, 4)
    assert np.max(np.abs(np.linalg.eigvals(ad))) == pytest.approx(BOOK_RADIUS_26HZ, abs=1e-3)


def test_actuator_lag_appends_one_state_per_lagged_input():
    ad, bd = discretise(1.0 / 26.0, 0.05)
    assert ad.shape == (12, 12) and bd.shape == (12, 4)
    a, b = with_actuator_lag(LYNX_A, LYNX_B, [0.05, 0.0, 0.1, 0.0])
    assert a.shape == (10, 10) and np.all(b[:8, [0, 2]] == 0) and np.all(b[:8, [1, 3]] == LYNX_B[:, [1, 3]])
    assert a[8, 8] == -20.0 and a[9, 9] == -10.0
    with pytest.raises(PlantError, match=r"actuator_tau\[1\]: expected a finite time constant >= 0 s"):
        with_actuator_lag(LYNX_A, LYNX_B, [0.05, -1.0, 0.0, 0.0])
    with pytest.raises(PlantError, match="ts: expected a finite number of seconds > 0"):
        discretise(0.0)


def test_zoh_matches_the_rk4_plant():
    plant = LynxHover()
    assert isinstance(plant, Plant)
    ts = 1.0 / 26.0
    ad, bd = zoh(LYNX_A, LYNX_B, ts)
    x = np.random.default_rng(3).normal(size=(5, 8))
    u = np.random.default_rng(4).normal(size=(5, 4))
    # RK4's error at 20 substeps: |lambda| dt = 11.5 * ts / 20 ~ 0.022, (0.022)^5 / 120 per substep ~ 5e-11
    np.testing.assert_allclose(plant.step(x, u, ts, substeps=20), x @ ad.T + u @ bd.T, rtol=0, atol=1e-8)


def test_default_sas_stabilises_and_bare_model_does_not():
    assert flight_system(HoverParams()).spectral_radius() < 1.0
    bare = HoverParams(sas=False, actuator_tau=0.0)
    assert flight_system(bare).spectral_radius() == pytest.approx(BOOK_RADIUS_26HZ, abs=1e-3)
    k = sas_gain(1, 2, 3, 4, 5)
    assert k[2, 2] > 0 and k[2, 1] > 0 and k[1, 3] < 0 and k[1, 0] < 0 and k[3, 4] > 0  # oppose the motion


# --- flight tests -------------------------------------------------------------------------------------------
def test_designs_follow_the_seed_protocol():
    assert {n: d.role for n, d in DESIGNS.items()} == {
        "trim": "trim", "lon_step_p5": "train", "lon_step_m5": "train", "lon_doublet": "test",
        "lat_step_p5": "train", "lat_step_m5": "train", "lat_doublet": "test",
        "lon_doublet_3": "val", "lat_doublet_3": "val"}
    v = simulate("lat_doublet_3", HoverParams(**QUIET)).controls["d_alpha_pct"]
    assert np.all(v[26:52] == 3) and np.all(v[52:78] == -3) and np.all(v[78:] == 0)
    r = simulate("lon_doublet", HoverParams(**QUIET))
    assert r.samples == 156 and r.t[-1] == pytest.approx(155 / 26)
    u = r.controls["d_beta_pct"]
    assert np.all(u[:26] == 0) and np.all(u[26:52] == 5) and np.all(u[52:78] == -5) and np.all(u[78:] == 0)
    assert np.all(r.controls["d_alpha_pct"] == 0)
    np.testing.assert_array_equal(r.controls["d_beta_rad"], u / 100 * 12.0)
    s = simulate("lat_step_m5", HoverParams(**QUIET))
    assert np.all(s.controls["d_alpha_pct"][:26] == 0) and np.all(s.controls["d_alpha_pct"][26:] == -5)


def test_step_responses_are_bounded_and_on_their_axis():
    params = HoverParams(**QUIET)
    lat, lon = simulate("lat_step_p5", params), simulate("lon_step_p5", params)
    for r in (lat, lon):
        assert all(np.all(np.isfinite(v)) for v in r.truth.values())
        assert _peak(r, "phi") < np.radians(15) and _peak(r, "theta") < np.radians(15)
    # the lateral cyclic moves roll: several degrees of phi, several times theta's
    assert np.radians(3) < _peak(lat, "phi") and _peak(lat, "phi") > 3 * _peak(lat, "theta")
    assert _peak(lat, "p") > 5 * _peak(lat, "q")
    # the longitudinal cyclic moves pitch (the Lynx couples pitch into roll, so the margin is smaller)
    assert np.radians(2) < _peak(lon, "theta") and _peak(lon, "theta") > 1.5 * _peak(lon, "phi")
    assert _peak(lon, "q") > 3 * _peak(lon, "p")
    # sign: in this model a + lateral cyclic rolls left (L_lat < 0), a + longitudinal cyclic pitches up (M_lon > 0)
    assert lat.truth["p"][30] < 0 and lon.truth["q"][30] > 0
    neg = simulate("lat_step_m5", params)
    np.testing.assert_allclose(neg.truth["phi"], -lat.truth["phi"], rtol=0, atol=1e-15)


def test_trim_without_noise_stays_exactly_at_trim():
    r = simulate("trim", HoverParams(**QUIET), seed=7)
    for values in (*r.channels.values(), *r.controls.values()):
        assert np.all(values == 0.0)
    assert np.all(r.states == 0.0)


def test_deterministic_by_seed():
    a, b, c = simulate("lat_doublet", seed=11), simulate("lat_doublet", seed=11), simulate("lat_doublet", seed=12)
    for name in a.channels:
        np.testing.assert_array_equal(a.channels[name], b.channels[name])
    assert not np.array_equal(a.channels["p"], c.channels["p"])


def test_sensor_noise_std_matches_the_params():
    params = HoverParams(duration=120.0, gust_std_u=0.0, gust_std_v=0.0, gust_std_w=0.0)
    r = simulate("trim", params, seed=5)
    n = r.samples                                                    # 3120: std's relative error ~ 1.3 %
    for i, c in enumerate(CHANNELS):
        noise = r.channels[c.name] - r.truth[c.name]
        assert np.all(r.truth[c.name] == 0.0)
        assert np.std(noise) == pytest.approx(params.noise_std[i], rel=5 / np.sqrt(2 * n)), c.name


def test_specific_force_is_dv_dt_less_gravity():
    params = HoverParams(**QUIET, sas=False, actuator_tau=0.0)
    r = simulate("lon_doublet", params)
    u = np.stack([r.controls["d_delta_rad"], r.controls["d_beta_rad"], r.controls["d_alpha_rad"],
                  r.controls["d_pedal_rad"]], axis=1)
    dx = r.states @ LYNX_A.T + u @ LYNX_B.T
    gravity = r.states[:, :2] @ LYNX_A[5:8, :2].T
    np.testing.assert_allclose(np.stack([r.truth["ax"], r.truth["ay"], r.truth["az"]], 1), dx[:, 5:8] - gravity,
                               rtol=0, atol=1e-12)
    h_dot = r.states @ LYNX_C[0]
    np.testing.assert_allclose(r.truth["h"][1:], np.cumsum((h_dot[1:] + h_dot[:-1]) / 2) * r.ts, atol=1e-4)


def test_unknown_design_and_bad_seed_are_refused():
    with pytest.raises(PlantError, match=r"design 'lon_step': unknown; expected one of \['lat_doublet'"):
        simulate("lon_step")
    with pytest.raises(PlantError, match="seed: expected an integer >= 0"):
        simulate("trim", seed=-1)


# --- params -------------------------------------------------------------------------------------------------
def test_params_yaml_round_trip_is_exact(tmp_path):
    params = HoverParams(cyclic_travel=0.1 + 0.2, sas=False, noise_h=1e-17)
    path = tmp_path / "hover.yaml"
    path.write_text(dump_params(params))
    assert load_params(HoverParams, path, "hover") == params
    assert load_params(HoverParams, {}, "hover") == HoverParams()


def test_params_refuse_unknown_keys_and_bad_values(tmp_path):
    path = tmp_path / "hover.yaml"
    path.write_text("ts: 0.05\ncyclic_travle: 1.0\n")
    with pytest.raises(ConfigError, match=r"hover.yaml: hover.cyclic_travle: unknown key; expected one of"):
        load_params(HoverParams, path, "hover")
    with pytest.raises(ConfigError, match=r"HoverParams.duration: expected a whole number"):
        HoverParams(duration=6.01)
    with pytest.raises(ConfigError, match=r"HoverParams.noise_q: expected a finite number >= 0"):
        HoverParams(noise_q=-1.0)


# --- flight data recorder -----------------------------------------------------------------------------------
def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


def test_fdr_round_trip_is_bit_identical(tmp_path):
    rec = simulate("lat_doublet", seed=3)
    back = read_fdr(write_fdr(rec, tmp_path / "lat_doublet.mcap"))
    assert (back.name, back.role, back.ts, back.seed, back.params) == (rec.name, rec.role, rec.ts, rec.seed, rec.params)
    assert back.truth is None and back.states is None
    np.testing.assert_array_equal(_bits(back.t), _bits(rec.t))
    assert set(back.channels) == set(rec.channels) and set(back.controls) == set(rec.controls)
    for name in rec.channels:
        np.testing.assert_array_equal(_bits(back.channels[name]), _bits(rec.channels[name]))
    for name in rec.controls:
        np.testing.assert_array_equal(_bits(back.controls[name]), _bits(rec.controls[name]))


def test_fdr_bytes_are_reproducible_and_existing_files_refused(tmp_path):
    rec = simulate("lon_step_p5", seed=1)
    a, b = write_fdr(rec, tmp_path / "a.mcap"), write_fdr(rec, tmp_path / "b.mcap")
    assert a.read_bytes() == b.read_bytes()
    before = a.read_bytes()
    with pytest.raises(OutputExistsError, match="a.mcap: exists"):
        write_fdr(simulate("trim"), a)
    assert a.read_bytes() == before
    write_fdr(simulate("trim"), a, force=True)
    assert read_fdr(a).name == "trim"


def test_read_fdr_refuses_another_mcap(tmp_path):
    path = tmp_path / "other.mcap"
    layout = fixed_stream("rigtwin_msgs/msg/Angles", [("psi", "float64", "rad")])
    with LogWriter(path, reproducible=True) as w:
        w.write(w.add_fixed_stream("/rig/angles", layout), 0, layout.encode(psi=0.1))
    with pytest.raises(FlightRecordError) as exc:
        read_fdr(path)
    message = str(exc.value)
    assert "\n" not in message and message.startswith(str(path)) and "metadata 'flight'" in message
    assert isinstance(exc.value, LogError)


def test_read_fdr_refuses_stamps_off_the_grid(tmp_path):
    rec = simulate("trim", seed=2)
    path = tmp_path / "shifted.mcap"
    times = _stamps(rec.samples, rec.ts)
    times[10] += 1
    columns = {"t": rec.t, **rec.channels, **rec.controls}
    with LogWriter(path, reproducible=True) as w:
        cid = w.add_fixed_stream(TOPIC, LAYOUT)
        w.add_metadata("flight", _metadata(rec))
        w.write_fixed(cid, LAYOUT, times.astype(np.uint64), columns)
    with pytest.raises(FlightRecordError, match=r"shifted.mcap: topic /fdr/sample: message 10: log_time_ns: "
                                                r"expected 384615385 \(k \* ts\), got 384615386"):
        read_fdr(path)


def test_read_fdr_refuses_a_foreign_plant(tmp_path):
    rec = simulate("trim", seed=2)
    path = tmp_path / "foreign.mcap"
    meta = dict(_metadata(rec), plant="ce150")
    with LogWriter(path, reproducible=True) as w:
        cid = w.add_fixed_stream(TOPIC, LAYOUT)
        w.add_metadata("flight", meta)
        w.write_fixed(cid, LAYOUT, _stamps(rec.samples, rec.ts).astype(np.uint64),
                      {"t": rec.t, **rec.channels, **rec.controls})
    with pytest.raises(FlightRecordError,
                       match=r"foreign.mcap: metadata flight.plant: expected 'lynx_hover', got 'ce150'"):
        read_fdr(path)


def test_write_fdr_refuses_an_incomplete_record(tmp_path):
    rec = simulate("trim")
    broken = dataclasses.replace(rec, channels={k: v for k, v in rec.channels.items() if k != "az"})
    with pytest.raises(FlightRecordError, match=r"channel 'az': missing from the record"):
        write_fdr(broken, tmp_path / "x.mcap")
    assert not (tmp_path / "x.mcap").exists()
