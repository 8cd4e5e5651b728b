"""Datasets: the Dataset object (metadata survives every transform), splits, manifests.

Split properties are checked on synthetic tables in the ingest schema (fast, exact sizes); the
end-to-end test ingests real MCAP files written with the project's writer.
"""

from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import numpy as np
import polars as pl
import pytest

from pipeline.config import from_mapping
from pipeline.datasets import (SPLITS, Dataset, DatasetError, IngestParams, SplitParams, ingest_log, split_tables,
                               write_splits)
from pipeline.errors import ConfigError
from pipeline.signals import Normalisation, plan_gaps, resample
from test_ingest import write_rig_log

TS = 0.05


def table(log: str, *, source: str = "rig", experiment: str = "interactions", segments: int = 1,
          seconds: float = 300.0, gap_at: int | None = None, gap: int = 0, seed: int = 0) -> pl.DataFrame:
    """A table in the ingest schema: ``segments`` segments of ``seconds``; optionally a dropped gap
    of ``gap`` samples at ``gap_at`` in every segment (a new run after it)."""
    rng = np.random.default_rng(seed)
    n = int(round(seconds / TS))
    frames, run0 = [], 0
    for seg in range(segments):
        k = np.arange(n)
        run = np.zeros(n, dtype=np.int32)
        if gap_at is not None:
            keep = (k < gap_at) | (k >= gap_at + gap)
            run = np.where(k >= gap_at + gap, 1, 0).astype(np.int32)
            k, run = k[keep], run[keep]
        m = len(k)
        frames.append(pl.DataFrame({
            "log": [log] * m, "source": [source] * m, "experiment": [experiment] * m,
            "segment": pl.Series(np.full(m, seg), dtype=pl.Int32), "run": pl.Series(run + run0, dtype=pl.Int32),
            "k": pl.Series(k, dtype=pl.Int64), "t": pl.Series(k * TS, dtype=pl.Float64),
            "psi": rng.standard_normal(m), "phi": rng.standard_normal(m), "u_m": rng.uniform(0, 1, m),
            "u_t": rng.uniform(-1, 1, m), "psi_ref": np.zeros(m), "phi_ref": np.zeros(m),
            "psi_locked": [False] * m, "phi_locked": [False] * m, "quality": ["ok"] * m,
        }))
        run0 += int(run.max()) + 1
    return pl.concat(frames)


def rig_tables() -> list[pl.DataFrame]:
    return [table("interactions", experiment="interactions", seconds=600, gap_at=3000, gap=40),
            table("elevation", experiment="elevation", seconds=300),
            table("azimuth", experiment="azimuth", segments=4, seconds=120)]


def keyset(ds: Dataset) -> set[tuple[str, int, int]]:
    f = ds.frame
    return set(zip(f["log"].to_list(), f["segment"].to_list(), f["k"].to_list()))


# --- signals ---------------------------------------------------------------------------------
def test_plan_gaps_counts_and_weights():
    plan = plan_gaps(np.array([0, 1, 3, 7, 8]), max_interp=2, expected_start=0, expected_stop=10)
    assert plan.k.tolist() == [0, 1, 2, 3, 7, 8]
    assert (plan.gaps, plan.interpolated, plan.dropped, plan.runs) == (3, 1, 4, 2)
    assert plan.run.tolist() == [0, 0, 0, 0, 1, 1]
    np.testing.assert_array_equal(plan.linear(np.array([0.0, 1.0, 3.0, 7.0, 8.0])), [0, 1, 2, 3, 7, 8])
    assert plan.hold(np.array([10, 11, 13, 17, 18])).tolist() == [10, 11, 11, 13, 17, 18]


def test_resample_near_valid_and_hold():
    t = np.array([0, 10, 20, 60], dtype=np.int64)
    r = resample(t, np.array([0.0, 1.0, 2.0, 6.0]), np.arange(0, 61, 5), period_ns=10, max_interp=2)
    assert r.near.tolist() == [True, False, True, False, True, False, False, False, False, False, False, False, True]
    assert r.valid.tolist() == [True] * 5 + [False] * 7 + [True]  # 20 -> 60 is 3 missing samples
    h = resample(t, np.array([0.0, 1.0, 2.0, 6.0]), np.array([0, 15, 25]), period_ns=10, max_interp=5, method="hold")
    assert h.values.tolist() == [0.0, 1.0, 2.0]


# --- the Dataset object -------------------------------------------------------------------------
@pytest.fixture
def rig_dataset(tmp_path) -> Dataset:
    path = tmp_path / "interactions.mcap"
    write_rig_log(path, n=200, segments=2, drop={(0, 50), *((0, k) for k in range(100, 110))})
    return ingest_log(path, IngestParams(max_interp_samples=2)).dataset()


def _same_metadata(a: Dataset, b: Dataset) -> None:
    assert a.ts == b.ts and a.units == b.units and a.inputs == b.inputs and a.outputs == b.outputs
    assert a.provenance.sources == b.provenance.sources
    assert {k: a.provenance.params[k] for k in b.provenance.params} == b.provenance.params


def test_metadata_survives_slicing_filtering_windowing_and_normalisation(rig_dataset):
    ds = rig_dataset
    assert ds.ts == 0.05 and ds.units["psi"] == "rad" and ds.units["u_m"] == "MU"
    assert ds.provenance.sources[0].name == "interactions" and len(ds.provenance.sources[0].sha256) == 64
    assert ds.provenance.params["ingest"]["max_interp_samples"] == 2 and ds.provenance.steps == ("ingest",)

    part = ds.slice(10, 100)
    _same_metadata(part, ds)
    assert len(part) == 100 and part.provenance.steps == ("ingest", "slice(10, 100)")
    seg1 = ds.filter(pl.col("segment") == 1)
    _same_metadata(seg1, ds)
    assert set(seg1.frame["segment"]) == {1}
    narrow = ds.select(["log", "segment", "run", "k", "psi", "u_m"])
    assert narrow.units == {"k": "sample", "psi": "rad", "u_m": "MU"} and narrow.inputs == ("u_m",)

    w = ds.windows(10, ["u_m", "psi"])
    assert w.ts == ds.ts and w.units == {"u_m": "MU", "psi": "rad"} and w.provenance.sources == ds.provenance.sources
    assert w.data.shape == (len(w), 10, 2) and w.column("psi").shape == (len(w), 10)

    stats = ds.fit_normalisation()
    assert stats.columns == ("u_m", "u_t", "psi", "phi")
    norm = ds.normalise(stats)
    _same_metadata(norm, ds)
    assert norm.normalisation == stats and norm.provenance.params["normalise"] == stats.to_dict()
    for c in stats.columns:
        assert abs(norm.frame[c].mean()) < 1e-12 and norm.frame[c].std(ddof=0) == pytest.approx(1.0)
    assert norm.windows(5).normalisation == stats
    back = norm.denormalise()
    assert back.normalisation is None
    for c in stats.columns:
        np.testing.assert_allclose(back.frame[c].to_numpy(), ds.frame[c].to_numpy(), rtol=0, atol=1e-12)
    with pytest.raises(DatasetError, match="already normalised"):
        norm.normalise(stats)
    with pytest.raises(DatasetError, match="not normalised"):
        ds.denormalise()


def test_parquet_round_trip_keeps_metadata_and_is_atomic(rig_dataset, tmp_path):
    norm = rig_dataset.normalise(rig_dataset.fit_normalisation())
    out = tmp_path / "out" / "interim.parquet"
    norm.to_parquet(out)
    assert sorted(p.name for p in out.parent.iterdir()) == ["interim.parquet"]  # no temporary file left
    back = Dataset.read_parquet(out)
    assert back.frame.equals(norm.frame) and back.frame.schema == norm.frame.schema
    assert back.metadata() == norm.metadata()
    assert back.normalisation == norm.normalisation
    assert back.denormalise().frame.equals(norm.denormalise().frame)
    plain = tmp_path / "plain.parquet"
    pl.DataFrame({"a": [1]}).write_parquet(plain)
    with pytest.raises(DatasetError, match=r"plain\.parquet: not a rigtwin dataset"):
        Dataset.read_parquet(plain)


def test_windows_never_cross_a_run_boundary(rig_dataset):
    ds = rig_dataset
    n = 20
    w = ds.windows(n, ["psi", "phi"])
    # runs: segment 0 has k 0..99 (k 50 filled) and 110..199, segment 1 has 0..199
    assert len(w) == (100 - n + 1) + (90 - n + 1) + (200 - n + 1)
    k = ds.frame["k"].to_numpy()
    run = ds.frame["run"].to_numpy()
    rows = w.start[:, None] + np.arange(n)
    assert np.all(np.diff(k[rows], axis=1) == 1) and np.all(run[rows] == run[rows[:, :1]])
    np.testing.assert_array_equal(w.column("psi"), ds.frame["psi"].to_numpy()[rows])
    strided = ds.windows(n, ["psi"], stride=10)
    assert len(strided) == 9 + 8 + 19 and np.all((strided.start[:3] - strided.start[0]) % 10 == 0)
    assert len(ds.windows(300, ["psi"])) == 0


def test_dataset_rejects_bad_metadata():
    f = table("a", seconds=1)
    with pytest.raises(DatasetError, match="ts: expected a sampling time > 0"):
        Dataset(f, 0.0)
    with pytest.raises(DatasetError, match="units name column 'nope'"):
        Dataset(f, TS, {"nope": "rad"})
    assert Dataset.from_frame(f).ts == pytest.approx(TS)
    with pytest.raises(DatasetError, match="t / k is not constant"):
        Dataset.from_frame(f.with_columns(pl.col("t") * pl.col("t")))
    with pytest.raises(DatasetError, match="ts differs"):
        Dataset.concat([Dataset(f, TS), Dataset(f, 0.01)])


def test_normalisation_centres_constant_columns():
    stats = Normalisation.fit(pl.DataFrame({"a": [2.0, 2.0], "b": [0.0, 2.0]}), ["a", "b"])
    assert stats.mean == {"a": 2.0, "b": 1.0} and stats.std == {"a": 1.0, "b": 1.0}


# --- splits ---------------------------------------------------------------------------------
def test_split_properties_no_overlap_guard_bands_ratios():
    tables = rig_tables() + [table(f"gen_{i:03d}", source="generated", seconds=600, seed=i) for i in range(3)]
    params = SplitParams(block_s=30.0, guard_s=1.0, seed=3)
    res = split_tables(tables, params)
    assert sorted(res) == ["generated", "rig"]
    g = int(round(params.guard_s / TS))
    for src, splits in res.items():
        inputs = {key for t in tables if t["source"][0] == src for key in keyset(Dataset.from_frame(t))}
        keys = {name: keyset(ds) for name, ds in splits.items()}
        # no sample in two splits, nothing invented
        assert not (keys["train"] & keys["val"]) and not (keys["train"] & keys["test"]) and not (keys["val"] & keys["test"])
        assert set().union(*keys.values()) <= inputs
        total = sum(len(ds) for ds in splits.values())
        dropped = len(inputs) - total
        for name, ratio in zip(SPLITS, params.ratios):
            assert len(splits[name]) > 0
            assert abs(len(splits[name]) / total - ratio) < 0.03, (src, name, len(splits[name]) / total)
        # guard bands: within a run, samples of different splits are more than guard_s apart
        labelled = pl.concat([ds.frame.select("log", "segment", "run", "k").with_columns(pl.lit(name).alias("split"))
                              for name, ds in splits.items()]).sort("log", "segment", "k")
        f = labelled.with_columns(
            (pl.col("k").diff().over("log", "segment", "run")).alias("dk"),
            (pl.col("split") != pl.col("split").shift().over("log", "segment", "run")).alias("changed"))
        changes = f.filter(pl.col("changed"))
        assert changes.height > 0 and changes["dk"].min() >= g + 1
        assert dropped == g * changes.height  # a band of exactly guard_s at each change, nothing else lost
        for ds in splits.values():
            assert ds.ts == TS and ds.units["psi"] == "rad" and ds.provenance.params["split"]["block_s"] == 30.0
            assert ds.frame["block"].dtype == pl.Int32


def test_split_windows_never_straddle_blocks_runs_or_splits():
    res = split_tables(rig_tables(), SplitParams(block_s=20.0, guard_s=0.5, seed=1))
    n = 25
    for ds in res["rig"].values():
        w = ds.windows(n, ["psi", "u_m"])
        assert len(w) > 0
        f = ds.frame
        rows = w.start[:, None] + np.arange(n)
        for col in ("log", "segment", "run", "block"):
            v = f[col].to_numpy()[rows]
            assert np.all(v == v[:, :1]), col
        assert np.all(np.diff(f["k"].to_numpy()[rows], axis=1) == 1)


def test_split_is_deterministic_for_a_seed():
    a = split_tables(rig_tables(), SplitParams(seed=7))
    b = split_tables(list(reversed(rig_tables())), SplitParams(seed=7))
    c = split_tables(rig_tables(), SplitParams(seed=8))
    for name in SPLITS:
        assert a["rig"][name].frame.equals(b["rig"][name].frame)
    assert any(not a["rig"][name].frame.equals(c["rig"][name].frame) for name in SPLITS)


def test_split_by_experiment_and_explicit_lists():
    res = split_tables(rig_tables(), SplitParams(by="experiment", seed=0))
    exps = {name: set(ds.frame["experiment"]) for name, ds in res["rig"].items()}
    assert sorted(len(e) for e in exps.values()) == [1, 1, 1]
    assert set().union(*exps.values()) == {"interactions", "elevation", "azimuth"}
    pinned = SplitParams(by="experiment", explicit={"train": ("interactions",), "val": ("elevation",),
                                                    "test": ("azimuth",)})
    res = split_tables(rig_tables(), pinned)
    assert {name: set(ds.frame["experiment"]) for name, ds in res["rig"].items()} == {
        "train": {"interactions"}, "val": {"elevation"}, "test": {"azimuth"}}
    assert len(res["rig"]["test"]) == 4 * 2400 and res["rig"]["test"].provenance.sources[0].name == "azimuth"
    # by segment, a pinned experiment goes whole to its split; the others are cut into blocks
    mixed = split_tables(rig_tables(), SplitParams(explicit={"test": ("azimuth",)}))
    assert set(mixed["rig"]["test"].frame["experiment"]) >= {"azimuth"}
    assert "azimuth" not in set(mixed["rig"]["train"].frame["experiment"]) | set(mixed["rig"]["val"].frame["experiment"])
    with pytest.raises(DatasetError, match=r"split\.explicit: 'azimut' names no experiment \(split\.by is experiment\)"):
        split_tables(rig_tables(), SplitParams(by="experiment", explicit={"test": ("azimut",)}))


def test_split_raises_on_too_little_data():
    with pytest.raises(DatasetError, match=r"source rig: too little data for the ratios \[0\.7, 0\.15, 0\.15\].*"
                                           r"1 block\(s\) of about 30 s.*\['val', 'test'\] need one each"):
        split_tables([table("short", seconds=40)], SplitParams(block_s=30.0))
    with pytest.raises(DatasetError, match=r"source rig: too little data.*2 log\(s\)"):
        split_tables([table("a", seconds=40), table("b", seconds=40)], SplitParams(by="log"))
    # three blocks are enough: one each
    res = split_tables([table("ok", seconds=90)], SplitParams(block_s=30.0))
    assert all(len(ds) > 0 for ds in res["rig"].values())


def test_split_params_are_strict():
    with pytest.raises(ConfigError, match=r"split\.ratios: expected shares summing to 1"):
        SplitParams(ratios=(0.5, 0.2, 0.2))
    with pytest.raises(ConfigError, match=r"params\.yaml: split\.by: expected one of \['segment', 'log', 'experiment'\]"):
        from_mapping(SplitParams, {"by": "sample"}, "params.yaml: split")
    with pytest.raises(ConfigError, match=r"split\.explicit\.dev: unknown split"):
        SplitParams(explicit={"dev": ("x",)})
    p = from_mapping(SplitParams, {"ratios": [0.8, 0.1, 0.1], "explicit": {"test": ["azimuth"]}}, "params.yaml: split")
    assert p.ratios == (0.8, 0.1, 0.1) and p.explicit == {"test": ("azimuth",)}


def test_end_to_end_ingest_split_manifest(tmp_path):
    logs = {}
    for i, name in enumerate(("interactions", "elevation")):
        path = tmp_path / "raw" / f"{name}.mcap"
        path.parent.mkdir(exist_ok=True)
        write_rig_log(path, n=600, segments=2, name=name, drop={(0, 100 + i)})
        logs[name] = path
    gen = tmp_path / "gen" / "gen_000.mcap"
    gen.parent.mkdir()
    write_rig_log(gen, n=900, with_sim=True, source="generator")
    results = [ingest_log(p) for p in [*logs.values(), gen]]
    res = split_tables([r.dataset() for r in results], SplitParams(block_s=5.0, guard_s=0.5))
    hashes = {r.log: r.sha256 for r in results}
    manifest = write_splits(res, tmp_path / "datasets", hashes)
    out = tmp_path / "datasets"
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == [
        "generated/test.parquet", "generated/train.parquet", "generated/val.parquet", "manifest.json",
        "rig/test.parquet", "rig/train.parquet", "rig/val.parquet"]
    assert json.loads((out / "manifest.json").read_text()) == manifest
    assert manifest["source_logs"] == {name: hashlib.sha256(p.read_bytes()).hexdigest()
                                       for name, p in {**logs, "gen_000": gen}.items()}
    assert manifest["params"]["block_s"] == 5.0
    for src in ("rig", "generated"):
        for name in SPLITS:
            entry = manifest["splits"][src][name]
            path = out / entry["path"]
            assert entry["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()
            back = Dataset.read_parquet(path)
            assert entry["rows"] == len(back) == len(res[src][name]) > 0
            assert entry["experiments"] == sorted(set(back.frame["experiment"]))
            assert back.metadata() == res[src][name].metadata()
            assert all(manifest["source_logs"][log] == sha for log, sha in entry["sources"].items())
    assert "true_psi" in Dataset.read_parquet(out / "generated/train.parquet").columns


def test_docs_example_runs(monkeypatch):
    """The Python example of docs/datasets.md runs as written (from the repository root)."""
    root = Path(__file__).resolve().parents[1]
    text = (root / "docs" / "datasets.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert blocks, "docs/datasets.md has no python example"
    monkeypatch.chdir(root)
    for code in blocks:
        exec(compile(code, "docs/datasets.md", "exec"), {})
