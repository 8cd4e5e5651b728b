"""Gray-box identification (pipeline.identification) and the test split that only validate reads.

* Closed-loop runs of a nominal model whose parameters are moved away from the datasheet (and a
  cable spring added) are identified back from the datasheet start: the model class contains
  the plant, so the parameters come back to 1 % and the output error left is the data's
  measurement noise.
* graybox.json round-trips and a malformed one is one IdentificationError naming file and key.
* No stage but ``validate`` lists a test split in dvc.yaml, and the identification, training and
  tuning code never names one.
"""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import polars as pl
import pytest
import yaml

from pipeline.datasets.dataset import Dataset
from pipeline.errors import RigtwinError
from pipeline.estimation.synthetic import nominal_run
from pipeline.identification import (IdentificationError, IdentifyParams, IdentifySizes, identify, load_graybox,
                                     load_graybox_delay, save_graybox)
from pipeline.plants.ce150 import CE150Nominal, CE150Params

REPO = Path(__file__).resolve().parents[1]

#: The plant behind the data: the datasheet's with these changes (within the default bounds).
MOVED = {"a1": 0.105 * 1.25, "B_psi": 0.00184 * 0.7, "B_phi": 0.00869 * 1.4, "T_T": 0.37 * 1.5, "k_c": 0.004}


def _split(plant: CE150Nominal, seeds: range, n: int = 500) -> Dataset:
    frames = [nominal_run(n, seed=s, plant=plant).frame(f"r{s}", "interactions") for s in seeds]
    return Dataset.from_frame(pl.concat(frames), 0.05, inputs=("u_m", "u_t"), outputs=("psi", "phi"))


@pytest.fixture(scope="module")
def moved_data() -> tuple[Dataset, Dataset]:
    plant = CE150Nominal(dataclasses.replace(CE150Params(), **MOVED))
    return _split(plant, range(3)), _split(plant, range(10, 12))


def test_identify_recovers_moved_parameters(moved_data) -> None:
    """start: smoother takes the x_* columns, here the true states: the fit has only the
    measurement noise of the angles to contend with."""
    train, val = moved_data
    p = IdentifyParams(parameters=tuple(MOVED), starts=2, substeps=10, horizon=20, stride=5, start="smoother",
                       input_delay=0)
    result = identify(train, val, p, IdentifySizes(windows=300, max_nfev=40))
    for name, true in MOVED.items():
        got = getattr(result.params, name)
        assert abs(got - true) <= 0.01 * true, (name, got, true)
        assert 0 < result.se[name] < 0.01 * true
    m = result.metrics
    assert m["selected_on"] == "val" and m["at_bound"] == [] and len(m["starts"]) == 2
    fit = m["fit_by_split"]["val"]["identified"]["all"]
    before = m["fit_by_split"]["val"]["datasheet"]["all"]
    assert m["fit"]["all"]["mse_psi"] == m["fit_by_split"]["train"]["identified"]["all"]["psi"]
    assert m["parameters"]["a1"]["std"] == result.se["a1"]
    # what is left is the measurement noise of nominal_run (0.3 and 0.6 deg white noise)
    for angle, noise_deg in (("psi", 0.3), ("phi", 0.6)):
        assert fit[angle] == pytest.approx(np.radians(noise_deg) ** 2, rel=0.1)
        assert before[angle] > 10 * fit[angle]
    # the untouched parameters keep the datasheet values
    assert result.params.I == CE150Params().I and result.params.a2 == CE150Params().a2


def _logged_early(ds: Dataset, delay: int) -> Dataset:
    """``ds`` as a rig whose input reaches the plant ``delay`` samples after it is logged records
    it: every run's logged input at k is the one the plant got at k + delay (its last rows dropped)."""
    frames = []
    for piece in ds.pieces():
        f = piece.frame
        frames.append(f.head(f.height - delay).with_columns(
            [f[c].slice(delay).alias(c) for c in ("u_m", "u_t")]))
    return Dataset.from_frame(pl.concat(frames), 0.05, inputs=("u_m", "u_t"), outputs=("psi", "phi"))


def test_an_input_delay_is_identified_with_it_and_biases_the_fit_without(moved_data) -> None:
    """Data whose inputs act 2 samples after they are logged: with ``input_delay: 2`` the moved
    parameters come back to 1 % (the output error is the noise), with 0 they do not and the val
    output error, which chooses the delay, is larger."""
    train, val = (_logged_early(d, 2) for d in moved_data)
    fits = {}
    for d in (0, 2):
        p = IdentifyParams(parameters=tuple(MOVED), starts=1, substeps=10, horizon=20, stride=5, start="smoother",
                           input_delay=d)
        fits[d] = identify(train, val, p, IdentifySizes(windows=300, max_nfev=40))
    for name, true in MOVED.items():
        assert abs(getattr(fits[2].params, name) - true) <= 0.01 * true, (name, getattr(fits[2].params, name), true)
    assert max(abs(getattr(fits[0].params, n) / t - 1) for n, t in MOVED.items()) > 0.05
    val_error = {d: sum(f.metrics["fit_by_split"]["val"]["identified"]["all"].values()) for d, f in fits.items()}
    assert val_error[2] < 0.5 * val_error[0]


def test_graybox_file_round_trips_and_bad_ones_are_one_line(moved_data, tmp_path) -> None:
    train, val = moved_data
    result = identify(train, val, IdentifyParams(parameters=("a1",), starts=1, start="smoother", input_delay=1),
                      IdentifySizes(windows=50, max_nfev=5))
    path = save_graybox(result, tmp_path / "gb")
    assert load_graybox(tmp_path / "gb") == result.params
    assert load_graybox_delay(tmp_path / "gb") == 1 and result.metrics["input_delay"] == 1
    doc = json.loads(path.read_text())
    assert set(doc["fitted"]) == {"a1"} and doc["fitted"]["a1"]["datasheet"] == 0.105
    with pytest.raises(IdentificationError, match=r"missing[/\\]graybox\.json: no such file \(run the identify stage\)"):
        load_graybox(tmp_path / "missing")
    for text, needle in [('{"format": "other"}', "format: expected 'rigtwin-graybox/1', got 'other'"),
                         ('{"format": "rigtwin-graybox/1", "parameters": {"a9": 1}}', "parameters: expected a mapping"),
                         ('{"format": "rigtwin-graybox/1", "parameters": {"a1": -1}}', "a1: expected"),
                         ("[1", "cannot read the gray box")]:
        path.write_text(text)
        with pytest.raises(IdentificationError, match=re.escape(needle)) as exc:
            load_graybox(tmp_path / "gb")
        assert "\n" not in str(exc.value) and "graybox.json" in str(exc.value)
    path.write_text('{"format": "rigtwin-graybox/1", "parameters": {}, "input_delay": 2.5}')
    with pytest.raises(IdentificationError, match=re.escape("input_delay: expected an int in [0, 10] (samples), got 2.5")):
        load_graybox_delay(tmp_path / "gb")
    path.write_text('{"format": "rigtwin-graybox/1", "parameters": {}}')  # a file of before the delay: none
    assert load_graybox_delay(tmp_path / "gb") == 0


def test_identify_params_refuse_bad_values() -> None:
    from pipeline.errors import ConfigError

    for kwargs, needle in [({"parameters": ("I",)}, "identify.parameters[0]: expected one of"),
                           ({"parameters": ("a1", "a1")}, "identify.parameters: expected distinct names"),
                           ({"spread": 3.0}, "identify.spread: expected a spread inside the bounds"),
                           ({"bound_factor": 1.0}, "identify.bound_factor: expected a number in (1, 1000]"),
                           ({"start": "smoothed"}, "identify.start: expected one of ['estimate', 'filter', 'smoother']"),
                           ({"filter_rounds": 0}, "identify.filter_rounds: expected an int in [1, 10]"),
                           ({"burn_in_s": -1.0}, "identify.burn_in_s: expected seconds in [0, 600]"),
                           ({"input_delay": 11}, "identify.input_delay: expected an int in [0, 10] (samples)")]:
        with pytest.raises(ConfigError, match=re.escape(needle)):
            IdentifyParams(**kwargs)


def test_identify_with_estimated_start_states(moved_data) -> None:
    """start: estimate — the x_* columns are not used (they hold the true states here and are
    replaced by the datasheet model's causal filter, then fitted per window with the parameters):
    the moved parameters come back within 3 standard errors (+1 %), whose size says how much
    less the angles alone tell when every window's start state is unknown too."""
    from pipeline.estimation.ekf import ReconstructParams

    train, val = moved_data
    p = IdentifyParams(parameters=tuple(MOVED), starts=1, substeps=10, horizon=20, stride=5, start="estimate",
                       input_delay=0)
    sizes = IdentifySizes(windows=160, max_nfev=20)
    with pytest.raises(IdentificationError, match="identify.start 'estimate' needs the filter's settings"):
        identify(train, val, p, sizes)
    result = identify(train, val, p, sizes, filter_params=ReconstructParams())
    for name, true in MOVED.items():
        got, se = getattr(result.params, name), result.se[name]
        assert abs(got - true) <= 3 * se + 0.01 * true, (name, got, true, se)
        assert 0 < se < 0.5 * true, (name, se)
    m = result.metrics
    assert m["start"] == "estimate" and m["burn_in_s"] == 2.0 and m["at_bound"] == []
    assert m["windows"]["train"] <= 160 and len(m["rounds"]) == 1
    # 2 s of each 25 s run gives no window start: 500 samples, 40 burnt, stride 5, horizon 20
    fit = m["fit_by_split"]["val"]
    for angle, noise_deg in (("psi", 0.3), ("phi", 0.6)):  # the fitted start states take up some noise
        assert fit["identified"]["all"][angle] < 1.2 * np.radians(noise_deg) ** 2
        assert fit["datasheet"]["all"][angle] > 1.3 * fit["identified"]["all"][angle]


def test_fit_states_and_the_projected_covariance_match_linear_least_squares() -> None:
    """On a separable linear problem r_w = y_w - B_w theta - C_w x_w the batched state fit is the
    per-window least-squares solution, a component not free keeps its value, the box clips, and
    the reduced Jacobian's covariance is the parameter block of the full problem's."""
    from pipeline.identification.joint import fit_projected, fit_states, parameter_covariance

    rng = np.random.default_rng(3)
    W, R, S, P = 7, 12, 3, 2
    B, C = rng.standard_normal((W, R, P)), rng.standard_normal((W, R, S))
    theta_true, x_true = np.array([0.5, -1.0]), rng.standard_normal((W, S))
    y = np.einsum("wrp,p->wr", B, theta_true) + np.einsum("wrs,ws->wr", C, x_true) + 0.01 * rng.standard_normal((W, R))

    def residuals(theta: np.ndarray, x: np.ndarray) -> np.ndarray:  # x (W, S) or (K, W, S)
        return y - np.einsum("wrp,p->wr", B, theta) - np.einsum("wrs,...ws->...wr", C, x)

    fit = fit_states(lambda x: residuals(theta_true, x), np.zeros((W, S)))
    for w in range(W):
        expected = np.linalg.lstsq(C[w], y[w] - B[w] @ theta_true, rcond=None)[0]
        np.testing.assert_allclose(fit.x0[w], expected, atol=1e-6)
    free = np.ones((W, S), dtype=bool)
    free[0, 1] = False
    held = fit_states(lambda x: residuals(theta_true, x), np.full((W, S), 0.25), free=free)
    assert held.x0[0, 1] == 0.25 and abs(held.x0[0, 0] - 0.25) > 1e-3
    boxed = fit_states(lambda x: residuals(theta_true, x), np.zeros((W, S)),
                       box=(np.full(S, -0.1), np.full(S, 0.1)))
    assert np.all(np.abs(boxed.x0) <= 0.1 + 1e-12)

    theta, states, res = fit_projected(residuals, np.zeros(P), np.zeros((W, S)), np.full(P, -5.0), np.full(P, 5.0),
                                       max_nfev=20)
    # the full problem: unknowns (theta, x_1..x_W), a block-sparse design matrix
    A = np.zeros((W * R, P + W * S))
    for w in range(W):
        A[w * R:(w + 1) * R, :P] = B[w]
        A[w * R:(w + 1) * R, P + w * S:P + (w + 1) * S] = C[w]
    z, *_ = np.linalg.lstsq(A, y.ravel(), rcond=None)
    np.testing.assert_allclose(theta, z[:P], atol=1e-6)
    np.testing.assert_allclose(states.x0, z[P:].reshape(W, S), atol=1e-5)
    r = y.ravel() - A @ z
    full = float(r @ r) / (W * R - P - W * S) * np.linalg.inv(A.T @ A)[:P, :P]
    got = parameter_covariance(np.asarray(res.jac), np.asarray(res.fun), W * S, W * R)
    np.testing.assert_allclose(got, full, rtol=1e-4)


# --- the test split is read once ---------------------------------------------------------------


def test_only_validate_lists_a_test_split() -> None:
    stages = yaml.safe_load((REPO / "dvc.yaml").read_text())["stages"]
    readers = {}
    for name, stage in stages.items():
        deps = [d if isinstance(d, str) else next(iter(d)) for d in stage.get("deps", [])]
        tests = [d for d in deps if re.search(r"(^|/)test\.parquet$", d) or d in ("datasets", "datasets/rig")]
        if tests:
            readers[name] = tests
    assert set(readers) == {"validate"}, readers
    assert "identify" in stages and "datasets/rig/val.parquet" in stages["identify"]["deps"]


@pytest.mark.parametrize("package", ["identification", "training", "tuning"])
def test_choosing_code_never_names_a_test_split(package) -> None:
    """The code that makes choices (identification, training, the tuning's score) reads train and
    val only: no test split's name appears in it."""
    hits = []
    for path in sorted((REPO / "pipeline" / package).rglob("*.py")):
        for i, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if re.search(r"""test\.parquet|["']test["']""", line):
                hits.append(f"{path.relative_to(REPO)}:{i}: {line.strip()}")
    assert hits == []


def test_validation_compares_identified_and_datasheet_per_experiment(moved_data) -> None:
    from pipeline.models import NARXModel
    from pipeline.validation.evaluate import evaluate
    from pipeline.validation.params import ValidateParams

    train, _ = moved_data
    frame = train.frame.with_columns(
        pl.when(pl.col("run") == "r1").then(pl.lit("elevation")).otherwise(pl.col("experiment")).alias("experiment"),
        pl.when(pl.col("run") == "r1").then(pl.lit(True)).otherwise(pl.lit(False)).alias("phi_locked"))
    ds = Dataset.from_frame(frame, 0.05, inputs=("u_m", "u_t"), outputs=("psi", "phi"))
    model = NARXModel(names={"inputs": ["u_m", "u_t"], "outputs": ["psi", "phi"]}, ts=0.05)
    moved = dataclasses.replace(CE150Params(), **MOVED)
    ev = evaluate(model, ds, ValidateParams(n_step=5, stride=7, truth=False, start="smoother"), gray_box=moved)
    m = ev.metrics
    assert m["gray_box_source"] == "identified" and m["locked_axes"] == "excluded" and m["start"] == "smoother"
    # the data come from `moved`: the identified gray box errs by the measurement noise only
    assert m["mse"]["gray_box"]["psi"] == pytest.approx(np.radians(0.3) ** 2, rel=0.2)
    assert m["mse"]["gray_box_datasheet"]["psi"] > 10 * m["mse"]["gray_box"]["psi"]
    assert set(m["by_experiment"]) == {"elevation", "interactions"} == set(m["windows_by_experiment"])
    assert m["gray_box_datasheet"] == m["mse"]["gray_box_datasheet"]
    assert m["by_experiment"]["elevation"]["gray_box"]["phi"] is None  # phi locked there: no phi error
    assert m["by_experiment"]["elevation"]["gray_box"]["psi"] is not None
    assert np.isfinite(m["ratio_gray_datasheet_to_black"]["psi"])
    json.dumps(m)


def test_causal_start_sees_only_the_past(moved_data) -> None:
    """The filter's state at k uses the measurements up to k only: changing the data after k
    changes nothing before it (the smoother's would change)."""
    from pipeline.estimation.ekf import ReconstructParams
    from pipeline.validation.causal import SINCE_START, causal_states

    train, _ = moved_data
    plant = CE150Nominal(dataclasses.replace(CE150Params(), **MOVED))
    base = causal_states(train, plant, ReconstructParams())
    cut = 700  # inside the second run (rows 500..999)
    frame = train.frame.with_row_index("i").with_columns(
        pl.when(pl.col("i") >= cut).then(pl.col("psi") + 0.05).otherwise(pl.col("psi")).alias("psi")).drop("i")
    changed = causal_states(Dataset.from_frame(frame, 0.05, inputs=("u_m", "u_t"), outputs=("psi", "phi")), plant,
                            ReconstructParams())
    cols = [c for c in base.frame.columns if c.startswith("x_")]
    before, after = base.frame[cols].to_numpy(), changed.frame[cols].to_numpy()
    assert np.array_equal(before[:cut], after[:cut]) and not np.allclose(before[cut:cut + 5], after[cut:cut + 5])
    assert base.frame[SINCE_START].to_list()[498:503] == [498, 499, 0, 1, 2]  # restarts with each piece


def test_filter_start_drops_the_burn_in_and_keeps_the_smoother_column(moved_data) -> None:
    from pipeline.estimation.ekf import ReconstructParams
    from pipeline.models import NARXModel
    from pipeline.validation.evaluate import evaluate
    from pipeline.validation.nstep import history_needed
    from pipeline.validation.params import ValidateParams

    train, _ = moved_data
    model = NARXModel(names={"inputs": ["u_m", "u_t"], "outputs": ["psi", "phi"]}, ts=0.05)
    moved = dataclasses.replace(CE150Params(), **MOVED)
    p = ValidateParams(n_step=5, stride=1, truth=False, burn_in_s=2.0)
    ev = evaluate(model, train, p, gray_box=moved, filter_params=ReconstructParams())
    smooth = evaluate(model, train, dataclasses.replace(p, start="smoother"), gray_box=moved)
    m = ev.metrics
    assert m["start"] == "filter" and m["burn_in_s"] == 2.0
    # per run the starts k0 in [h, 40) are dropped: 2 s = 40 samples, h the model's history
    assert m["samples"] == smooth.metrics["samples"] - 3 * (40 - history_needed(model))
    assert set(m["mse_smoother_start"]) == set(m["mse"])
    # free run over each 23 s piece from the same start: open loop the elevation drifts off even for
    # the exact model (small start errors grow), but less than for the datasheet one
    assert m["free_run_pieces"] == 3 and m["free_run_diverged"]["gray_box"] == 0
    assert 0 < m["free_run"]["gray_box"]["psi"] < m["free_run"]["gray_box_datasheet"]["psi"]
    # the smoother has seen the future: from its state the exact model errs less than from the filter's
    assert m["mse_smoother_start"]["gray_box"]["psi"] < m["mse"]["gray_box"]["psi"]
    with pytest.raises(RigtwinError, match="validate.start 'filter' needs the filter's settings"):
        evaluate(model, train, p, gray_box=moved)
