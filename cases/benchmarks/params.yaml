# The benchmarks case (docs/benchmarks.md): the public system-identification benchmarks through
# rigtwin's pipeline. `make repro CASE=benchmarks [PROFILE=quick|standard|paper]` runs it.
profile: standard
benchmarks:
  data: null              # the data folder; null: $RIGTWIN_DATA/sysid (docs/benchmarks.md, Data)
  seeds: [0, 1, 2]
  threads: 1
  val_every: 100
  # chosen on the validation records (the end of each training record), never on a test set
  setup:
    # pnarx_*: the polynomial NARX's lags [na, nb], degree and its own Adam lr (chosen the same way, 300-iteration runs);
    # pnarx_terms: keep that many monomials, chosen by FROLS (null: all; emps: 8, on the validation free run, docs/benchmarks.md);
    # pnarx_nonlinear: [qy, qu], the lags in monomials of degree >= 2 (null: all); pnarx_refine: Levenberg-Marquardt
    # iterations on the simulation error after least squares (silverbox: both chosen on the validation free run)
    cascaded_tanks: {n_past: 10, nx: 3, hidden: [32], horizon: 150, batch_size: 64, lr: 0.001, val_fraction: 0.2, increments: true,
                     pnarx_lags: [2, 2], pnarx_degree: 2, pnarx_lr: 0.001}
    silverbox: {n_past: 20, nx: 4, hidden: [64, 64], horizon: 50, batch_size: 256, lr: 0.001, val_fraction: 0.1, increments: false,
                pnarx_lags: [20, 20], pnarx_degree: 3, pnarx_lr: 0.001, pnarx_nonlinear: [4, 0], pnarx_refine: 40}
    emps: {n_past: 20, nx: 4, hidden: [64, 64], horizon: 300, batch_size: 64, lr: 0.001, val_fraction: 0.2, increments: true,
           pnarx_lags: [2, 3], pnarx_degree: 3, pnarx_lr: 1.0e-7, pnarx_terms: 8}
  sizes:
    quick: {benchmarks: [cascaded_tanks], families: [nnss], iterations: 300}
    standard: {benchmarks: [cascaded_tanks, silverbox, emps], families: [nnss, narx, gru, pnarx], iterations: 1000}
    paper: {benchmarks: [cascaded_tanks, silverbox, emps], families: [nnss, narx, gru, pnarx], iterations: 10000}
