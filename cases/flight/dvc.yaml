# The flight case's pipeline (docs/flight.md). Its stages run from the repository root (wdir ../..);
# outputs live under datasets/flight, models/flight and reports/, apart from the other cases'.
# `python -m pipeline.codedeps --update cases/flight/dvc.yaml` rewrites the code deps.
stages:
  flight_generate:
    wdir: ../..
    cmd: python -m pipeline.stages.flight_generate cases/flight/params.yaml datasets/flight/hover
    params:
      - cases/flight/params.yaml:
          - profile
          - flight.hover
          - flight.sizes
    deps:
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/caseparams.py
      - pipeline/cbuild.py
      - pipeline/config.py
      - pipeline/datasets
      - pipeline/errors.py
      - pipeline/flight/__init__.py
      - pipeline/flight/bptt.py
      - pipeline/flight/case.py
      - pipeline/flight/catalog.py
      - pipeline/flight/fit.py
      - pipeline/flight/kernel.py
      - pipeline/flight/linear.py
      - pipeline/flight/params.py
      - pipeline/flight/px4.py
      - pipeline/flight/recurrence.c
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/importer.py
      - pipeline/logs/info.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/ulog.py
      - pipeline/logs/writer.py
      - pipeline/models
      - pipeline/plants
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/flight_generate.py
    outs:
      - datasets/flight/hover
  flight_import:
    wdir: ../..
    cmd: python -m pipeline.stages.flight_import cases/flight/params.yaml datasets/flight/px4
    params:
      - cases/flight/params.yaml:
          - profile
          - flight.px4.log
          - flight.px4.sha256
          - flight.sizes
    deps:
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/caseparams.py
      - pipeline/cbuild.py
      - pipeline/config.py
      - pipeline/datasets
      - pipeline/errors.py
      - pipeline/flight/__init__.py
      - pipeline/flight/bptt.py
      - pipeline/flight/case.py
      - pipeline/flight/catalog.py
      - pipeline/flight/fit.py
      - pipeline/flight/kernel.py
      - pipeline/flight/linear.py
      - pipeline/flight/params.py
      - pipeline/flight/px4.py
      - pipeline/flight/recurrence.c
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/importer.py
      - pipeline/logs/info.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/ulog.py
      - pipeline/logs/writer.py
      - pipeline/models
      - pipeline/plants
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/flight_import.py
    outs:
      - datasets/flight/px4
  flight_ingest:
    wdir: ../..
    cmd: python -m pipeline.stages.flight_ingest cases/flight/params.yaml datasets/flight/hover datasets/flight/px4
      datasets/flight/records
    params:
      - cases/flight/params.yaml:
          - profile
          - flight.networks
          - flight.hover
          - flight.px4
          - flight.sizes
    deps:
      - datasets/flight/hover
      - datasets/flight/px4
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/caseparams.py
      - pipeline/cbuild.py
      - pipeline/config.py
      - pipeline/datasets
      - pipeline/errors.py
      - pipeline/flight/__init__.py
      - pipeline/flight/bptt.py
      - pipeline/flight/case.py
      - pipeline/flight/catalog.py
      - pipeline/flight/fit.py
      - pipeline/flight/kernel.py
      - pipeline/flight/linear.py
      - pipeline/flight/params.py
      - pipeline/flight/px4.py
      - pipeline/flight/recurrence.c
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/importer.py
      - pipeline/logs/info.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/ulog.py
      - pipeline/logs/writer.py
      - pipeline/models
      - pipeline/plants
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/flight_ingest.py
    outs:
      - datasets/flight/records
  flight_tune:
    wdir: ../..
    cmd: python -m pipeline.stages.flight_tune cases/flight/params.yaml datasets/flight/records models/flight_tuned.json
    params:
      - cases/flight/params.yaml:
          - profile
          - flight.mode
          - flight.val_every
          - flight.families
          - flight.networks
          - flight.tune
          - flight.sizes
    deps:
      - datasets/flight/records
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/caseparams.py
      - pipeline/cbuild.py
      - pipeline/config.py
      - pipeline/datasets
      - pipeline/errors.py
      - pipeline/flight/__init__.py
      - pipeline/flight/bptt.py
      - pipeline/flight/case.py
      - pipeline/flight/catalog.py
      - pipeline/flight/fit.py
      - pipeline/flight/kernel.py
      - pipeline/flight/linear.py
      - pipeline/flight/params.py
      - pipeline/flight/px4.py
      - pipeline/flight/recurrence.c
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/importer.py
      - pipeline/logs/info.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/ulog.py
      - pipeline/logs/writer.py
      - pipeline/models
      - pipeline/plants
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/flight_tune.py
    outs:
      - models/flight_tuned.json
  flight_train:
    wdir: ../..
    cmd: python -m pipeline.stages.flight_train cases/flight/params.yaml datasets/flight/records models/flight
      --tuned models/flight_tuned.json
    params:
      - cases/flight/params.yaml:
          - profile
          - flight.mode
          - flight.threads
          - flight.val_every
          - flight.families
          - flight.networks
          - flight.sizes
    deps:
      - datasets/flight/records
      - models/flight_tuned.json
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/caseparams.py
      - pipeline/cbuild.py
      - pipeline/config.py
      - pipeline/datasets
      - pipeline/errors.py
      - pipeline/flight/__init__.py
      - pipeline/flight/bptt.py
      - pipeline/flight/case.py
      - pipeline/flight/catalog.py
      - pipeline/flight/fit.py
      - pipeline/flight/kernel.py
      - pipeline/flight/linear.py
      - pipeline/flight/params.py
      - pipeline/flight/px4.py
      - pipeline/flight/recurrence.c
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/importer.py
      - pipeline/logs/info.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/ulog.py
      - pipeline/logs/writer.py
      - pipeline/models
      - pipeline/plants
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/flight_train.py
    outs:
      - models/flight
  flight_validate:
    wdir: ../..
    cmd: python -m pipeline.stages.flight_validate cases/flight/params.yaml datasets/flight/records models/flight
      reports/metrics/flight.json reports/flight/predictions.npz
    params:
      - cases/flight/params.yaml:
          - profile
          - flight.families
          - flight.networks
          - flight.sizes
    deps:
      - datasets/flight/records
      - models/flight
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/caseparams.py
      - pipeline/cbuild.py
      - pipeline/config.py
      - pipeline/datasets
      - pipeline/errors.py
      - pipeline/flight/__init__.py
      - pipeline/flight/bptt.py
      - pipeline/flight/case.py
      - pipeline/flight/catalog.py
      - pipeline/flight/fit.py
      - pipeline/flight/kernel.py
      - pipeline/flight/linear.py
      - pipeline/flight/params.py
      - pipeline/flight/px4.py
      - pipeline/flight/recurrence.c
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/importer.py
      - pipeline/logs/info.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/ulog.py
      - pipeline/logs/writer.py
      - pipeline/models
      - pipeline/plants
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/flight_validate.py
    outs:
      - reports/flight/predictions.npz
    metrics:
      - reports/metrics/flight.json:
          cache: false
  flight_report:
    wdir: ../..
    cmd: python -m pipeline.stages.flight_report reports/metrics/flight.json reports/flight/predictions.npz
      datasets/flight/records/data.json reports/flight.html
    deps:
      - datasets/flight/records
      - reports/flight/predictions.npz
      - reports/metrics/flight.json
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/codedeps.py
      - pipeline/config.py
      - pipeline/datasets
      - pipeline/errors.py
      - pipeline/flight/__init__.py
      - pipeline/flight/catalog.py
      - pipeline/flight/px4.py
      - pipeline/flight/recurrence.c
      - pipeline/flight/report.py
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
      - pipeline/plants
      - pipeline/reports
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/flight_report.py
      - pipeline/validation/__init__.py
      - pipeline/validation/nstep.py
      - pipeline/validation/study.py
    outs:
      - reports/flight.html
