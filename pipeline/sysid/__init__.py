"""Public system-identification benchmarks (nonlinearbenchmark.org) through rigtwin's pipeline.

:mod:`~pipeline.sysid.catalog` (files, hashes, splits, units, published figures),
:mod:`~pipeline.sysid.source` (verified files through the official loader),
:mod:`~pipeline.sysid.records` (records to and from MCAP), :mod:`~pipeline.sysid.models` and
:mod:`~pipeline.sysid.fit` (the models and their simulation-loss training),
:mod:`~pipeline.sysid.scoring` (the benchmark's simulation RMSE). docs/benchmarks.md.
"""
