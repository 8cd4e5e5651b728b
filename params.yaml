# Every tunable number of the pipeline, one section per stage (pipeline/config.py checks them:
# unknown keys are errors). `profile` selects the sizes of every stage; `make repro
# PROFILE=quick|standard|paper` sets it. Profiles change sizes only, never the method.
profile: standard

logs:
  compression: zstd        # chunk compression of every log rigtwin writes: zstd | lz4 | none
  chunk_size: 1048576      # bytes of messages buffered per chunk
  flush_interval_s: 1.0    # the open chunk reaches the file at least this often
  fsync_interval_s: null   # also fsync this often (against power loss); null = never

rig:
  truth: null              # truth-parameter YAML of the virtual rig (`rigtwin sim-rig --dump-truth`); null = default

generate:                  # seed paper 000, A1: the gray-box model as data generator
  design: interactions     # closed loop, random trapezoids on both axes
  seed: 100
  noise_std_deg: [0.3, 0.6]   # white noise added to the measured psi, phi
  counts_per_rev: 4096
  sizes:
    quick:    {logs: 2, duration_s: 120}
    standard: {logs: 6, duration_s: 600}
    paper:    {logs: 20, duration_s: 1200}

record:                    # seed paper 000, A2/A3: the three experiments on the virtual rig
  experiments: [interactions, elevation, azimuth]
  seed: 0
  sizes:                   # seconds of rig time per segment (azimuth: per lock angle)
    quick:    {duration_s: {interactions: 120, elevation: 60, azimuth: 30}}
    standard: {duration_s: {interactions: 600, elevation: 300, azimuth: 120}}
    paper:    {duration_s: {interactions: 1200, elevation: 600, azimuth: 240}}

ingest:                    # every log -> a table on its Ts grid (docs/datasets.md)
  max_interp_samples: 2    # gaps of at most this many samples are interpolated; longer ones end a run
  ts_rtol: 0.01            # allowed relative deviation of the sample period from the log's Ts
  encoder_tol_counts: 1.0  # logged angle vs angle from the encoder counts
  map: {}                  # logs of other tools: {"flight_*.mcap": {ts, experiment, columns: {psi: "/imu:..."}}}

reconstruct:               # EKF + RTS smoother with the nominal model (docs/estimation.md)
  q_std: [0.02, 0.001, 0.04, 0.02, 0.04, 0.001]   # process noise std per step (omega_m, psi, dpsi, omega_t, dphi, phi)
  r_std: [0.00527, 0.01048]                        # measurement noise std psi, phi [rad] (generator noise + quantisation)
  p0_std: [0.3, 0.02, 0.1, 0.3, 0.1, 0.02]
  substeps: 5
  r_std_rig: [0.000886, 0.000886]                  # rig logs: encoder noise + quantisation [rad]

split:                     # by experiment and segment, never by shuffled samples (docs/datasets.md)
  ratios: [0.7, 0.15, 0.15]
  seed: 0
  by: segment              # segment | log | experiment
  block_s: 30.0            # runs are cut into blocks of this length, blocks go to splits
  guard_s: 1.0             # dropped at each block boundary: n-step windows never straddle splits
  explicit: {}             # e.g. {test: [elevation]} pins experiments or logs to a split

train:                     # seed paper 000, C2/C3: pretrain on generated data, fine-tune on rig data
  family: nnss             # the MLP state-space model (pipeline/models/nnss.py)
  hidden: [132]            # the seed's best structure: 1 hidden layer, 132 sigmoid neurons
  activation: sigmoid
  increments: false
  loss: one_step           # one_step (series-parallel) | multi_step (truncated simulation)
  horizon: 10
  lr_pretrain: 0.001
  lr_finetune: 0.0003
  batch_size: 256
  patience: 5              # seed 000: early stopping after 5 epochs without improvement
  window: 50
  seed: 0
  device: auto             # cuda when present
  threads: 1
  prior_std: null          # seed 002 eq. 9: prior on rnn_ff's physics gains (null: off)
  structure:               # the other families (train.family), constructor arguments
    narx:   {n_u_past: 2, n_y_past: 4, hidden: [20], activation: sigmoid}   # seed 001 N1/N2
    mnn:    {hidden: 10, n_out_memory: 2, activation: sigmoid}             # seed 001 3-10-2
    rnn_ff: {hidden: [32, 32], activation: tanh, substeps: 1}              # seed 002
    rnn:    {cell: gru, hidden: 32}                                         # needs loss: multi_step
  sizes:
    quick:    {epochs_pretrain: 20, epochs_finetune: 20}
    standard: {epochs_pretrain: 200, epochs_finetune: 200}
    paper:    {epochs_pretrain: 800, epochs_finetune: 800}
