"""The system-identification benchmarks: verified files through the official loader, MCAP records,
the input/output models, their simulation-loss training and the benchmark's scoring protocol.

Reference values: the official splits are nonlinear-benchmarks 1.0.1's (its ``benchmarks.py``:
Cascaded Tanks 1,024 + 1,024 samples, Ts 4 s, test window 50; Silverbox multisine training
[40650:127400][:75 %] = 65,062, tests 21,688 / 40,475 / 32,000, window 50; EMPS 24,841 + 24,841,
Ts 1 ms, window 20). The Cascaded Tanks file is the fixture (tests/fixtures/sysid, CC BY-SA 4.0);
Silverbox and EMPS come from ``$RIGTWIN_DATA/sysid`` and skip without it.
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import torch

from pipeline.errors import RigtwinError
from pipeline.models.base import ModelError
from pipeline.sysid.catalog import BENCHMARKS, PUBLISHED, TESTS
from pipeline.sysid.fit import FitSettings, SysidFitError, fit, score, simulate_record
from pipeline.sysid.models import FAMILIES, build, from_config
from pipeline.sysid.records import read_record, write_benchmark, write_record
from pipeline.sysid.source import BenchmarkDataError, fetch, load_benchmark

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "sysid"


def test_the_catalogue_names_every_contract_key_and_the_fixture_hash():
    assert set(TESTS) == {"silverbox_multisine", "silverbox_arrow_full", "silverbox_arrow_no_extrapolation",
                          "cascaded_tanks", "emps"}  # CONTRACTS: reports/benchmarks.json keys
    assert set(PUBLISHED) == set(TESTS)
    ct = BENCHMARKS["cascaded_tanks"].files[0]
    blob = (FIXTURE / ct.mirror_path).read_bytes()
    assert hashlib.sha256(blob).hexdigest() == ct.sha256 and len(blob) == ct.size


def test_cascaded_tanks_through_the_official_loader():
    data = load_benchmark("cascaded_tanks", FIXTURE)
    (train,), test = data.train, data.tests["cascaded_tanks"]
    assert train.u.shape == train.y.shape == (1024, 1) and test.u.shape == (1024, 1)
    assert train.ts == test.ts == 4.0 and test.n_init == 50 and train.n_init == 0
    assert train.role == "train" and test.role == "test"
    assert data.sha256 == {BENCHMARKS["cascaded_tanks"].files[0].loader_path: BENCHMARKS["cascaded_tanks"].files[0].sha256}
    assert not np.array_equal(train.y, test.y) and 0 < train.y.max() <= 10.5  # the level sensor's volts


def test_the_loaders_own_layout_is_read_too(tmp_path):
    f = BENCHMARKS["cascaded_tanks"].files[0]
    (tmp_path / f.loader_path).parent.mkdir(parents=True)
    shutil.copy(FIXTURE / f.mirror_path, tmp_path / f.loader_path)
    a = load_benchmark("cascaded_tanks", tmp_path)
    b = load_benchmark("cascaded_tanks", FIXTURE)
    assert np.array_equal(a.train[0].y, b.train[0].y) and np.array_equal(a.tests["cascaded_tanks"].u,
                                                                          b.tests["cascaded_tanks"].u)


def test_a_missing_file_is_one_line_that_says_where_to_put_it(tmp_path):
    with pytest.raises(BenchmarkDataError) as err:
        load_benchmark("cascaded_tanks", tmp_path)
    msg = str(err.value)
    assert "\n" not in msg and "dataBenchmark.mat not found under" in msg and str(tmp_path) in msg
    assert "CascadedTanks/dataBenchmark.mat" in msg and "data.4tu.nl" in msg and "benchmarks fetch --from" in msg


def test_a_changed_byte_is_refused_with_both_hashes(tmp_path):
    f = BENCHMARKS["cascaded_tanks"].files[0]
    blob = bytearray((FIXTURE / f.mirror_path).read_bytes())
    blob[5000] ^= 0x01
    (tmp_path / f.mirror_path).parent.mkdir(parents=True)
    (tmp_path / f.mirror_path).write_bytes(bytes(blob))
    with pytest.raises(BenchmarkDataError, match=rf"sha256: expected {f.sha256} .*, got [0-9a-f]{{64}}"):
        load_benchmark("cascaded_tanks", tmp_path)
    with pytest.raises(BenchmarkDataError, match="expected one of"):
        load_benchmark("wiener_hammerstein", FIXTURE)


def test_fetch_copies_verified_files_and_never_replaces_a_different_one(tmp_path):
    dest = tmp_path / "data"
    r = fetch(["cascaded_tanks"], dest, FIXTURE)
    target = dest / "CascadedTanks" / "dataBenchmark.mat"
    assert r.copied == (target,) and target.read_bytes() == (FIXTURE / "CascadedTanks" / "dataBenchmark.mat").read_bytes()
    assert fetch(["cascaded_tanks"], dest, FIXTURE).present == (target,)
    target.write_bytes(b"something else")
    with pytest.raises(BenchmarkDataError, match="exists and differs"):
        fetch(["cascaded_tanks"], dest, FIXTURE)
    assert target.read_bytes() == b"something else"          # kept
    assert fetch(["cascaded_tanks"], dest, FIXTURE, force=True).copied == (target,)
    with pytest.raises(BenchmarkDataError, match="not found under"):
        fetch(["emps"], dest, FIXTURE)                          # the fixture holds Cascaded Tanks only


def test_records_round_trip_through_mcap_with_their_provenance(tmp_path):
    data = load_benchmark("cascaded_tanks", FIXTURE)
    paths = write_benchmark(data, tmp_path)
    assert [p.name for p in paths] == ["train.mcap", "cascaded_tanks.mcap"]
    back = read_record(paths[1])
    orig = data.tests["cascaded_tanks"]
    assert np.array_equal(back.u, orig.u) and np.array_equal(back.y, orig.y)
    assert (back.ts, back.n_init, back.role, back.benchmark) == (4.0, 50, "test", "cascaded_tanks")
    from mcap.reader import make_reader   # the plain mcap library opens it (Foxglove's format)

    with open(paths[1], "rb") as fh:
        reader = make_reader(fh)
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
        summary = reader.get_summary()
    assert json.loads(meta["benchmark"]["source_sha256"]) == data.sha256
    assert meta["benchmark"]["licence"].startswith("CC BY-SA 4.0") and "Schoukens" in meta["benchmark"]["citation"]
    assert summary.statistics.message_count == 1024
    schema = next(iter(summary.schemas.values()))
    assert b"float64 level  # [V]" in schema.data and schema.encoding == "ros2msg"
    # written twice, the same bytes; never over an existing file without force
    again = write_record(orig, data.sha256, tmp_path / "again.mcap")
    assert again.read_bytes() == paths[1].read_bytes()
    with pytest.raises(RigtwinError, match="exists"):
        write_record(orig, data.sha256, paths[1])


def test_a_log_that_is_no_benchmark_record_is_refused(tmp_path):
    from pipeline.logs.conventions import fixed_stream
    from pipeline.logs.writer import LogWriter

    layout = fixed_stream("rigtwin_msgs/msg/Angles", [("psi", "float64", "rad")])
    with LogWriter(tmp_path / "a.mcap", reproducible=True) as w:
        ch = w.add_fixed_stream("/rig/angles", layout)
        w.write(ch, 1, layout.encode(psi=0.1))
    with pytest.raises(BenchmarkDataError, match=r"a\.mcap: metadata 'benchmark': expected a benchmark record"):
        read_record(tmp_path / "a.mcap")


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_every_family_is_causal_and_round_trips_its_config(family):
    torch.manual_seed(0)
    structure = {"narx": {"hidden": [8]}, "pnarx": {"na": 2, "nb": 3, "degree": 3}}.get(family, {"nx": 3, "hidden": [8]})
    m = build(family, 0.1, structure, 5)
    m.set_normalisation(torch.randn(100, 1) * 2 + 1, torch.randn(100, 1) * 3 - 2)
    if family == "pnarx":   # its weights start at zero (least squares sets them): make them matter
        with torch.no_grad():
            m.theta.normal_(0.0, 0.1)
    u, y = torch.randn(2, 30, 1), torch.randn(2, 30, 1)
    out = m.simulate(m.initial_state(u[:, :5], y[:, :5]), u[:, 5:])
    assert out.shape == (2, 25, 1)
    u2 = u.clone()
    u2[:, 17:] += 1.0   # an input change at sample 17 shows first in y(18): y(j) never sees u(j)
    out2 = m.simulate(m.initial_state(u2[:, :5], y[:, :5]), u2[:, 5:])
    changed = (out2 - out).abs().sum(dim=(0, 2)) > 0
    assert int(changed.nonzero()[0]) + 5 == 18 and not changed[: 18 - 5].any()
    twin = from_config(json.loads(json.dumps(m.config())))
    twin.load_state_dict(m.state_dict())
    assert torch.equal(twin.simulate(twin.initial_state(u[:, :5], y[:, :5]), u[:, 5:]), out)


def _linear_system(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """A damped second-order system with a cubic stiffness (a small Silverbox), noise-free."""
    rng = np.random.default_rng(seed)
    u = np.convolve(rng.standard_normal(n), np.ones(3) / 3, mode="same")
    x1 = x2 = 0.0
    y = np.empty(n)
    for k in range(n):   # semi-implicit Euler, dt = 0.2
        y[k] = x1
        x2 = x2 + 0.2 * (-x1 - 0.3 * x2 - 0.5 * x1 ** 3 + u[k])
        x1 = x1 + 0.2 * x2
    return u.reshape(-1, 1), y.reshape(-1, 1)


def test_fit_learns_a_nonlinear_oscillator_and_is_deterministic():
    u, y = _linear_system(1200, 0)
    train, val = (u[:900], y[:900]), (u[890:], y[890:])
    s = FitSettings(iterations=300, batch_size=32, horizon=20, lr=1e-2, lr_final=2e-3, val_every=100, seed=3)
    models = []
    for _ in range(2):
        m = build("nnss", 0.2, {"nx": 2, "hidden": [16]}, 10)
        r = fit(m, [train], val, s)
        models.append(m)
    assert r.best_iteration > 0 and [h["iteration"] for h in r.history] == [0, 100, 200, 300] and not r.diverged
    # the free run over the validation record: well below the output's own spread (a constant
    # predictor), and better than after the first 100 iterations (measured: 0.26 std after 300)
    assert r.best_val_rmse < 0.45 * float(np.std(y[900:])) and r.best_val_rmse < r.history[1]["val_rmse"] < r.history[0]["val_rmse"]
    assert score(models[0], *val, 10) == pytest.approx(r.best_val_rmse, rel=1e-6)
    for a, b in zip(models[0].state_dict().values(), models[1].state_dict().values()):
        assert torch.equal(a, b)   # the same call gives the same weights


def _poly_narx_system(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """An exact polynomial NARX system (lags 2 and 2, degree 3), noise-free."""
    rng = np.random.default_rng(seed)
    u, y = rng.standard_normal(n), np.zeros(n)
    for k in range(2, n):
        y[k] = 0.5 * y[k - 1] - 0.2 * y[k - 2] + 0.8 * u[k - 1] + 0.1 * u[k - 2] ** 2 - 0.05 * y[k - 1] ** 3
    return u.reshape(-1, 1), y.reshape(-1, 1)


def test_pnarx_least_squares_recovers_a_polynomial_narx_system_and_fit_starts_from_it():
    u, y = _poly_narx_system(2000, 0)
    m = build("pnarx", 1.0, {"na": 2, "nb": 2, "degree": 3}, 4)
    assert m.parameter_count() == 35          # C(4 + 3, 3) monomials of 4 regressors up to degree 3
    ut, yt = torch.as_tensor(u, dtype=torch.float32), torch.as_tensor(y, dtype=torch.float32)
    m.set_normalisation(ut, yt)
    m.initialise([(ut[:1500], yt[:1500])])
    # the free run of the least-squares model over the unseen end: float32 rounding only
    assert score(m, u[1500:], y[1500:], 4) < 1e-5 * float(np.std(y))
    # fit() gives the family its least-squares start before Adam: iteration 0's validation RMSE is that model's
    s = FitSettings(iterations=20, batch_size=16, horizon=20, lr=1e-4, lr_final=1e-5, val_every=10, seed=0)
    r = fit(build("pnarx", 1.0, {"na": 2, "nb": 2, "degree": 3}, 4), [(u[:1500], y[:1500])], (u[1500:], y[1500:]), s)
    assert r.history[0]["val_rmse"] < 1e-5 * float(np.std(y)) and r.best_val_rmse <= r.history[0]["val_rmse"]
    with pytest.raises(ModelError, match=r"PolyNARX: nb: expected an integer in \[1, 4\], got 5"):
        build("pnarx", 1.0, {"na": 2, "nb": 5, "degree": 3}, 4)


def test_frols_takes_the_columns_a_target_is_made_of_first():
    from pipeline.sysid.models import frols

    rng = np.random.default_rng(3)
    phi = rng.standard_normal((500, 12))
    phi[:, 7] = phi[:, 2] + phi[:, 5]                      # in the span of two others: never worth taking
    t = 2.0 * phi[:, 4] - 0.5 * phi[:, 9] + 0.1 * phi[:, 0]
    assert frols(phi, t, 3) == [4, 9, 0]                   # by error-reduction ratio, largest first
    assert len(frols(phi[:, [2, 5, 7]], t, 3)) == 2        # rank 2: no third direction to add


def test_pnarx_with_terms_keeps_the_systems_own_monomials_and_saves_them():
    u, y = _poly_narx_system(2000, 0)
    ut, yt = torch.as_tensor(u, dtype=torch.float32), torch.as_tensor(y, dtype=torch.float32)
    m = build("pnarx", 1.0, {"na": 2, "nb": 2, "degree": 3, "terms": 10}, 4)
    assert m.parameter_count() == 10
    m.set_normalisation(ut, yt)
    m.initialise([(ut[:1500], yt[:1500])])
    # regressors [y(k-1), y(k-2), u(k-1), u(k-2)], 4 the constant: the system's five terms in physical
    # units are these eight of the normalised ones (y(k-1)^3 and u(k-2)^2 expand about the means);
    # greedy FROLS takes two more on the way (least squares gives them ~0)
    got = {tuple(i for i in m._candidates[j] if i != 4) for j in m.selected}
    assert got >= {(0,), (1,), (2,), (3,), (3, 3), (), (0, 0), (0, 0, 0)} and len(got) == 10
    assert score(m, u[1500:], y[1500:], 4) < 1e-5 * float(np.std(y))
    twin = from_config(json.loads(json.dumps(m.config())))
    assert twin.structure() == m.structure() and twin.structure()["selected"] == m.selected
    twin.load_state_dict(m.state_dict())
    assert score(twin, u[1500:], y[1500:], 4) == score(m, u[1500:], y[1500:], 4)
    few = build("pnarx", 1.0, {"na": 2, "nb": 2, "degree": 3, "terms": 4}, 4)      # too few: a worse model
    few.set_normalisation(ut, yt)
    few.initialise([(ut[:1500], yt[:1500])])
    assert score(few, u[1500:], y[1500:], 4) > 100 * score(m, u[1500:], y[1500:], 4)
    # fit() rebuilds the model from its structure and chooses again on the training records
    s = FitSettings(iterations=10, batch_size=16, horizon=20, lr=1e-5, lr_final=1e-6, val_every=10, seed=0)
    fitted = build("pnarx", 1.0, {"na": 2, "nb": 2, "degree": 3, "terms": 10}, 4)
    fit(fitted, [(u[:1500], y[:1500])], (u[1500:], y[1500:]), s)
    assert fitted.selected == m.selected and fitted.parameter_count() == 10
    for structure, pattern in [({"terms": 36}, r"PolyNARX: terms: expected an integer in \[1, 35\], got 36"),
                               ({"selected": [0, 1]}, r"PolyNARX: selected: expected terms distinct monomial"),
                               ({"terms": 2, "selected": [3, 3]}, r"selected: expected 2 distinct monomial indices")]:
        with pytest.raises(ModelError, match=pattern):
            build("pnarx", 1.0, {"na": 2, "nb": 2, "degree": 3, **structure}, 4)


def test_pnarx_output_error_refinement_removes_least_squares_noise_bias(caplog):
    # output-error noise (white noise on the measured output, 30 % of its spread) biases the one-step
    # least squares; Levenberg-Marquardt on the simulation error removes the bias (Ljung 1999, 10.2),
    # measured against the noise-free output over the unseen end
    u, y = _poly_narx_system(2000, 0)
    y_meas = y + 0.3 * float(np.std(y)) * np.random.default_rng(1).standard_normal(y.shape)
    ut, ym = torch.as_tensor(u[:1500], dtype=torch.float32), torch.as_tensor(y_meas[:1500], dtype=torch.float32)
    caplog.set_level("INFO", logger="pipeline.sysid.models")
    errors = {}
    for refine in (0, 20):
        m = build("pnarx", 1.0, {"na": 2, "nb": 2, "degree": 3, "nonlinear": [1, 2]}, 4)
        # the monomials of degree >= 2 use y(k-1), u(k-1), u(k-2) only: 1 + 4 + 6 + 10 terms
        assert m.parameter_count() == 21
        m.set_normalisation(ut, ym)
        m.initialise([(ut, ym)], refine=refine)
        errors[refine] = score(m, u[1500:], y[1500:], 4) / float(np.std(y))
    assert errors[20] < 0.6 * errors[0] and errors[0] > 0.05
    twin = from_config(json.loads(json.dumps(m.config())))
    assert twin.structure()["nonlinear"] == [1, 2] and twin.parameter_count() == 21
    # a start whose free run diverges: refined from the least squares of its linear terms when the
    # regression is given, else returned as it is, with a warning
    un, yn = m.norm_u(ut)[:, 0].double().numpy(), m.norm_y(ym)[:, 0].double().numpy()
    bad = np.full(21, 5.0)
    assert np.array_equal(m.refine_output_error([(un, yn)], bad, 5), bad)
    assert "refinement skipped" in caplog.text
    r = torch.cat([torch.stack([torch.as_tensor(yn[2 - i:-i]) for i in (1, 2)], 1),
                   torch.stack([torch.as_tensor(un[2 - i:-i]) for i in (1, 2)], 1)], 1)
    good = m.refine_output_error([(un, yn)], bad, 5, phi=m._phi(r).numpy(), target=yn[2:])
    assert m._free_run(good, un, yn) is not None and "refining from its linear terms" in caplog.text
    for structure, pattern in [({"nonlinear": [3, 0]}, r"PolyNARX: nonlinear\[0\] \(qy\): expected an integer in \[0, 2\]"),
                               ({"nonlinear": [1]}, r"PolyNARX: nonlinear: expected \[qy, qu\]")]:
        with pytest.raises(ModelError, match=pattern):
            build("pnarx", 1.0, {"na": 2, "nb": 2, "degree": 3, **structure}, 4)
    with pytest.raises(SysidFitError, match=r"FitSettings\.refine: expected an integer >= 0, got -1"):
        FitSettings(refine=-1)


def test_a_step_whose_free_run_diverges_is_recorded_as_null_and_never_kept():
    # lr 10 throws the least-squares start's free run off after one step; the loss of that step
    # was finite (computed before it), the validation free run after it is not
    u, y = _poly_narx_system(2000, 0)
    s = FitSettings(iterations=2, batch_size=8, horizon=5, lr=10.0, lr_final=10.0, val_every=1, seed=0)
    r = fit(build("pnarx", 1.0, {"na": 2, "nb": 2, "degree": 3}, 4), [(u[:1500], y[:1500])], (u[1500:], y[1500:]), s,
            stability=(u[:1500], y[:1500]))
    assert [h["val_rmse"] is None for h in r.history] == [False, True] and r.diverged   # step 2: a NaN loss
    assert r.best_iteration == 0 and r.best_val_rmse == r.history[0]["val_rmse"]
    json.dumps(r.history, allow_nan=False)          # fit.json takes it as it is


def test_the_protocol_gives_the_model_only_the_initial_window():
    u, y = _linear_system(300, 1)
    m = build("gru", 0.2, {"nx": 4, "hidden": [8]}, 10)
    m.set_normalisation(torch.as_tensor(u, dtype=torch.float32), torch.as_tensor(y, dtype=torch.float32))
    y_hat = simulate_record(m, u, y, 20)
    y_scrambled = y.copy()
    y_scrambled[20:] = 1e3          # the outputs after the window are never read
    assert y_hat.shape == (280, 1) and np.array_equal(simulate_record(m, u, y_scrambled, 20), y_hat)
    assert score(m, u, y, 20, scale=1000.0) == pytest.approx(1000 * np.sqrt(np.mean((y[20:] - y_hat) ** 2)))
    with pytest.raises(SysidFitError, match="n_past 10 exceeds the record's initialisation window 5"):
        simulate_record(m, u, y, 5)


def test_fit_refuses_records_too_short_for_a_window():
    u, y = _linear_system(40, 2)
    m = build("nnss", 0.2, {"nx": 2, "hidden": [4]}, 10)
    with pytest.raises(SysidFitError, match="shorter than a window of n_past \\+ horizon = 60"):
        fit(m, [(u, y)], (u, y), FitSettings(iterations=1, horizon=50))
    with pytest.raises(SysidFitError, match=r"FitSettings\.horizon: expected an integer >= 1, got 0"):
        FitSettings(horizon=0)


@pytest.mark.parametrize("name, train, tests", [
    ("silverbox", 65062, {"silverbox_multisine": (21688, 50), "silverbox_arrow_full": (40475, 50),
                          "silverbox_arrow_no_extrapolation": (32000, 50)}),
    ("emps", 24841, {"emps": (24841, 20)}),
])
def test_the_larger_benchmarks_have_the_official_splits(data_dir, name, train, tests):
    if not (data_dir / "sysid").is_dir():
        pytest.skip(f"no sysid/ in the reference data folder {data_dir} (RIGTWIN_DATA)")
    data = load_benchmark(name, data_dir / "sysid")
    assert [len(r.y) for r in data.train] == [train]
    assert {k: (len(r.y), r.n_init) for k, r in data.tests.items()} == tests
    if name == "silverbox":
        assert data.train[0].ts == pytest.approx(1 / 610.35)
        # the arrow no-extrapolation test is the first 32,000 samples of the arrow full one
        full, part = data.tests["silverbox_arrow_full"], data.tests["silverbox_arrow_no_extrapolation"]
        assert np.array_equal(full.y[:32000], part.y)
    else:
        assert data.tests["emps"].ts == pytest.approx(1e-3, rel=1e-4) and abs(data.train[0].y).max() < 0.3  # m


def test_the_case_params_file_is_the_code_defaults_and_bad_values_name_their_key(tmp_path):
    from pipeline.errors import ConfigError
    from pipeline.sysid.params import BenchmarksParams, load_case_params

    repo = Path(__file__).resolve().parents[1]
    params, sizes = load_case_params(repo / "cases" / "benchmarks" / "params.yaml")
    assert params == BenchmarksParams() and sizes.benchmarks == ("cascaded_tanks", "silverbox", "emps")
    for text, pattern in [
        ("benchmarks:\n  seeds: [0, 0]\n", r"benchmarks\.seeds: expected distinct ints"),
        ("benchmarks:\n  setup:\n    cascaded_tanks: {val_fraction: 1.5}\n",
         r"benchmarks\.setup\.cascaded_tanks\.val_fraction: expected a number in \(0, 1\), got 1\.5"),
        ("benchmarks:\n  sizes:\n    quick: {benchmarks: [wh], families: [nnss], iterations: 1}\n",
         r"benchmarks\.sizes\.quick\.benchmarks: expected distinct names from"),
        ("benchmarks:\n  setup:\n    ced: {}\n", r"benchmarks\.setup: expected keys from"),
        ("benchmarks:\n  setup:\n    emps: {pnarx_lags: [2, 30]}\n",
         r"benchmarks\.setup\.emps\.pnarx_lags: expected \[na, nb\], each an int in \[1, n_past = 20\], got \[2, 30\]"),
        ("benchmarks:\n  setup:\n    emps: {pnarx_terms: 36}\n",
         r"benchmarks\.setup\.emps\.pnarx_terms: expected null or an int in \[1, 35\] \(the monomials of pnarx_lags"),
        ("benchmarks:\n  setup:\n    emps: {pnarx_nonlinear: [3, 0]}\n",
         r"benchmarks\.setup\.emps\.pnarx_nonlinear: expected null or \[qy, qu\], ints in \[0, na = 2\] and \[0, nb = 2\], got \[3, 0\]"),
        ("benchmarks:\n  setup:\n    emps: {pnarx_nonlinear: [1, 0], pnarx_terms: 10}\n",
         r"pnarx_terms: expected null or an int in \[1, 7\]"),
        ("benchmarks:\n  sed: [1]\n", r"params\.yaml: benchmarks\.sed: unknown key"),
        ("train:\n  lr: 1\n", r"params\.yaml: train: unknown key; expected profile and benchmarks"),
        ("profile: huge\n", r"profile: expected one of"),
    ]:
        p = tmp_path / "params.yaml"
        p.write_text(text)
        with pytest.raises(ConfigError, match=pattern):
            load_case_params(p)


def test_a_seed_that_diverges_on_a_test_set_is_reported_as_diverged_never_averaged_away(tmp_path):
    from pipeline.sysid.evaluate import family_summary
    from pipeline.sysid.report import build_benchmarks_report

    fine = family_summary([{"seed": 0, "rmse": 0.5}, {"seed": 1, "rmse": 0.7}])
    assert fine["mean"] == pytest.approx(0.6) and fine["std"] == pytest.approx(np.std([0.5, 0.7], ddof=1))
    assert fine["diverged"] == 0
    bad = family_summary([{"seed": 0, "rmse": 0.5}, {"seed": 1, "rmse": None}])
    assert bad["mean"] is None and bad["std"] is None and bad["diverged"] == 1
    doc = {"cascaded_tanks": {"unit": "V", "n_init": 50, "published": PUBLISHED["cascaded_tanks"],
                              "ours": {"nnss": fine, "pnarx": bad}}}
    (tmp_path / "b.json").write_text(json.dumps(doc))
    html = build_benchmarks_report(tmp_path / "b.json", None, tmp_path / "b.html").read_text()
    assert "diverged on 1 of 2 seeds (the others: 0.5)" in html and "0.6 ± 0.14" in html
    assert "Our best family&#x27;s mean is 0.6 V" in html or "Our best family's mean is 0.6 V" in html
    doc["cascaded_tanks"]["ours"]["pnarx"] = {"mean": None, "std": None, "diverged": 0, "seeds": []}
    (tmp_path / "b.json").write_text(json.dumps(doc))
    with pytest.raises(BenchmarkDataError, match=r"cascaded_tanks\.ours\.pnarx: expected numbers mean and std, or "
                                                 r"both null with a count 'diverged' > 0"):
        build_benchmarks_report(tmp_path / "b.json", None, tmp_path / "c.html")
    assert not (tmp_path / "c.html").exists()


def test_a_malformed_peers_file_is_refused_naming_the_entry(tmp_path):
    from pipeline.sysid.evaluate import _peers

    p = tmp_path / "peers.json"
    p.write_text(json.dumps({"results": {"cascaded_tanks": {"deepsi_subnet": {"rmse": "low"}}}}))
    with pytest.raises(BenchmarkDataError, match=r"results\.cascaded_tanks\.deepsi_subnet: expected numbers rmse"):
        _peers(p)
    # a model that kept no weights has rmse null and says why; null without a reason is refused
    p.write_text(json.dumps({"results": {"emps": {"rigtwin_nnss": {"rmse": None, "seconds": 120.0, "failed": "no weights"}}}}))
    assert _peers(p)[0]["emps"]["rigtwin_nnss"]["failed"] == "no weights"
    p.write_text(json.dumps({"results": {"emps": {"rigtwin_nnss": {"rmse": None, "seconds": 120.0}}}}))
    with pytest.raises(BenchmarkDataError, match=r"results\.emps\.rigtwin_nnss: expected numbers rmse and seconds \(rmse null "
                                                 r"only with the reason in 'failed'\)"):
        _peers(p)
    p.write_text("[]")
    with pytest.raises(BenchmarkDataError, match="results: expected a mapping of test sets"):
        _peers(p)
    assert _peers(None) == ({}, {})


def test_the_peers_script_says_how_to_make_its_environment(monkeypatch, tmp_path, capsys):
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "sysid_peers.py"
    spec = importlib.util.spec_from_file_location("sysid_peers", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    monkeypatch.setattr(mod, "PEERS_PYTHON", tmp_path / "absent" / "python")
    assert mod.main(["--quick"]) == 2
    assert "make peers-venv" in capsys.readouterr().err


def test_weights_that_fail_the_long_record_check_are_never_kept():
    u, y = _linear_system(1200, 0)
    s = FitSettings(iterations=100, batch_size=32, horizon=20, lr=1e-2, val_every=50, seed=3)
    m = build("nnss", 0.2, {"nx": 2, "hidden": [8]}, 10)
    # a stability record whose output barely moves: every candidate's free run is far off it, the
    # starting weights' too, so no weights can be kept
    with pytest.raises(SysidFitError, match=r"nnss: no weights with a finite validation RMSE that also simulates the "
                                            r"whole stability record within 3 x its std in 100 iterations"):
        fit(m, [(u[:900], y[:900])], (u[890:], y[890:]), s, stability=(u, np.full_like(y, 1e-6) * np.sign(y)))
    m2 = build("nnss", 0.2, {"nx": 2, "hidden": [8]}, 10)
    r2 = fit(m2, [(u[:900], y[:900])], (u[890:], y[890:]), s, stability=(u, y))   # the real record: kept
    assert r2.best_iteration > 0 and all(h["stability_rmse"] < 3 * np.std(y) for h in r2.history if "stability_rmse" in h)
    assert "stability_rmse" in r2.history[0]   # the start is checked like every later candidate


def test_the_emps_physics_script_recovers_a_simulated_rigid_body_with_friction():
    """benchmarks/emps_physics.py's fit on a record its own model made: the output error recovers theta."""
    import importlib.util

    path = Path(__file__).resolve().parents[1] / "benchmarks" / "emps_physics.py"
    spec = importlib.util.spec_from_file_location("emps_physics", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    ts, rng = 1e-3, np.random.default_rng(7)
    # a position loop around a random staircase, as EMPS was excited: u = kp (r - q) - kd v (+ noise)
    truth = np.array([0.38, -2.0, -0.24, 0.035])
    r = np.repeat(rng.uniform(0.0, 0.2, 12), 500)
    u, q, v = np.empty(len(r)), np.empty(len(r)), 0.0
    x = 0.1
    for k in range(len(r)):
        q[k] = x
        u[k] = 60.0 * (r[k] - x) - 3.0 * v + 0.2 * rng.standard_normal()
        v += ts * float(np.dot(truth, mod.features("coulomb", v, x, u[k])))
        x += ts * v
    assert np.allclose(mod.simulate("coulomb", truth, u, q[0], 0.0, ts), q)
    theta = mod.fit_output_error("coulomb", u, q, ts)
    assert np.allclose(theta, truth, rtol=1e-3, atol=1e-5), theta
    assert mod.rmse("coulomb", theta, u, q, ts, 0, 1000.0) < 1e-3          # mm
    start = mod.idim_ls("coulomb", u, q, ts)           # the filtered-derivative start is 1 % off here: the
    err = lambda th: np.max(np.abs(th - truth) / np.abs(truth))                         # noqa: E731
    assert err(theta) < err(start) / 5                 # output-error refinement did the work
