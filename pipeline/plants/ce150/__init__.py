"""The Humusoft CE 150 helicopter: nominal gray-box model, 9-state truth, simulated rig, EKF model.

Conventions (TU Košice, seed paper 000 section 3; docs/ce150_reference.md sections 1, 4, 6)
-------------------------------------------------------------------------------------------
- Elevation ``psi`` [rad]: 0 = horizontal, positive = main-rotor side up, mechanical stops at
  ±45 deg = ±pi/4 (Humusoft psi = psi_TUKE + pi/2). Azimuth ``phi`` [rad], stops at ±130 deg.
- Inputs ``u_m`` (main motor), ``u_t`` (tail motor) in machine units MU, saturated to [-1, 1].
- Rotor speeds in MU (the motors have unit static gain, so omega = u in steady state; ce150_reference.md
  section 1 and quirk 7.7). Torques in N·m, inertias in kg·m², time in s.
- Sampling period ``TS = 0.05`` s (seed paper, section 3.1 A3).

Modules
-------
- :mod:`~pipeline.plants.ce150.constants` — ``TS``, the stops, the signals, ``STATE_NAMES`` /
  ``STATE_UNITS`` / ``INPUT_NAMES`` / ``OUTPUT_NAMES`` and the state-vector layouts;
- :mod:`~pipeline.plants.ce150.backends` — the numpy and Python-float backends of the dynamics;
- :mod:`~pipeline.plants.ce150.laws` — rotor torque, its inverse, friction, dead zone;
- :mod:`~pipeline.plants.ce150.integration` — RK4 with stops and locks, the argument checks;
- :mod:`~pipeline.plants.ce150.nominal` — :class:`CE150Nominal` (:class:`CE150Params`), the
  nominal 5(+1)-state gray-box model of ce150_reference.md section 4;
- :mod:`~pipeline.plants.ce150.truth` — :class:`CE150Truth` (:class:`CE150TruthParams`), the
  virtual rig's 9-state truth with the rig effects of ce150_reference.md section 10;
- :mod:`~pipeline.plants.ce150.rig` — :class:`TruthRig`, the simulated hardware (saturation,
  delay, locks, quantised noisy encoders), deterministic for a given seed;
- :mod:`~pipeline.plants.ce150.transition` — :class:`NominalTransition` and
  :func:`discrete_step`, the nominal discrete step with its exact Jacobian (the EKF's model).

Every parameter names its source (a ce150_reference.md section) or is marked **GUESS**;
docs/plants.md lists them all. Errors: :class:`~pipeline.errors.ConfigError` for bad parameters,
:class:`~pipeline.plants.base.PlantError` for bad arguments (shapes, axes, angles). Importing
this package has no side effects beyond the ``__module__`` of its two parameter classes
(below).
"""

import typing

from pipeline.plants.ce150.constants import (
    INPUT_NAMES,
    INPUTS,
    MAX_TS,
    NOMINAL_STATES,
    OUTPUT_NAMES,
    OUTPUTS,
    PHI_STOP,
    PSI_STOP,
    STATE_NAMES,
    STATE_UNITS,
    TO_NOMINAL,
    TRUTH_STATES,
    TS,
)
from pipeline.plants.ce150.nominal import CE150Nominal, CE150Params
from pipeline.plants.ce150.rig import TruthRig
from pipeline.plants.ce150.transition import NominalTransition, discrete_step
from pipeline.plants.ce150.truth import CE150Truth, CE150TruthParams

__all__ = [
    "TS",
    "MAX_TS",
    "PSI_STOP",
    "PHI_STOP",
    "NOMINAL_STATES",
    "TRUTH_STATES",
    "INPUTS",
    "OUTPUTS",
    "STATE_NAMES",
    "STATE_UNITS",
    "INPUT_NAMES",
    "OUTPUT_NAMES",
    "TO_NOMINAL",
    "CE150Params",
    "CE150Nominal",
    "CE150TruthParams",
    "CE150Truth",
    "TruthRig",
    "NominalTransition",
    "discrete_step",
]

#: The former module's name of :data:`TO_NOMINAL`, kept for pipeline/validation/nstep.py.
_TO_NOMINAL = TO_NOMINAL

# The parameter classes were defined in the single module pipeline/plants/ce150.py and keep that
# public name as their __module__: dump_params writes it into every parameter file and log header
# ("# CE150Params (pipeline.plants.ce150)", e.g. in the generated logs), so the split into
# submodules changes none of those bytes. Their annotations (strings) are resolved first, in the
# module that wrote them: typing.get_type_hints (load_params) looks names up in __module__.
for _cls in (CE150Params, CE150TruthParams):
    _cls.__annotations__ = typing.get_type_hints(_cls)
    _cls.__module__ = __name__
del _cls
