# The validation study of `make study` (docs/validation.md, "Spread over truths and seeds").
# Each truth is the virtual rig's default truth (`rigtwin sim-rig --dump-truth`; the fields are
# documented in docs/plants.md) with the fields under `scale` multiplied and those under `set`
# replaced; every other field keeps its default. Each truth runs the pipeline from `record` to
# `validate` (its own rig data, its own identified gray box) once per seed (`train.seed`).
seeds: [0, 1, 2]
executor: dask      # inprocess | dask: a local cluster of `workers` single-threaded processes
workers: 2
truths:
  default:
    description: the virtual rig's default truth (the one make repro records)
  parametric:
    description: >-
      the same effects with other physical values: inertias +20 %, damping -20 %, main rotor
      -20 %, tail rotor +20 % (a shift that identifying the gray box can follow)
    scale: {I: 1.2, I_phi: 1.2, B_psi: 0.8, B_phi: 0.8, a1: 0.8, b1: 0.8, a2: 1.2, b2: 1.2}
  unmodelled:
    description: >-
      stronger effects the nominal structure lacks: Coulomb and stiction friction x2, rotor dead
      zones x2, cable stiffness x1.5, centre-of-gravity offset x2
    scale: {coulomb_psi: 2.0, stiction_psi: 2.0, coulomb_phi: 2.0, stiction_phi: 2.0, dead_zone_m: 2.0,
            dead_zone_t: 2.0, k_cable: 1.5, cog_offset: 2.0}
