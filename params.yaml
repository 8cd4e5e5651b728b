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
  designs: [interactions, elevation, azimuth]   # seed 000's experiments 1-3 (elevation/azimuth: other axis locked)
  seed: 100
  noise_std_deg: [0.3, 0.6]   # white noise added to the measured psi, phi
  counts_per_rev: 4096
  sizes:
    quick:    {logs: 1, duration_s: 120}    # logs per design
    standard: {logs: 3, duration_s: 600}
    paper:    {logs: 10, duration_s: 1200}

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

tune:                      # seed paper 000, section 3.2: random search over nnss structures (docs/tuning.md)
  seed: 0
  space:                   # Table 1 of seed 000, exactly
    layers:                # hidden layers -> [min, max] neurons per layer (widths descend)
      1: [[36, 200]]
      2: [[36, 128], [12, 48]]
      3: [[36, 100], [22, 96], [10, 32]]
    activations: [sigmoid, tanh]
    epochs: {min: 250, max: 900, step: 50}
    datasets:              # training set -> generated experiments
      interactions: [interactions]          # experiment 1
      separate: [elevation, azimuth]        # experiments 2 and 3
  n_step: 10               # the n-step-ahead predictor (as the validation stage)
  stride: 5                # predictor starts on the generated validation split
  window: 50               # training pairs from sequences of 50 samples (never across runs)
  batch_size: 256
  lr: 0.001
  chunk_size: 32           # networks trained together as one population
  error_weight: 0.9        # score = 0.9 normalised error + 0.1 normalised complexity
  complexity_weight: 0.1
  halving: {enabled: true, min_epochs: 50, eta: 3}   # successive-halving rungs at 50, 150, 450 epochs
  executor: inprocess      # inprocess | dask
  scheduler: null          # dask: tcp://host:8786 (null: DASK_SCHEDULER_ADDRESS, else a local cluster)
  workers: null            # dask local cluster: worker processes
  threads: 1
  device: cpu              # cpu | cuda | auto
  kernel: auto             # auto | native | torch: auto times both once per machine and takes the faster (docs/tuning.md)
  sizes:                   # networks, the fraction of each network's epochs, one-step pairs per training set
    quick:    {networks: 16, epoch_scale: 0.01, max_pairs: 5000}
    standard: {networks: 160, epoch_scale: 0.1, max_pairs: 20000}
    paper:    {networks: 10000, epoch_scale: 1.0, max_pairs: 20000}

train:                     # seed paper 000, C2/C3: pretrain on generated data, fine-tune on rig data
  family: nnss             # the MLP state-space model (pipeline/models/nnss.py)
  hidden: [132]            # the seed's best structure: 1 hidden layer, 132 sigmoid neurons
  activation: sigmoid
  increments: false
  integrated: {phi: dphi, psi: dpsi}   # integrated from their velocities (seed: phi only); psi too, so a steady state
                           # is exact and the design finds one (chosen for the design, docs/training.md)
  blind: []                # integrated states the net does not see (null: phi, as the seed); it sees phi for the
                           # cable torque (rig val split: 8.9e-4 vs 1.6e-3, docs/training.md)
  input_delay: 2           # samples from a logged rig input to the model's input (as identify.input_delay; rig val
                           # split over 0-2, docs/training.md); the generated data's inputs act at once
  loss: one_step           # one_step (series-parallel) | multi_step (truncated simulation)
  loss_finetune: multi_step  # the fine-tuning on rig data: 10-step truncated simulation (horizon)
  horizon: 10
  lr_pretrain: 0.001
  lr_finetune: 0.0003
  batch_size: 256
  patience: 5              # seed 000: 5; compared with 10 and 20 on the rig val split over 3 seeds (docs/training.md)
  window: 50
  seed: 0
  device: auto             # cuda when present
  init: params             # params: the seed's structure above (won on the rig val split); tuned: start from models/tuned.json (docs/training.md)
  threads: 1
  prior_std: null          # seed 002 eq. 9: prior on rnn_ff's physics gains (null: off)
  loss_weights: none       # none | inverse_variance (seed 000 C1: MSE over each state's variance; worse on the rig val split, docs/training.md)
  structure:               # the other families (train.family), constructor arguments
    narx:   {n_u_past: 2, n_y_past: 4, hidden: [20], activation: sigmoid}   # seed 001 N1/N2
    mnn:    {hidden: 10, n_out_memory: 2, activation: sigmoid}             # seed 001 3-10-2
    rnn_ff: {hidden: [32, 32], activation: tanh, substeps: 1}              # seed 002
    rnn:    {cell: gru, hidden: 32}                                         # needs loss: multi_step
  sizes:
    quick:    {epochs_pretrain: 20, epochs_finetune: 20}
    standard: {epochs_pretrain: 200, epochs_finetune: 200}
    paper:    {epochs_pretrain: 800, epochs_finetune: 800}

identify:                  # seed 000's gray box was identified on the rig (its [4]): fit CE150Params to rig train data (docs/identification.md)
  parameters: [a1, b1, B_psi, tau_g, K_gy, T_M, a2, b2, B_phi, K_r, T_d, T_T, k_c]   # I, I_phi stay (only torque/inertia is identifiable)
  horizon: 20              # multi-step output error over 20 samples (1 s) from each window's start state
  stride: 5
  starts: 3                # the datasheet values + 2 seeded random starts; chosen on the rig val split
  spread: 0.5              # random starts: datasheet x exp(U(-0.5, 0.5))
  bound_factor: 10.0       # each parameter within [datasheet / 10, datasheet x 10]
  substeps: 2              # RK4 steps per sample in the fit (25 ms; validation simulates with 10)
  input_delay: 2           # samples from a logged input to the model's motors: the rig's transport sample + 1 for the
                           # rotors' second order the model lacks; chosen on the val output error over 0-3 (docs/identification.md)
  start: estimate          # each window's start state fitted with the parameters (first guess: the causal EKF); filter | smoother
  filter_rounds: 2         # start = filter only: filter with the datasheet model -> fit -> refilter with the fit -> refit
  burn_in_s: 2.0           # no window starts in a piece's first 2 s (the filter's first guess settles)
  seed: 0
  sizes:
    quick:    {windows: 400, max_nfev: 30}
    standard: {windows: 1200, max_nfev: 60}
    paper:    {windows: 4000, max_nfev: 200}

validate:                  # seed paper 000, section 3.4: n-step-ahead prediction vs the gray-box model
  n_step: 10               # Table 2: 10-step-ahead MSE
  stride: 1                # a predictor start at every sample of the split
  source: rig              # the "real system": the rig (here the virtual rig) ...
  split: test              # ... its test split
  truth: true              # also the virtual rig's truth (rig.truth) as a reference
  start: filter            # every predictor starts from the forward EKF of the identified gray box (causal); smoother: the RTS states
  burn_in_s: 2.0           # start = filter: no prediction starts in a test piece's first 2 s

design:                    # seed paper 000, section 4: controllers from the trained model (docs/control.md)
  grid: [-0.5, -0.3, -0.1, 0.1, 0.3, 0.5]   # operating points: elevation psi [rad] (the rig data's range)
  zero_states: [dpsi, dphi, phi]           # held at 0 at an operating point (eq. 2); the rotor speeds and inputs are free
  q_op: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]     # eq. 2's residual weights per state
  u_low: [-1.0, -1.0]                      # input bounds u_m, u_t [MU]
  u_high: [1.0, 1.0]
  delay_samples: 3         # the loop's input delay designed for [samples]: 1 host-in-the-loop (protocol 7.8) + identify.input_delay
  polynomial:              # eqs. 5-13: closed-loop poles per loop: a pair (omega_n [rad/s], zeta) and the rest at extra
    psi: {omega_n: 5.0, zeta: 0.9, extra: 0.7, rate_ff: 0.0}   # omega_n of both loops and the LQI's angle weights chosen
    phi: {omega_n: 1.0, zeta: 0.9, extra: 0.7, rate_ff: 0.0}   # on the virtual rig with a validation reference (seed 1)
    # rate_ff [input unit per rad/s]: + rate_ff * (r(k) - r(k-1)) / Ts on the loop's input; 0: the seed's law (docs/control.md)
    cancel_tol: 0.05       # pole-zero pairs of the loop's transfer function closer than this cancel
    feedforward_at: reference  # eq. 13's u_ff at the elevation reference | measured (the seed's; docs/control.md)
  lqi:                     # eqs. 15-16: Q on (omega_m, psi, dpsi, omega_t, dphi, phi, int e_psi, int e_phi), R on (u_m, u_t)
    q: [0.1, 30.0, 1.0, 0.1, 1.0, 30.0, 200.0, 200.0]
    r: [1.0, 1.0]
  ekf:                     # the EKF on the model for LQI and MPC (per state; measurement per angle)
    q_std: [0.02, 0.001, 0.04, 0.02, 0.04, 0.001]
    r_std: [0.000886, 0.000886]
    p0_std: [0.3, 0.02, 0.1, 0.3, 0.1, 0.02]
  mpc:                     # eqs. 17-20, box-DDP: horizon n_p, Q on (psi, phi) errors, R on u - u_ff, R_du on increments
    horizon: 10
    q: [100.0, 100.0]
    r: [1.0, 1.0]
    r_du: [1.0, 1.0]
    max_iter: 1            # DDP iterations per sample: 1 is the real-time iteration (docs/control.md, MPC)
    terminal: riccati      # terminal cost: the LQ problem's infinite-horizon cost-to-go at the reference's point | none
    ki: [0.5, 0.0]         # offset-free [1/s]: it follows ref + ki * (the error's integral); 0: none (docs/control.md, MPC)
    backend: auto          # where the box-DDP runs: auto (C where the model has a C form: the nnss network and the CE 150 gray box) | c | numpy
  black_box:               # the trained model's own polynomial, LQI and MPC sections: with the ones above its designs
    polynomial:            # lose the loop (LQI, MPC) or track worse (polynomial); chosen on the virtual rig with validation
      psi: {omega_n: 6.5, zeta: 0.7, extra: 0.7, rate_ff: -0.03}   # references (seeds 1-4, default and perturbed truth);
      phi: {omega_n: 1.0, zeta: 0.9, extra: 0.7, rate_ff: 0.0}     # (docs/control.md)
      cancel_tol: 0.05
      feedforward_at: reference
    lqi:                   # LQI and MPC: chosen on the virtual rig with validation references
      q: [0.1, 30.0, 1.0, 0.1, 5.0, 30.0, 500.0, 50.0]    # (seeds 1 and 2, lift-off ramp), docs/control.md
      r: [5.0, 5.0]
    mpc: {horizon: 10, q: [20.0, 5.0], r: [1.0, 1.0], r_du: [1.0, 1.0], max_iter: 20, terminal: riccati, ki: [0.25, 0.0],
          backend: auto}         # phi 5 and ki: the perturbed truth on validation references (docs/control.md)

  evaluate:                # seed paper 000, Tables 3-5: each accepted design in closed loop (the evaluate stage)
    seed: 0                # the reference trajectory's and the measurement noise's seed
    psi_range: [-0.4, 0.4] # random trapezoids: elevation levels [rad]
    phi_range: [-1.0, 1.0] # azimuth levels [rad]
    noise_std: [0.000886, 0.000886]   # measurement noise psi, phi [rad] (as reconstruct.r_std_rig)
    settle_s: 10.0         # the loop holds the reference's first value this long first (lift-off); not scored
    liftoff_s: 5.0         # its first seconds: the elevation reference ramps up from the lower stop (docs/control.md)
    perturbed_scale: {I: 1.2, I_phi: 1.2, B_psi: 0.8, B_phi: 0.8, a1: 0.8, b1: 0.8, a2: 1.2, b2: 1.2}  # rig column, perturbed truth
    realtime: [mpc]        # these also run on the rig in real time (--speed 1: the rig_realtime columns, deadline misses)
    deployed: [polynomial, lqi, mpc]  # these also run deployed: image uploaded, run onboard (the deployed columns)
    sizes:
      quick:    {duration_s: 30}
      standard: {duration_s: 60}
      paper:    {duration_s: 300}

deploy:                    # the controller bundle dist/bundle (docs/deploy.md): tables, C for the rig's MCU, test vectors
  source: gray_box         # whose accepted designs ship: gray_box | black_box (the trained twin's, as the seed; docs/deploy.md)
  steps: 2400              # samples of each controller's closed-loop test vectors (>= 2000)
  seed: 2                  # the test vectors' reference and noise seed (not the evaluation's)
  model_points: 256        # seeded (x, u) points of the model's one-step test vectors
  max_rel_error: 1.0e-4    # the float32 C's largest error on the test vectors, relative to each signal's range
  thresholds: {mse_psi: 2.5e-3, mse_phi: 2.0e-2}   # rigtwin deploy refuses a controller whose rig MSE is above (--force)
