# The benchmarks case's pipeline (docs/benchmarks.md). Its stages run from the repository root
# (wdir ../..); outputs live under datasets/sysid, models/sysid and reports/, apart from the CE 150
# case's. `python -m pipeline.codedeps --update cases/benchmarks/dvc.yaml` rewrites the code deps.
stages:
  sysid_import:
    wdir: ../..
    cmd: python -m pipeline.stages.sysid_import cases/benchmarks/params.yaml datasets/sysid/records
    params:
      - cases/benchmarks/params.yaml:
          - profile
          - benchmarks.data
          - benchmarks.sizes
    deps:
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/info.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/writer.py
      - pipeline/models
      - pipeline/plants/__init__.py
      - pipeline/plants/base.py
      - pipeline/plants/ce150
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/sysid_import.py
      - pipeline/sysid/__init__.py
      - pipeline/sysid/case.py
      - pipeline/sysid/catalog.py
      - pipeline/sysid/fit.py
      - pipeline/sysid/models.py
      - pipeline/sysid/params.py
      - pipeline/sysid/records.py
      - pipeline/sysid/source.py
    outs:
      - datasets/sysid/records
  sysid_split:
    wdir: ../..
    cmd: python -m pipeline.stages.sysid_split cases/benchmarks/params.yaml datasets/sysid/records datasets/sysid/split.json
    params:
      - cases/benchmarks/params.yaml:
          - benchmarks.setup
    deps:
      - datasets/sysid/records
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/info.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/writer.py
      - pipeline/models
      - pipeline/plants/__init__.py
      - pipeline/plants/base.py
      - pipeline/plants/ce150
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/sysid_split.py
      - pipeline/sysid/__init__.py
      - pipeline/sysid/case.py
      - pipeline/sysid/catalog.py
      - pipeline/sysid/fit.py
      - pipeline/sysid/models.py
      - pipeline/sysid/params.py
      - pipeline/sysid/records.py
      - pipeline/sysid/source.py
    outs:
      - datasets/sysid/split.json
  sysid_train:
    wdir: ../..
    cmd: python -m pipeline.stages.sysid_train cases/benchmarks/params.yaml datasets/sysid/records datasets/sysid/split.json models/sysid
    params:
      - cases/benchmarks/params.yaml:
          - profile
          - benchmarks.seeds
          - benchmarks.val_every
          - benchmarks.setup
          - benchmarks.sizes
    deps:
      - datasets/sysid/records
      - datasets/sysid/split.json
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/info.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/writer.py
      - pipeline/models
      - pipeline/plants/__init__.py
      - pipeline/plants/base.py
      - pipeline/plants/ce150
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/sysid_train.py
      - pipeline/sysid/__init__.py
      - pipeline/sysid/case.py
      - pipeline/sysid/catalog.py
      - pipeline/sysid/fit.py
      - pipeline/sysid/models.py
      - pipeline/sysid/params.py
      - pipeline/sysid/records.py
      - pipeline/sysid/source.py
    outs:
      - models/sysid
  sysid_evaluate:
    wdir: ../..
    cmd: python -m pipeline.stages.sysid_evaluate cases/benchmarks/params.yaml datasets/sysid/records models/sysid reports/benchmarks.json reports/sysid/predictions.npz --peers reports/benchmarks_peers.json
    params:
      - cases/benchmarks/params.yaml:
          - profile
          - benchmarks.seeds
          - benchmarks.sizes
    deps:
      - datasets/sysid/records
      - models/sysid
      - reports/benchmarks_peers.json    # benchmarks/sysid_peers.py --json-out (committed; docs/benchmarks.md)
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/info.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/writer.py
      - pipeline/models
      - pipeline/plants/__init__.py
      - pipeline/plants/base.py
      - pipeline/plants/ce150
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/sysid_evaluate.py
      - pipeline/sysid/__init__.py
      - pipeline/sysid/case.py
      - pipeline/sysid/catalog.py
      - pipeline/sysid/evaluate.py
      - pipeline/sysid/fit.py
      - pipeline/sysid/models.py
      - pipeline/sysid/params.py
      - pipeline/sysid/records.py
      - pipeline/sysid/source.py
    metrics:
      - reports/benchmarks.json:
          cache: false
    outs:
      - reports/sysid/predictions.npz
  sysid_report:
    wdir: ../..
    cmd: python -m pipeline.stages.sysid_report reports/benchmarks.json reports/sysid/predictions.npz reports/benchmarks.html
    deps:
      - reports/benchmarks.json
      - reports/sysid/predictions.npz
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/codedeps.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/plants/__init__.py
      - pipeline/plants/base.py
      - pipeline/plants/ce150
      - pipeline/reports
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/sysid_report.py
      - pipeline/sysid/__init__.py
      - pipeline/sysid/catalog.py
      - pipeline/sysid/report.py
      - pipeline/sysid/source.py
      - pipeline/validation/__init__.py
      - pipeline/validation/nstep.py
      - pipeline/validation/study.py
    outs:
      - reports/benchmarks.html
