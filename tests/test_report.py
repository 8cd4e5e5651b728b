"""The validation report (reports/index.html) and the comparison page of two git revisions.

Every test builds its own project folder with :func:`make_root` (a complete, small, seeded fake
of every input the report reads), so nothing here depends on the pipeline having run. The browser
tests load the pages in headless chromium (Debian package ``chromium``; skipped where it is
absent): no console messages, a non-blank screenshot, every section present, every image decoded.
Reference values: the seed paper 000's Table 2 (real CE 150 plant, rad^2): gray-box 0.097460 /
0.121542, black-box 0.011128 / 0.083265, so gray/black = 8.76 (psi) and 1.46 (phi).
"""

from __future__ import annotations

import base64
import io
import itertools
import json
import os
import re
import shutil
import subprocess
import sys
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from pipeline.reports import ReportInputError, build_comparison, build_report
from pipeline.reports.sections import SECTION_IDS
from pipeline.reports.summaries import (
    SEED_TABLE2,
    durations,
    gray_black_ratio,
    pareto_front,
)

CHROMIUM = Path("/usr/bin/chromium")
STATES = ("omega_m", "psi", "dpsi", "omega_t", "dphi", "phi")
TS = 0.05
N_STEP = 10
#: Figures the full fake root yields: coverage, states, tuning, training curves, traces, horizon.
FIGURES = 7


# ----------------------------------------------------------------------------- the fake ROOT


def _json(path: Path, obj: object) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=1))


def validation_metrics(scale: float = 1.0) -> dict:
    horizon = {m: {a: [v * scale * (h / N_STEP) for h in range(1, N_STEP + 1)] for a, v in axes.items()}
               for m, axes in {"black_box": {"psi": 0.004, "phi": 0.02}, "gray_box": {"psi": 0.03, "phi": 0.05},
                               "truth": {"psi": 0.001, "phi": 0.002}}.items()}
    mse = {m: {a: v[-1] for a, v in axes.items()} for m, axes in horizon.items()}
    return {"n_step": N_STEP, "units": "rad^2", "samples": 2000, "family": "nnss", "start": "filter",
            "mse": mse, "mse_by_horizon": horizon,
            "mse_smoother_start": {m: {a: v / 7.0 for a, v in axes.items()} for m, axes in mse.items()},
            "free_run": {m: {"psi": 0.123456, "phi": None} for m in mse}}


def train_metrics(val_loss: float = 7.2e-5) -> dict:
    return {"family": "nnss", "epochs_pretrain": 30, "epochs_finetune": 20, "stopped_early": True, "init": "params",
            "structure": {"hidden": [132], "activation": "sigmoid", "names": {"inputs": ["u_m"]}},
            "val_loss": val_loss, "seconds": 12.5, "parameters": {"trainable": 1853},
            "pretrain": {"best_epoch": 25, "best_val_loss": 3e-5}, "finetune": {"best_epoch": 15, "best_val_loss": val_loss}}


def _states_table(rng: np.random.Generator, log: str, source: str, experiment: str, runs: int, n: int) -> pl.DataFrame:
    frames = []
    for run in range(runs):
        t = np.arange(n) * TS
        true = {s: np.sin(0.2 * t * (j + 1) + run) * (0.3 + 0.1 * j) for j, s in enumerate(STATES)}
        cols = {"log": [log] * n, "source": [source] * n, "experiment": [experiment] * n,
                "segment": np.zeros(n, np.int32), "run": np.full(n, run, np.int32), "k": np.arange(n), "t": t,
                "psi": true["psi"] + rng.normal(0, 0.005, n), "phi": true["phi"] + rng.normal(0, 0.01, n),
                "u_m": rng.uniform(-1, 1, n), "u_t": rng.uniform(-1, 1, n)}
        for s in STATES:
            cols[f"x_{s}"] = true[s] + rng.normal(0, 0.01, n)
            cols[f"std_{s}"] = np.full(n, 0.02)
            if source == "generated":
                cols[f"true_{s}"] = true[s]
        frames.append(pl.DataFrame(cols))
    return pl.concat(frames)


def make_root(root: Path, seed: int = 0) -> Path:
    """Write a complete fake project folder (every input of the report) under ``root``."""
    rng = np.random.default_rng(seed)
    m = root / "reports" / "metrics"
    _json(m / "logs.json", {"logs": {"virtual/interactions.mcap": {"messages": 2400, "start_ns": 0,
                                                                   "end_ns": 30_000_000_000, "problems": []}},
                            "messages": 2400})
    _json(m / "ingest.json", {
        "generated.logs.gen_000": {"samples": 400, "gaps": 0, "interpolated": 0, "dropped": 0,
                                   "source": "generated", "experiment": "interactions", "ts": TS},
        "raw.virtual.interactions": {"samples": 600, "gaps": 1, "interpolated": 3, "dropped": 0,
                                     "source": "rig", "experiment": "interactions", "ts": TS}})
    rmse_f = {s: 0.01 * (j + 1) for j, s in enumerate(STATES)}
    _json(m / "reconstruct.json", {"rmse": {"filter": rmse_f, "smoother": {s: v / 2 for s, v in rmse_f.items()}},
                                   "nis_mean": 1.9, "nis_expected": 2.0, "samples_per_s": 20000, "nis_rig_mean": 2.4})
    _json(m / "train.json", train_metrics())
    _json(m / "tuning.json", {"networks": 40, "seconds": 33.0, "best": {"hidden": [16], "activation": "sigmoid",
                                                                       "epochs": 20, "dataset": "generated",
                                                                       "weights": 234, "score": 0.05},
                              "kernel": "native", "kernel_choice": {"name": "native", "requested": "auto",
                                                                    "isa": "AVX2, 8 floats per vector",
                                                                    "native_ms": 6.12, "torch_ms": 16.9,
                                                                    "summary": "native (AVX2, 8 floats per vector; "
                                                                               "auto, measured: native 6.12 vs torch "
                                                                               "16.90 ms per network-epoch)"}})
    _json(m / "validation.json", validation_metrics())
    _json(m / "identify.json", {"horizon": 20, "at_bound": ["T_T"], "parameters": {
        "a1": {"value": 0.064, "std": 0.0004, "datasheet": 0.105}, "T_T": {"value": 3.7, "std": 0.4, "datasheet": 0.37}},
        "fit_by_split": {"val": {"datasheet": {"all": {"psi": 0.0167, "phi": 0.0345}},
                        "identified": {"all": {"psi": 0.0032, "phi": 0.00025}}}}})
    _json(m / "control.json", {c: {e: {"mse_psi": 0.001, "mse_phi": 0.002, "ve_um": 0.3, "ve_ut": 0.2, "step_ms": 0.4}
                                   | ({"timing": "lockstep", "recording": f"rig/rig/{c}.mcap"} if e == "rig" else {})
                                   for e in ("simulation", "rig")} for c in ("polynomial", "lqi", "mpc")})
    spread = {"mean": 0.4, "min": 0.3, "max": 0.5}
    _json(m / "study.json", {"seeds": 3, "seed_ratios": {"psi": 8.76, "phi": 1.46}, "profile": "standard",
                             "split": "test", "start": "filter", "git_rev": "abc1234", "cpu": "test CPU",
                             "fingerprint": "0" * 64, "seconds": 1200.0, "truths": {
                                 "default": {"description": "the default", "worst_seed_reaches_seed_ratios": False,
                                             "ratio_psi": spread, "ratio_phi": spread,
                                             "ratio_datasheet_psi": spread, "ratio_datasheet_phi": spread,
                                             "by_experiment": {"interactions": {"ratio_psi": spread,
                                                                                "ratio_phi": spread},
                                                               "elevation": {"ratio_psi": spread,
                                                                             "ratio_phi": None}}}}})
    (root / "reports" / "control").mkdir(parents=True)
    tt = np.arange(200) * TS
    pl.concat([pl.DataFrame({"controller": c, "env": "simulation", "t": tt, "psi_ref": np.sign(np.sin(tt)) * 0.2,
                             "psi": np.sin(tt) * 0.2, "phi_ref": np.zeros(200), "phi": 0.01 * np.cos(tt),
                             "u_m": 0.55 + 0.01 * np.sin(tt), "u_t": 0.02 * np.cos(tt)})
               for c in ("lqi", "mpc")]).write_parquet(root / "reports" / "control" / "traces.parquet")
    _json(m / "design.json", {c: {"black_box": {"status": "refused", "reason": f"{c}: operating point psi = -0.5: x",
                                                 "max_abs_pole": 1.004, "points": 6, "max_residual": 7e-4},
                                   "gray_box": {"status": "accepted", "reason": None, "max_abs_pole": 0.97, "points": 6,
                                                "max_residual": 1e-16}} for c in ("polynomial", "lqi", "mpc")})
    _json(m / "deploy.json", {"bundle_sha256": "ab" * 32, "c_max_rel_error": 1e-6,
                              "c_step_us": {"ekf_lqi": 80.0, "ekf_mpc": 950.0}, "flash_bytes": 120_000, "ram_bytes": 9000,
                              "refused": {}})  # every controller shipped
    _json(root / "datasets" / "manifest.json", {"version": 1, "splits": {
        src: {sp: {"rows": rows, "seconds": rows * TS, "experiments": ["interactions"], "logs": [log]}
              for sp, rows in (("train", 280), ("val", 60), ("test", 60))}
        for src, log in (("generated", "generated.logs.gen_000"), ("rig", "raw.virtual.interactions"))}})
    states = root / "datasets" / "states"
    states.mkdir(parents=True)
    _states_table(rng, "generated.logs.gen_000", "generated", "interactions", 1, 400).write_parquet(
        states / "generated.logs.gen_000.parquet")
    _states_table(rng, "raw.virtual.interactions", "rig", "interactions", 2, 300).write_parquet(
        states / "raw.virtual.interactions.parquet")
    for phase, n in (("pretrain", 30), ("finetune", 20)):
        d = root / "reports" / "train" / "plots" / "metrics" / phase
        d.mkdir(parents=True)
        for name, scale in (("train_loss", 1.0), ("val_loss", 1.3)):
            rows = "".join(f"{i}\t{scale * np.exp(-i / 8) + 1e-4}\n" for i in range(n))
            (d / f"{name}.tsv").write_text(f"step\t{name}\n{rows}")
    k = 40
    layers = rng.integers(1, 4, k)
    hidden = [list(rng.integers(4, 64, n).tolist()) for n in layers]
    weights = np.array([8 * h[0] + sum(a * b for a, b in itertools.pairwise(h)) + 6 * h[-1] for h in hidden])
    error = 1.0 / np.sqrt(weights) + rng.uniform(0, 0.05, k)
    complexity = weights / weights.max()
    res = pl.DataFrame({"config_id": np.arange(k), "layers": layers, "hidden": hidden,
                        "activation": ["sigmoid", "tanh"] * (k // 2), "epochs": np.full(k, 20),
                        "dataset": ["generated"] * k, "weights": weights, "mse_psi": error / 10,
                        "mse_phi": error / 5, "error": error, "complexity": complexity,
                        "score": error + 0.1 * complexity, "epochs_trained": np.full(k, 18),
                        "seconds": np.full(k, 0.8)})
    (root / "reports" / "tuning").mkdir(parents=True)
    res.write_parquet(root / "reports" / "tuning" / "results.parquet")
    traces = []
    for run, n in (("rig.interactions.0", 300), ("rig.interactions.1", 200)):
        t = np.arange(n) * TS
        psi, phi = np.sin(0.5 * t), np.cos(0.3 * t)
        cols = {"t": t, "run": [run] * n, "psi": psi, "phi": phi}
        for model, noise in (("black_box", 0.02), ("gray_box", 0.08), ("truth", 0.005)):
            cols[f"psi_{model}"] = psi + rng.normal(0, noise, n)
            cols[f"phi_{model}"] = phi + rng.normal(0, noise, n)
        cols["psi_black_box"][:N_STEP] = np.nan  # no prediction before n samples of history
        traces.append(pl.DataFrame(cols))
    (root / "reports" / "validation").mkdir(parents=True)
    pl.concat(traces).write_parquet(root / "reports" / "validation" / "traces.parquet")
    (root / "params.yaml").write_text("profile: quick\ntrain:\n  epochs: 20\n  hidden: [16]\n")
    return root


@pytest.fixture(scope="module")
def full(tmp_path_factory) -> tuple[Path, Path, str]:
    """A full fake ROOT and its report (built once for the module): (root, page, html)."""
    root = make_root(tmp_path_factory.mktemp("full"))
    out = root / "reports" / "index.html"
    result = build_report(root, out)
    assert result.path == out
    return root, out, out.read_text()


# ----------------------------------------------------------------------------- HTML helpers


class _Tags(HTMLParser):
    def __init__(self) -> None:
        super().__init__()
        self.tags: list[tuple[str, dict[str, str | None]]] = []

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))


def tags(html: str) -> list[tuple[str, dict[str, str | None]]]:
    p = _Tags()
    p.feed(html)
    return p.tags


def section_status(html: str) -> dict[str, str]:
    return {a["id"]: a["data-status"] for t, a in tags(html) if t == "section"}


def section_html(html: str, sec_id: str) -> str:
    m = re.search(rf'<section id="{sec_id}".*?</section>', html, re.DOTALL)
    assert m, sec_id
    return m.group(0)


def decode_images(html: str) -> list[np.ndarray]:
    import matplotlib.image

    out = []
    for t, a in tags(html):
        if t == "img":
            src = a["src"] or ""
            assert src.startswith("data:image/png;base64,"), src[:60]
            out.append(matplotlib.image.imread(io.BytesIO(base64.b64decode(src.split(",", 1)[1], validate=True)),
                                               format="png"))
    return out


# ----------------------------------------------------------------------------- the full report


def test_full_report_every_section_ok(full):
    _, out, html = full
    assert section_status(html) == {s: "ok" for s in SECTION_IDS}
    assert "<title>rigtwin validation report</title>" in html
    assert "not run" not in html
    assert out.stat().st_size < 2 * 1024 * 1024
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".index.html")]  # no temporary file left


def test_provenance_at_top(full):
    _, _, html = full
    header = html[html.index("<header"):html.index("</header>")]
    assert re.search(r"generated</th><td>\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\+00:00", header)
    assert "params profile</th><td>quick" in header
    assert "git revision</th><td>not a git repository" in header


def test_table2_has_the_seed_numbers_and_ratios(full):
    _, _, html = full
    val = section_html(html, "validation")
    for v in ("0.097460", "0.121542", "0.011128", "0.083265"):  # seed 000, Table 2
        assert v in val
    assert round(gray_black_ratio(SEED_TABLE2, "psi"), 2) == 8.76
    assert round(gray_black_ratio(SEED_TABLE2, "phi"), 2) == 1.46
    ours = validation_metrics()["mse"]
    for model in ("black_box", "gray_box", "truth"):
        for axis in ("psi", "phi"):
            assert f"{ours[model][axis]:.6f}" in val
    assert ">8.76<" in val and ">1.46<" in val  # seed ratios
    # the causal start is said, and the smoother-start figures are a second, labelled column
    assert "causal EKF estimate" in val and "MSE psi (smoother start)" in val
    assert f"{ours['gray_box']['phi'] / 7.0:.6f}" in val
    assert "Free-run simulation error" in val and "0.123456" in val
    assert f">{0.03 / 0.004:.3g}<" in val  # our gray/black ratio on psi


def test_every_image_decodes_and_page_is_self_contained(full):
    _, _, html = full
    images = decode_images(html)
    assert len(images) == FIGURES
    for img in images:
        assert img.ndim == 3 and img.shape[0] > 50 and img.shape[1] > 50
        assert float(img[..., :3].std()) > 0.01  # not a blank canvas
    for tag, attrs in tags(html):
        assert tag not in ("script", "link", "iframe"), tag
        for name, value in attrs.items():
            assert not re.match(r"\s*(https?:)?//", value or ""), (tag, name, value)
    assert "url(" not in html and "@import" not in html


def test_sections_show_their_inputs(full):
    _, _, html = full
    data = section_html(html, "data")
    assert "interactions" in data and "generated" in data and "rig" in data
    assert "20" in data and "30" in data  # durations: 400 x 0.05 s generated, 2 x 300 x 0.05 s rig
    rec = section_html(html, "reconstruction")
    assert "RMSE smoother" in rec and ">0.5<" in rec  # smoother / filter
    assert "234" in section_html(html, "tuning")
    assert ("native (AVX2, 8 floats per vector; auto, measured: native 6.12 vs torch 16.90 ms per network-epoch)"
            in section_html(html, "tuning"))
    assert "1\u2009853" in section_html(html, "training")
    ctrl = section_html(html, "control")
    assert all(c in ctrl for c in ("polynomial", "lqi", "mpc", "simulation", "ve_um"))
    dep = section_html(html, "deploy")
    assert "abab" in dep and "c_step_us.ekf_mpc" in dep and "refused" in dep and ">none<" in dep


def test_durations_per_source_and_experiment(tmp_path):
    root = make_root(tmp_path)
    states = pl.concat([pl.read_parquet(p) for p in sorted((root / "datasets/states").glob("*.parquet"))],
                       how="diagonal_relaxed")
    d = {(r["source"], r["experiment"]): r for r in durations(states).iter_rows(named=True)}
    assert d["generated", "interactions"]["seconds"] == pytest.approx(400 * TS)
    assert (d["rig", "interactions"]["runs"], d["rig", "interactions"]["samples"]) == (2, 600)
    assert d["rig", "interactions"]["seconds"] == pytest.approx(600 * TS)


def test_pareto_front():
    # weights, error: (10, 0.5) (20, 0.6) dominated by the first, (20, 0.3), (40, 0.3) not better, (50, 0.1)
    w = np.array([20, 10, 40, 20, 50])
    e = np.array([0.6, 0.5, 0.3, 0.3, 0.1])
    assert pareto_front(w, e).tolist() == [1, 3, 4]


# ----------------------------------------------------------------------------- absent and malformed inputs


def test_empty_root_renders_with_every_section_not_run(tmp_path):
    out = tmp_path / "out" / "index.html"
    result = build_report(tmp_path, out)
    html = out.read_text()
    assert section_status(html) == {s: "not-run" for s in SECTION_IDS} == result.statuses
    for rel in ("reports/metrics/validation.json", "reports/validation/traces.parquet",
                "reports/metrics/tuning.json", "reports/tuning/results.parquet", "reports/metrics/control.json",
                "reports/metrics/deploy.json", "datasets/states/*.parquet", "reports/metrics/reconstruct.json"):
        assert f"not run: {rel} is missing" in html, rel
    assert "params.yaml absent" in html and decode_images(html) == []


def test_missing_upstream_marks_only_its_part(tmp_path):
    root = make_root(tmp_path)
    (root / "reports/validation/traces.parquet").unlink()
    (root / "reports/metrics/control.json").unlink()
    html = build_report(root, tmp_path / "r.html").path.read_text()
    st = section_status(html)
    assert st["validation"] == "partial" and st["control"] == "partial" and st["data"] == "ok"  # the design is there
    assert "not run: reports/validation/traces.parquet is missing" in section_html(html, "validation")
    assert "0.097460" in section_html(html, "validation")  # Table 2 still there
    control = section_html(html, "control")
    assert "designed from" in control and "polynomial: operating point psi = -0.5" in control
    assert "Closed loop (Figures 17, 19, 21)" in control


def test_state_tables_of_other_plants_are_skipped(tmp_path):
    root = make_root(tmp_path)
    pl.DataFrame({"log": ["raw.arm"] * 3, "t": [0.0, 0.1, 0.2], "q1": [0.1, 0.2, 0.3]}).write_parquet(
        root / "datasets/states/raw.arm.parquet")
    html = build_report(root, tmp_path / "r.html").path.read_text()
    assert section_status(html)["data"] == "ok"
    assert "Skipped 1 tables without the CE 150 signals: datasets/states/raw.arm.parquet" in html


def _set(obj: dict, dotted: str, value) -> None:
    *head, last = dotted.split(".")
    for k in head:
        obj = obj[k]
    obj[last] = value


@pytest.mark.parametrize(("rel", "damage", "match"), [
    ("reports/metrics/validation.json", ("mse.gray_box.psi", "abc"),
     r"reports/metrics/validation.json: field mse.gray_box.psi: expected number, got str"),
    ("reports/metrics/validation.json", ("mse_by_horizon.black_box.phi", []),
     r"validation.json: field mse_by_horizon.black_box.phi: expected a non-empty list"),
    ("reports/metrics/reconstruct.json", b'{"rmse": {"filter": ', r"reports/metrics/reconstruct.json: not valid JSON"),
    ("reports/metrics/train.json", ("epochs_pretrain", 2.5), r"train.json: field epochs_pretrain: expected int"),
    ("reports/metrics/tuning.json", ("best", None), r"tuning.json: field best: expected dict, got null"),
    ("reports/metrics/control.json", ("lqi.rig.mse_psi", "x"), r"control.json: field lqi.rig.mse_psi: expected number"),
    ("reports/metrics/design.json", ("mpc.black_box.status", 1), r"design.json: field mpc.black_box.status: expected str"),
    ("reports/metrics/ingest.json", ("raw.virtual.interactions", {"samples": 1}),
     r"ingest.json: field raw.virtual.interactions.gaps: missing"),
    ("reports/train/plots/metrics/pretrain/val_loss.tsv", b"step\tval_loss\n0\t0.1\n1\tnan?\n",
     r"pretrain/val_loss.tsv: line 3: field val_loss: expected numbers"),
    ("datasets/states/generated.logs.gen_000.parquet", "drop:x_psi",
     r"datasets/states/generated.logs.gen_000.parquet: column x_psi: missing"),
    ("reports/validation/traces.parquet", b"PAR1 not really", r"reports/validation/traces.parquet: not a readable parquet"),
])
def test_malformed_input_names_file_and_field(tmp_path, rel, damage, match):
    root = make_root(tmp_path)
    path = root / rel
    if isinstance(damage, bytes):
        path.write_bytes(damage)
    elif isinstance(damage, str):
        pl.read_parquet(path).drop(damage.split(":", 1)[1]).write_parquet(path)
    else:
        obj = json.loads(path.read_text())
        if rel.endswith("ingest.json"):
            obj[damage[0]] = damage[1]
        else:
            _set(obj, *damage)
        path.write_text(json.dumps(obj))
    out = tmp_path / "index.html"
    with pytest.raises(ReportInputError, match=match):
        build_report(root, out)
    assert not out.exists()


def test_stage_entry_point_and_cli(tmp_path):
    from pipeline.stages.report import main

    root = make_root(tmp_path / "root")
    out = tmp_path / "site" / "index.html"
    assert main([str(root), str(out)]) == 0 and out.is_file()
    (root / "reports/metrics/validation.json").write_text("[1, 2]")
    assert main([str(root), str(out)]) == 1
    r = subprocess.run([sys.executable, "-m", "pipeline.cli", "report", "--root", str(root)],
                       check=False, capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr.strip() == ("rigtwin: error: reports/metrics/validation.json: "
                                "expected a JSON object at the top, got list")


# ----------------------------------------------------------------------------- comparison


def _git(root: Path, *args: str) -> str:
    env = {k: v for k, v in os.environ.items() if not k.startswith("GIT_")}
    env |= {"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@example.invalid", "GIT_COMMITTER_NAME": "t",
            "GIT_COMMITTER_EMAIL": "t@example.invalid", "GIT_CONFIG_GLOBAL": os.devnull, "GIT_CONFIG_NOSYSTEM": "1"}
    return subprocess.run(["git", "-C", str(root), *args], check=True, capture_output=True, text=True,
                          env=env, timeout=60).stdout.strip()


@pytest.fixture(scope="module")
def history(tmp_path_factory) -> tuple[Path, str, str]:
    """A git repo with two runs: A has no tuning.json; B has better validation and changed params."""
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    root = tmp_path_factory.mktemp("history")
    m = root / "reports" / "metrics"
    _git(root, "init", "-q", "-b", "main")
    _json(m / "validation.json", validation_metrics(1.0))
    _json(m / "train.json", train_metrics(8e-5))
    (root / "params.yaml").write_text("profile: quick\ntrain:\n  hidden: [132]\n  lr: 0.001\n")
    _git(root, "add", "-A")
    _git(root, "commit", "-qm", "run A")
    rev_a = _git(root, "rev-parse", "HEAD")
    _json(m / "validation.json", validation_metrics(0.5))
    _json(m / "train.json", train_metrics(4e-5))
    _json(m / "tuning.json", {"networks": 12, "seconds": 9.0, "best": {"hidden": [16], "weights": 234, "score": 0.05}})
    (root / "params.yaml").write_text("profile: quick\ntrain:\n  hidden: [64, 64]\n  lr: 0.001\n  window: 50\n")
    _git(root, "add", "-A")
    _git(root, "commit", "-qm", "run B")
    _git(root, "tag", "run-b")
    return root, rev_a, _git(root, "rev-parse", "HEAD")


def test_compare_two_revisions(history):
    root, rev_a, rev_b = history
    out = root / "reports" / "compare.html"
    result = build_comparison(root, rev_a, "run-b", out)
    html = out.read_text()
    assert result.statuses == {"revisions": "ok", "validation": "ok", "training": "ok", "tuning": "partial",
                               "params": "ok"}
    assert rev_a in html and rev_b in html and "run-b" in html
    val = section_html(html, "validation")
    a, b = validation_metrics(1.0)["mse"], validation_metrics(0.5)["mse"]
    assert f"{a['gray_box']['psi']:.6f}" in val and f"{b['gray_box']['psi']:.6f}" in val and "-50.0%" in val
    assert "0.097460" in val  # the seed's column
    assert f"not run: {rev_a}:reports/metrics/tuning.json is missing" in section_html(html, "tuning")
    params = section_html(html, "params")
    assert "train.hidden" in params and "train.window" in params and "train.lr" not in params
    assert "profile" not in params
    assert len(decode_images(html)) == 1  # both revisions' horizon curves on one plot


def test_compare_unknown_revision_and_no_git(history, tmp_path):
    root, rev_a, _ = history
    with pytest.raises(ReportInputError, match=r"unknown git revision 'no-such-rev'"):
        build_comparison(root, rev_a, "no-such-rev", tmp_path / "c.html")
    with pytest.raises(ReportInputError, match=r"unknown git revision '--all'"):
        build_comparison(root, "--all", rev_a, tmp_path / "c.html")
    with pytest.raises(ReportInputError, match=r"not in a git repository"):
        build_comparison(tmp_path, "HEAD", "HEAD", tmp_path / "c.html")
    assert not (tmp_path / "c.html").exists()


def test_cli_compare(history, capsys):
    from pipeline.cli import main

    root, rev_a, _ = history
    out = root / "reports" / "compare.html"
    out.unlink(missing_ok=True)
    with pytest.raises(SystemExit) as exc:
        main(["report", "--root", str(root), "--compare", rev_a, "run-b"])
    assert exc.value.code == 0 and out.is_file()  # the default output
    assert capsys.readouterr().out.startswith(f"wrote {out}")
    with pytest.raises(SystemExit) as exc:
        main(["report", "--root", str(root), "--compare", rev_a, "nope"])
    assert exc.value.code == 2
    assert "rigtwin: error: unknown git revision 'nope'" in capsys.readouterr().err


def test_report_in_git_repo_has_revision(history, tmp_path):
    root, _, rev_b = history
    html = build_report(root, tmp_path / "index.html").path.read_text()
    assert f"git revision</th><td>{rev_b}" in html


# ----------------------------------------------------------------------------- in a real browser


def chromium(page: Path, tmp: Path, *args: str) -> subprocess.CompletedProcess:
    cmd = [str(CHROMIUM), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
           "--disable-background-networking", "--disable-component-update", "--disable-sync",
           "--disable-dev-shm-usage", f"--user-data-dir={tmp / 'chromium-profile'}", "--enable-logging=stderr",
           "--v=0", *args, page.resolve().as_uri()]
    return subprocess.run(cmd, check=False, capture_output=True, text=True, timeout=60)


def console_messages(stderr: str) -> list[str]:
    """Chromium's log lines of page console messages (``...:INFO:CONSOLE:1] "msg", source: ...``).

    Chromium logs console.error and uncaught exceptions at INFO level, so any console line counts:
    the page has no script, so it should print none.
    """
    return [ln for ln in stderr.splitlines() if ":CONSOLE" in ln]


_PROBE = ("<script>window.addEventListener('load',()=>{const im=[...document.images];"
          "document.body.setAttribute('data-images',im.length+':'+im.filter(i=>!(i.complete&&i.naturalWidth>0)).length)})"
          "</script></body>")


def browser_check(page: Path, tmp: Path) -> tuple[str, str, np.ndarray]:
    """(stderr of loading the page, the DOM with the image probe, the screenshot as an array)."""
    from PIL import Image

    shot = tmp / "shot.png"
    r = chromium(page, tmp, f"--screenshot={shot}", "--window-size=1200,3000")
    assert r.returncode == 0, r.stderr[-2000:]
    probe = tmp / "probe.html"  # a copy with a script that counts the images that did not decode
    probe.write_text(page.read_text().replace("</body>", _PROBE))
    dom = chromium(probe, tmp, "--dump-dom")
    assert dom.returncode == 0, dom.stderr[-2000:]
    return r.stderr, dom.stdout, np.asarray(Image.open(shot).convert("RGB"))


needs_chromium = pytest.mark.skipif(not CHROMIUM.exists(), reason=f"{CHROMIUM} is absent (apt-get install chromium)")


@needs_chromium
def test_browser_detects_console_errors_and_broken_images(tmp_path):
    """The checks themselves can fail: a page with a script error and a broken image."""
    page = tmp_path / "bad.html"
    page.write_text("<!DOCTYPE html><html><head><title>bad</title></head><body><h1>bad</h1>"
                    '<img src="data:image/png;base64,AAAA"><script>undefined_function()</script></body></html>')
    stderr, dom, _ = browser_check(page, tmp_path)
    assert any("Uncaught ReferenceError" in ln for ln in console_messages(stderr))
    assert 'data-images="1:1"' in dom


@needs_chromium
@pytest.mark.parametrize("kind", ["report", "empty", "compare"])
def test_page_in_headless_chromium(kind, full, history, tmp_path):
    if kind == "report":
        page, n_images, ids = full[1], FIGURES, SECTION_IDS
    elif kind == "empty":
        (tmp_path / "empty").mkdir()
        page = build_report(tmp_path / "empty", tmp_path / "empty.html").path
        n_images, ids = 0, SECTION_IDS
    else:
        root, rev_a, _ = history
        page = build_comparison(root, rev_a, "run-b", tmp_path / "compare.html").path
        n_images, ids = 1, ("revisions", "validation", "training", "tuning", "params")
    stderr, dom, shot = browser_check(page, tmp_path)
    assert console_messages(stderr) == []
    assert "<title>rigtwin" in dom
    for sec_id in ids:
        assert f'<section id="{sec_id}"' in dom, sec_id
    assert f'data-images="{n_images}:0"' in dom  # every image decoded in the browser
    assert shot.shape[0] > 100 and shot.shape[1] > 100
    assert len(np.unique(shot.reshape(-1, 3), axis=0)) > 10  # not blank


def test_training_section_shows_the_trained_structure(full):
    _, _, html = full
    train = section_html(html, "training")
    assert "hidden [132], activation sigmoid, init params" in train and "u_m" not in train
