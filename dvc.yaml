# The rigtwin pipeline. Every stage is a thin `python -m pipeline.stages.<name>` call with path
# arguments; `params:` lists the keys it reads, `deps:` the package modules it imports. Later
# issues add tune, validate, design, evaluate, deploy, report.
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
      - logs.flush_interval_s
    deps:
      - pipeline/stages/generate.py
      - pipeline/plants
      - pipeline/experiments
      - pipeline/rig/streams.py
      - pipeline/logs/writer.py
      - pipeline/logs/conventions.py
      - pipeline/config.py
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
      - pipeline/stages/record.py
      - pipeline/rig
      - pipeline/plants
      - pipeline/experiments
      - pipeline/logs/writer.py
      - pipeline/logs/conventions.py
      - pipeline/config.py
      - pipeline/cli.py
    outs:
      - datasets/raw/virtual

  inventory:
    cmd: python -m pipeline.stages.inventory datasets/raw reports/metrics/logs.json
    deps:
      - datasets/raw
      - pipeline/stages/inventory.py
      - pipeline/stages/common.py
      - pipeline/logs/info.py
      - pipeline/logs/container.py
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
      - pipeline/stages/ingest.py
      - pipeline/stages/common.py
      - pipeline/datasets
      - pipeline/signals
      - pipeline/logs
      - pipeline/rig/streams.py
      - pipeline/config.py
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
      - pipeline/stages/reconstruct.py
      - pipeline/stages/common.py
      - pipeline/estimation
      - pipeline/plants
      - pipeline/datasets
      - pipeline/config.py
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
      - pipeline/stages/split.py
      - pipeline/stages/common.py
      - pipeline/datasets
      - pipeline/config.py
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
      - pipeline/stages/tune.py
      - pipeline/stages/common.py
      # the code a chunk runs (pipeline/stages/tune.py: CHUNK_CODE, hashed into the search fingerprint),
      # the compiled population kernel's source included
      - pipeline/tuning
      - pipeline/training
      - pipeline/models
      - pipeline/validation
      - pipeline/plants
      - pipeline/datasets
      - pipeline/config.py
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
      - pipeline/stages/train.py
      - pipeline/stages/common.py
      - pipeline/models
      - pipeline/training
      - pipeline/datasets
      - pipeline/config.py
    outs:
      - models/${train.family}
      - reports/train
    metrics:
      - reports/metrics/train.json:
          cache: false

  validate:
    cmd: python -m pipeline.stages.validate params.yaml datasets models/${train.family} reports/metrics/validation.json reports/validation
    params:
      - validate
      - rig.truth
    deps:
      - datasets/rig/test.parquet
      - datasets/generated/test.parquet
      - models/${train.family}
      - pipeline/stages/validate.py
      - pipeline/stages/common.py
      - pipeline/validation
      - pipeline/models
      - pipeline/plants
      - pipeline/datasets
      - pipeline/config.py
    outs:
      - reports/validation
    metrics:
      - reports/metrics/validation.json:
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
      - reports/tuning
      - reports/validation
      - reports/train
      - datasets/manifest.json
      - datasets/states
      - pipeline/reports
      - pipeline/stages/report.py
      - pipeline/stages/common.py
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
