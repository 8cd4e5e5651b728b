"""A full-size helicopter in hover (the Westland Lynx) with a flight data recorder: seed paper 001's case study.

Modules
-------
- :mod:`~pipeline.plants.hover.model` — the linear 8-state Lynx hover model of Skogestad &
  Postlethwaite, *Multivariable Feedback Control*, 2nd ed. (Wiley 2005), helicopter case study,
  in SI (:data:`LYNX_A`, :data:`LYNX_B`, :data:`LYNX_C`, :data:`STATES`, :data:`INPUTS`), its
  exact ZOH discretisation with an optional actuator lag (:func:`discretise`), the stability
  augmentation law (:func:`sas_gain`) and the :class:`LynxHover` plant;
- :mod:`~pipeline.plants.hover.flight` — the parameters (:class:`HoverParams`), the seed
  protocol's experiments (:data:`DESIGNS`: trim, +-5 % cyclic steps, 5 % doublets) and
  :func:`simulate`, which flies one and returns its :class:`FlightRecord`;
- :mod:`~pipeline.plants.hover.recorder` — the FDR as MCAP: :func:`write_fdr`, :func:`read_fdr`.

See docs/hover.md. Importing this package has no side effects.
"""

from pipeline.plants.hover.flight import (
    CHANNELS,
    CONTROLS,
    DESIGNS,
    Design,
    FlightRecord,
    HoverParams,
    HoverSystem,
    flight_system,
    simulate,
)
from pipeline.plants.hover.model import (
    INPUTS,
    LYNX_A,
    LYNX_B,
    LYNX_C,
    OUTPUTS,
    STATES,
    LynxHover,
    discretise,
    sas_gain,
    with_actuator_lag,
    zoh,
)
from pipeline.plants.hover.recorder import FlightRecordError, read_fdr, write_fdr

__all__ = [
    "LYNX_A",
    "LYNX_B",
    "LYNX_C",
    "STATES",
    "INPUTS",
    "OUTPUTS",
    "zoh",
    "with_actuator_lag",
    "discretise",
    "sas_gain",
    "LynxHover",
    "HoverParams",
    "Design",
    "DESIGNS",
    "CHANNELS",
    "CONTROLS",
    "FlightRecord",
    "HoverSystem",
    "flight_system",
    "simulate",
    "FlightRecordError",
    "write_fdr",
    "read_fdr",
]
