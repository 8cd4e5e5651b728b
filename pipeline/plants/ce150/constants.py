"""CE 150 constants: sampling period, stops, the named signals and the state-vector layouts.

Contract: plain values, no behaviour; every other module of :mod:`pipeline.plants.ce150` takes
its numbers and layouts from here.

- :data:`TS` (the seed paper's sampling period), :data:`MAX_TS` (the largest accepted one),
  :data:`PSI_STOP` / :data:`PHI_STOP` (the mechanical stops, TU Košice convention).
- The signals (:class:`~pipeline.plants.base.Signal`): :data:`INPUTS`, :data:`OUTPUTS`,
  :data:`NOMINAL_STATES` (6) and :data:`TRUTH_STATES` (9); their names :data:`STATE_NAMES`,
  :data:`INPUT_NAMES`, :data:`OUTPUT_NAMES` (the dataset columns) and :data:`STATE_UNITS`
  (name -> unit of the nominal state, in :data:`STATE_NAMES` order).
- Indices of (angle, rate) per axis in each state vector (``NOM_*``, ``TRU_*``) and
  :data:`TO_NOMINAL`: nominal state ``k`` is truth state ``TO_NOMINAL[k]``.
"""

from __future__ import annotations

import math

import numpy as np

from pipeline.plants.base import Signal

__all__ = [
    "TS",
    "MAX_TS",
    "PSI_STOP",
    "PHI_STOP",
    "INPUTS",
    "OUTPUTS",
    "NOMINAL_STATES",
    "TRUTH_STATES",
    "STATE_NAMES",
    "STATE_UNITS",
    "INPUT_NAMES",
    "OUTPUT_NAMES",
    "NOM_PSI",
    "NOM_DPSI",
    "NOM_PHI",
    "NOM_DPHI",
    "TRU_PSI",
    "TRU_DPSI",
    "TRU_PHI",
    "TRU_DPHI",
    "TO_NOMINAL",
]

#: Sampling period of the seed paper's experiments [s] (000 section 3.1, A3).
TS = 0.05
#: Largest accepted sampling period [s]. The CE 150 runs at 0.05 s; a ts above 1 s is taken to be
#: a unit error (milliseconds given as seconds), not a sampling period.
MAX_TS = 1.0
#: Elevation stop [rad]: ±45 deg in the TU Košice convention (ce150_reference.md sections 1, 6).
PSI_STOP = math.pi / 4
#: Azimuth stop [rad]: ±130 deg (ce150_reference.md sections 1, 6).
PHI_STOP = math.radians(130.0)

INPUTS: tuple[Signal, ...] = (
    Signal("u_m", "MU", -1.0, 1.0),
    Signal("u_t", "MU", -1.0, 1.0),
)
OUTPUTS: tuple[Signal, ...] = (
    Signal("psi", "rad", -PSI_STOP, PSI_STOP),
    Signal("phi", "rad", -PHI_STOP, PHI_STOP),
)
NOMINAL_STATES: tuple[Signal, ...] = (
    Signal("omega_m", "MU"),
    Signal("psi", "rad", -PSI_STOP, PSI_STOP),
    Signal("dpsi", "rad/s"),
    Signal("omega_t", "MU"),
    Signal("dphi", "rad/s"),
    Signal("phi", "rad", -PHI_STOP, PHI_STOP),
)
#: Names of the nominal state, the inputs and the outputs, in order: the ``x_<state>``, input and
#: output columns of the datasets.
STATE_NAMES: tuple[str, ...] = tuple(s.name for s in NOMINAL_STATES)
#: Unit of each nominal state, in :data:`STATE_NAMES` order: ``{"omega_m": "MU", "psi": "rad",
#: "dpsi": "rad/s", "omega_t": "MU", "dphi": "rad/s", "phi": "rad"}``.
STATE_UNITS: dict[str, str] = {s.name: s.unit for s in NOMINAL_STATES}
INPUT_NAMES: tuple[str, ...] = tuple(s.name for s in INPUTS)
OUTPUT_NAMES: tuple[str, ...] = tuple(s.name for s in OUTPUTS)
TRUTH_STATES: tuple[Signal, ...] = (
    Signal("omega_1", "MU"),
    Signal("domega_1", "MU/s"),
    Signal("omega_2", "MU"),
    Signal("domega_2", "MU/s"),
    Signal("z", "MU"),
    Signal("psi", "rad", -PSI_STOP, PSI_STOP),
    Signal("dpsi", "rad/s"),
    Signal("phi", "rad", -PHI_STOP, PHI_STOP),
    Signal("dphi", "rad/s"),
)

# Index of (angle, rate) per axis in each state vector.
NOM_PSI, NOM_DPSI, NOM_PHI, NOM_DPHI = 1, 2, 5, 4
TRU_PSI, TRU_DPSI, TRU_PHI, TRU_DPHI = 5, 6, 7, 8
#: Nominal state k is truth state TO_NOMINAL[k].
TO_NOMINAL = np.array([0, 5, 6, 2, 8, 7])
