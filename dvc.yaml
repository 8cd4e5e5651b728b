# The rigtwin pipeline. Every stage is a thin `python -m pipeline.stages.<name>` call with path
# arguments; `params:` lists the keys it reads, `deps:` its data and every package file its code
# can load: `python -m pipeline.codedeps pipeline.stages.<name>` prints those lines,
# `python -m pipeline.codedeps --update dvc.yaml` rewrites them in place, and
# tests/test_dvc_deps.py fails when they no longer cover the code (pipeline/codedeps.py).
stages:
  generate:
    cmd: python -m pipeline.stages.generate params.yaml datasets/generated/logs
    params:
      - profile
      - generate.designs
      - generate.seed
      - generate.noise_std_deg
      - generate.counts_per_rev
      - generate.sizes
      - logs.compression
      - logs.chunk_size
    deps:
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/experiments
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/info.py
      - pipeline/logs/params.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/writer.py
      - pipeline/plants/__init__.py
      - pipeline/plants/base.py
      - pipeline/plants/ce150
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/generate.py
    outs:
      - datasets/generated/logs

  record:
    cmd: python -m pipeline.stages.record params.yaml datasets/raw/virtual
    params:
      - profile
      - record.experiments
      - record.seed
      - record.sizes
      - rig.truth
      - logs.compression
      - logs.chunk_size
      - logs.flush_interval_s
      - logs.fsync_interval_s
    deps:
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/config.py
      - pipeline/errors.py
      - pipeline/experiments/__init__.py
      - pipeline/experiments/controller.py
      - pipeline/experiments/designs
      - pipeline/experiments/designs.py
      - pipeline/experiments/excitation.py
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/info.py
      - pipeline/logs/params.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/writer.py
      - pipeline/plants/__init__.py
      - pipeline/plants/base.py
      - pipeline/plants/ce150
      - pipeline/rig/__init__.py
      - pipeline/rig/link.py
      - pipeline/rig/logger.py
      - pipeline/rig/params.py
      - pipeline/rig/process.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/rig/virtual.py
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/record.py
    outs:
      - datasets/raw/virtual

  inventory:
    cmd: python -m pipeline.stages.inventory datasets/raw reports/metrics/logs.json
    deps:
      - datasets/raw
      - pipeline/__init__.py
      - pipeline/atomic.py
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
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/inventory.py
    metrics:
      - reports/metrics/logs.json:
          cache: false

  ingest:
    cmd: python -m pipeline.stages.ingest params.yaml datasets/interim reports/metrics/ingest.json datasets/generated/logs datasets/raw
    params:
      - ingest.max_interp_samples
      - ingest.ts_rtol
      - ingest.encoder_tol_counts
      - ingest.map
    deps:
      - datasets/generated/logs
      - datasets/raw
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/config.py
      - pipeline/datasets
      - pipeline/errors.py
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/discovery.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/info.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/writer.py
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/ingest.py
    outs:
      - datasets/interim
    metrics:
      - reports/metrics/ingest.json:
          cache: false

  reconstruct:
    cmd: python -m pipeline.stages.reconstruct params.yaml datasets/interim datasets/states reports/metrics/reconstruct.json
    params:
      - reconstruct.q_std
      - reconstruct.r_std
      - reconstruct.p0_std
      - reconstruct.substeps
      - reconstruct.r_std_rig
    deps:
      - datasets/interim
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/config.py
      - pipeline/datasets
      - pipeline/errors.py
      - pipeline/estimation/__init__.py
      - pipeline/estimation/ekf.py
      - pipeline/estimation/runs.py
      - pipeline/estimation/tables.py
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
      - pipeline/plants/__init__.py
      - pipeline/plants/base.py
      - pipeline/plants/ce150
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/reconstruct.py
    outs:
      - datasets/states
    metrics:
      - reports/metrics/reconstruct.json:
          cache: false

  split:
    cmd: python -m pipeline.stages.split params.yaml datasets/states datasets
    params:
      - split.ratios
      - split.seed
      - split.by
      - split.block_s
      - split.guard_s
      - split.explicit
    deps:
      - datasets/states
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/config.py
      - pipeline/datasets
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
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/split.py
    outs:
      - datasets/generated/train.parquet
      - datasets/generated/val.parquet
      - datasets/generated/test.parquet
      - datasets/rig/train.parquet
      - datasets/rig/val.parquet
      - datasets/rig/test.parquet
      - datasets/manifest.json

  tune:
    # reports/tuning_chunks/ (git-ignored, not an output) keeps the finished chunks of an interrupted
    # search: rerunning the stage resumes there; a changed search starts afresh
    cmd: python -m pipeline.stages.tune params.yaml datasets reports/tuning models/tuned.json reports/metrics/tuning.json reports/tuning_chunks
    params:
      - profile
      - tune
    deps:
      - datasets/generated/train.parquet
      - datasets/generated/val.parquet
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/codedeps.py
      - pipeline/config.py
      - pipeline/datasets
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
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/tune.py
      - pipeline/training/__init__.py
      - pipeline/training/data.py
      - pipeline/training/engine.py
      - pipeline/training/errors.py
      - pipeline/training/kernel_choice.py
      - pipeline/training/losses.py
      - pipeline/training/native.py
      - pipeline/training/population.py
      - pipeline/training/population_kernel.c
      - pipeline/tuning/__init__.py
      - pipeline/tuning/executors.py
      - pipeline/tuning/plots.py
      - pipeline/tuning/progress.py
      - pipeline/tuning/runner.py
      - pipeline/tuning/search.py
      - pipeline/tuning/space.py
      - pipeline/tuning/store.py
      - pipeline/validation/__init__.py
      - pipeline/validation/nstep.py
    outs:
      - reports/tuning
      - models/tuned.json
    metrics:
      - reports/metrics/tuning.json:
          cache: false

  train:
    cmd: python -m pipeline.stages.train params.yaml datasets models/${train.family} reports/metrics/train.json reports/train --tuned models/tuned.json
    params:
      - profile
      - train
    deps:
      - datasets/generated/train.parquet
      - datasets/generated/val.parquet
      - datasets/rig/train.parquet
      - datasets/rig/val.parquet
      - models/tuned.json
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/config.py
      - pipeline/datasets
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
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/train.py
      - pipeline/training
    outs:
      - models/${train.family}
      - reports/train
    metrics:
      - reports/metrics/train.json:
          cache: false

  identify:
    # the gray box of the comparison: CE150Params fitted to the rig's train split, chosen on val
    cmd: python -m pipeline.stages.identify params.yaml datasets models/graybox reports/metrics/identify.json
    params:
      - profile
      - identify
      - reconstruct
    deps:
      - datasets/rig/train.parquet
      - datasets/rig/val.parquet
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/config.py
      - pipeline/datasets
      - pipeline/errors.py
      - pipeline/estimation/__init__.py
      - pipeline/estimation/ekf.py
      - pipeline/estimation/runs.py
      - pipeline/estimation/tables.py
      - pipeline/identification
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
      - pipeline/plants/__init__.py
      - pipeline/plants/base.py
      - pipeline/plants/ce150
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/identify.py
      - pipeline/validation/__init__.py
      - pipeline/validation/causal.py
      - pipeline/validation/nstep.py
    outs:
      - models/graybox
    metrics:
      - reports/metrics/identify.json:
          cache: false

  validate:
    cmd: python -m pipeline.stages.validate params.yaml datasets models/${train.family} reports/metrics/validation.json reports/validation --graybox models/graybox
    params:
      - validate
      - rig.truth
      - reconstruct        # the causal start: the forward EKF's noise settings
    deps:
      - datasets/rig/test.parquet
      - datasets/generated/test.parquet
      - models/${train.family}
      - models/graybox
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/config.py
      - pipeline/datasets
      - pipeline/errors.py
      - pipeline/estimation/__init__.py
      - pipeline/estimation/ekf.py
      - pipeline/estimation/runs.py
      - pipeline/estimation/tables.py
      - pipeline/identification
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
      - pipeline/rig/__init__.py
      - pipeline/rig/params.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/validate.py
      - pipeline/validation/__init__.py
      - pipeline/validation/causal.py
      - pipeline/validation/evaluate.py
      - pipeline/validation/nstep.py
      - pipeline/validation/params.py
    outs:
      - reports/validation
    metrics:
      - reports/metrics/validation.json:
          cache: false

  design:
    # seed 000 section 4: polynomial, LQI and MPC from the black box (shipped) and the gray box (compared)
    cmd: python -m pipeline.stages.design params.yaml models/${train.family} models/graybox models/controllers reports/metrics/design.json
    params:
      - design.grid
      - design.zero_states
      - design.q_op
      - design.u_low
      - design.u_high
      - design.polynomial
      - design.lqi
      - design.ekf
      - design.mpc
    deps:
      - models/${train.family}
      - models/graybox
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/config.py
      - pipeline/control/__init__.py
      - pipeline/control/csrc
      - pipeline/control/design.py
      - pipeline/control/lqi.py
      - pipeline/control/model.py
      - pipeline/control/operating.py
      - pipeline/control/params.py
      - pipeline/control/polynomial.py
      - pipeline/datasets
      - pipeline/errors.py
      - pipeline/estimation/__init__.py
      - pipeline/estimation/ekf.py
      - pipeline/estimation/runs.py
      - pipeline/estimation/tables.py
      - pipeline/identification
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
      - pipeline/rig/__init__.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/design.py
      - pipeline/validation/__init__.py
      - pipeline/validation/causal.py
      - pipeline/validation/nstep.py
    outs:
      - models/controllers
    metrics:
      - reports/metrics/design.json:
          cache: false

  evaluate:
    # each accepted design in closed loop with the identified gray box (seed 000 Tables 3-5, "simulation")
    cmd: python -m pipeline.stages.evaluate params.yaml models/controllers models/${train.family} models/graybox reports/metrics/control.json reports/control datasets/closed_loop
    params:
      - profile
      - design.evaluate
      - design.u_low
      - design.u_high
      - rig
    deps:
      - models/controllers
      - models/${train.family}
      - models/graybox
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/cbuild.py
      - pipeline/config.py
      - pipeline/control/__init__.py
      - pipeline/control/closed_loop.py
      - pipeline/control/cmpc.py
      - pipeline/control/csrc
      - pipeline/control/ctables.py
      - pipeline/control/image.py
      - pipeline/control/lqi.py
      - pipeline/control/model.py
      - pipeline/control/mpc.py
      - pipeline/control/on_rig.py
      - pipeline/control/operating.py
      - pipeline/control/params.py
      - pipeline/control/polynomial.py
      - pipeline/datasets
      - pipeline/errors.py
      - pipeline/estimation/__init__.py
      - pipeline/estimation/ekf.py
      - pipeline/estimation/runs.py
      - pipeline/estimation/tables.py
      - pipeline/experiments/__init__.py
      - pipeline/experiments/controller.py
      - pipeline/experiments/designs
      - pipeline/experiments/designs.py
      - pipeline/experiments/excitation.py
      - pipeline/identification
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/info.py
      - pipeline/logs/params.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/writer.py
      - pipeline/models
      - pipeline/plants/__init__.py
      - pipeline/plants/base.py
      - pipeline/plants/ce150
      - pipeline/rig
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/evaluate.py
      - pipeline/validation/__init__.py
      - pipeline/validation/causal.py
      - pipeline/validation/nstep.py
    outs:
      - reports/control
      - datasets/closed_loop
    metrics:
      - reports/metrics/control.json:
          cache: false

  deploy:
    # the controller bundle (dist/bundle): tables, model.onnx, C99 for the rig's MCU verified in float32, test vectors
    cmd: python -m pipeline.stages.deploy params.yaml models/controllers models/${train.family} models/graybox reports/metrics/validation.json reports/metrics/control.json dist/bundle reports/metrics/deploy.json
    params:
      - deploy
      - design.evaluate
      - design.u_low
      - design.u_high
    deps:
      - models/controllers
      - models/${train.family}
      - models/graybox
      - reports/metrics/validation.json
      - reports/metrics/control.json
      - pipeline/__init__.py
      - pipeline/atomic.py
      - pipeline/cbuild.py
      - pipeline/config.py
      - pipeline/control/__init__.py
      - pipeline/control/ccontrol.py
      - pipeline/control/closed_loop.py
      - pipeline/control/cmpc.py
      - pipeline/control/csrc
      - pipeline/control/ctables.py
      - pipeline/control/image.py
      - pipeline/control/lqi.py
      - pipeline/control/model.py
      - pipeline/control/mpc.py
      - pipeline/control/on_rig.py
      - pipeline/control/operating.py
      - pipeline/control/params.py
      - pipeline/control/polynomial.py
      - pipeline/datasets
      - pipeline/deploy/__init__.py
      - pipeline/deploy/bundle.py
      - pipeline/deploy/codegen.py
      - pipeline/deploy/params.py
      - pipeline/deploy/release.py
      - pipeline/deploy/target.py
      - pipeline/errors.py
      - pipeline/estimation/__init__.py
      - pipeline/estimation/ekf.py
      - pipeline/estimation/runs.py
      - pipeline/estimation/tables.py
      - pipeline/experiments/__init__.py
      - pipeline/experiments/designs
      - pipeline/experiments/designs.py
      - pipeline/experiments/excitation.py
      - pipeline/identification
      - pipeline/logs/__init__.py
      - pipeline/logs/container.py
      - pipeline/logs/conventions.py
      - pipeline/logs/decoders.py
      - pipeline/logs/export.py
      - pipeline/logs/fastpath.py
      - pipeline/logs/info.py
      - pipeline/logs/params.py
      - pipeline/logs/reader.py
      - pipeline/logs/recovery.py
      - pipeline/logs/writer.py
      - pipeline/models
      - pipeline/plants/__init__.py
      - pipeline/plants/base.py
      - pipeline/plants/ce150
      - pipeline/rig/__init__.py
      - pipeline/rig/hostloop.py
      - pipeline/rig/link.py
      - pipeline/rig/logger.py
      - pipeline/rig/protocol.py
      - pipeline/rig/streams.py
      - pipeline/rig/upload.py
      - pipeline/signals
      - pipeline/stages/__init__.py
      - pipeline/stages/common.py
      - pipeline/stages/deploy.py
      - pipeline/validation/__init__.py
      - pipeline/validation/causal.py
      - pipeline/validation/nstep.py
    outs:
      - dist/bundle
    metrics:
      - reports/metrics/deploy.json:
          cache: false

  report:
    cmd: python -m pipeline.stages.report . reports/index.html
    params:
      - profile
    deps:
      - reports/metrics/logs.json
      - reports/metrics/ingest.json
      - reports/metrics/reconstruct.json
      - reports/metrics/tuning.json
      - reports/metrics/train.json
      - reports/metrics/validation.json
      - reports/metrics/identify.json
      - reports/metrics/study.json      # make study's (committed; the report says when it is stale)
      - reports/metrics/design.json
      - reports/metrics/control.json
      - reports/metrics/deploy.json
      - reports/control
      - studies/ce150.yaml
      - reports/tuning
      - reports/validation
      - reports/train
      - datasets/manifest.json
      - datasets/states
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
      - pipeline/stages/report.py
      - pipeline/validation/__init__.py
      - pipeline/validation/nstep.py
      - pipeline/validation/study.py
    outs:
      - reports/index.html

plots:
  - reports/tuning/points.csv:   # the tuning search: score vs weights (and error) per network
      x: weights
      y: score
      template: scatter
  - reports/train/plots/metrics: {x: step}
  - reports/validation/horizon.csv:   # n-step MSE vs horizon (validate stage)
      x: horizon
      y: [black_box_psi, gray_box_psi, black_box_phi, gray_box_phi]
      template: linear   # the dvclive curves of the train stage (pretrain/, finetune/)
