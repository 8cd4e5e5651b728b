"""Public system-identification benchmarks (nonlinearbenchmark.org) through rigtwin's pipeline.

:mod:`~pipeline.sysid.catalog` (files, hashes, splits, units, published figures),
:mod:`~pipeline.sysid.source` (verified files through the official loader),
:mod:`~pipeline.sysid.records` (records to and from MCAP), :mod:`~pipeline.sysid.models` and
:mod:`~pipeline.sysid.fit` (the models, their simulation-loss training and the benchmark's
simulation RMSE), :mod:`~pipeline.sysid.case` (import, split, train),
:mod:`~pipeline.sysid.evaluate` (the official test sets), :mod:`~pipeline.sysid.report` (the page).
docs/benchmarks.md.
"""
