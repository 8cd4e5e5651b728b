# The flight case (docs/flight.md): seed 001's Narendra and Memory Neuron networks of a helicopter's
# longitudinal (N1) and lateral (N2) dynamics, on a simulated Westland Lynx in hover and on a real
# PX4 flight log. `make repro CASE=flight [PROFILE=quick|standard|paper]` runs it.
profile: standard
flight:
  mode: simulation        # the loss: simulation (free run, BPTT) or series_parallel (one step, measured outputs fed back)
  threads: 1
  val_every: 10           # epochs between two validation checks (sources with validation records: px4)
  lr_decay: 0.1           # each family's lr (the seed's) decays by a cosine to lr x 0.1 over the epochs; null: constant.
                          # Chosen on the 3 % validation doublets, seeds 0-1: mean attitude fit 46.6 -> 64.0 % (docs/flight.md)
  families:               # seed 001 Table 1; increment: the step of the outputs (not the seed's form: false), chosen on
    narx: {lr: 0.01, restarts: 3, horizon: 90, horizon_stride: 3, start: linear, start_horizon: 10,
           structure: {n_u_past: 2, n_y_past: 4, hidden: [20], activation: sigmoid, increment: true}}
    mnn: {lr: 0.03, weight_decay: 0.1, horizon: 60, horizon_stride: 3,
          structure: {hidden: 10, n_out_memory: 2, activation: tanh, increment: true}}
    # validation doublets (3 %, noise seeds no pipeline record uses), seeds 0-1: every attitude fit better (docs/flight.md).
    # restarts: trainings from independent initial weights, the lowest training free-run error kept (the validation
    # error where there are validation records); weight_decay: AdamW's decoupled decay (0: Adam). Both chosen on the
    # validation doublets' free-run fit, mean of both outputs: Narendra 3 restarts 68.6 -> 76.1 % (seeds 0-2), no decay
    # (seeds 1-3: 0 77.0, 0.03 76.3, 0.1 74.1, 1 58.7 %); MNN decay 0.1 (seeds 1-4: 0 64.3, 0.03 73.5, 0.1 76.5,
    # 0.3 73.8, 1 58.8 %), one training (its training error does not tell its minima apart; docs/flight.md).
    # activation (the seed names none): the MNN's tanh, chosen the same way with its decay (seeds 0-2): sigmoid/0.1 78.1,
    # tanh 0 71.5, 0.03 77.3, 0.1 81.2, 0.3 80.4, 1 73.1 %; the Narendra network's stays sigmoid (tanh 71.2-73.0 vs 76.1 %)
    # horizon: the free-run loss over windows of that many predictions of the training steps, one starting every
    # horizon_stride samples, each from its measured past (null: the whole records). Chosen the same way (seeds 0-2):
    # Narendra whole 76.0, 5 47.7, 10 51.6, 20 63.2, 40 77.6, 60 78.7, 90 78.9, 120 78.8 %; MNN whole 81.2, 40 67.2,
    # 60 82.9, 90 81.6 %
    # start: linear (Narendra): every restart starts as the linear model of its regressors, fitted on the error
    # start_horizon steps ahead (pipeline/flight/linear.py); random: the seeded weights alone. Chosen with hover.val on
    # a choice set of doublets neither validation nor test (docs/flight.md), seeds 0-2, mean of both outputs N1+N2:
    # random 76.5, random + validation 78.0, linear + validation 82.4 %
  networks:               # N1: longitudinal, N2: lateral (seed 001 section 3.2)
    hover:
      N1: {input: d_beta_pct, outputs: [q, theta]}
      N2: {input: d_alpha_pct, outputs: [p, phi]}
    px4:
      N1: {input: pitch_cmd, outputs: [q, theta]}
      N2: {input: roll_cmd, outputs: [p, phi]}
  hover:
    seed: 0
    train: [lon_step_p5, lon_step_m5, lat_step_p5, lat_step_m5]   # +-5 % cyclic steps from trim
    val: [lon_doublet_3, lat_doublet_3]   # not in the seed's protocol: 3 % doublets; the weights kept are the ones with
                                          # the lowest validation error (early stopping, the start included), and
                                          # flight.tune chooses on them; []: the last epoch's, the seed's protocol
    test: [lon_doublet, lat_doublet]                              # 5 % doublets
    plant: {}             # overrides of the plant's parameters (docs/hover.md); empty: its defaults
  px4:
    log: null             # null: $RIGTWIN_DATA/ulog/sample_log_small.ulg
    sha256: null          # null: the catalog's digest (pipeline/flight/catalog.py)
    rate_hz: 50.0
    window_s: 1.0
    fractions: [0.6, 0.2, 0.2]   # train, val, test windows in time order
  tune:                   # the search on request: each grid point trained once (seed 0), chosen on the validation records
    enabled: false
    grid:
      narx: {hidden: [[10], [20], [40]], lr: [0.003, 0.01, 0.03]}
      mnn: {hidden: [5, 10, 20], lr: [0.01, 0.03, 0.1]}
  sizes:
    quick: {sources: [hover], epochs: 200, seeds: [0]}
    standard: {sources: [hover, px4], epochs: 1000, seeds: [0, 1, 2]}
    paper: {sources: [hover, px4], epochs: 1000, seeds: [0, 1, 2]}
