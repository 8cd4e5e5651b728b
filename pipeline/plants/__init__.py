"""Plant models behind one small protocol (:class:`~pipeline.plants.base.Plant`).

- :mod:`pipeline.plants.base` — :class:`Signal`, the :class:`Plant` protocol, :func:`rk4_step`
  and strict YAML parameter files (:func:`load_params`, :func:`dump_params`);
- :mod:`pipeline.plants.ce150` — the Humusoft CE 150 helicopter in the TU Košice convention:
  the nominal 5(+1)-state gray-box model (:class:`CE150Nominal`), the 9-state truth with the
  real rig's unmodelled effects (:class:`CE150Truth`) and the simulated hardware of the virtual
  rig (:class:`TruthRig`), a package of small modules (constants, backends, laws, integration,
  nominal, truth, rig, and transition: the EKF's nominal discrete step with its exact Jacobian).
  See docs/plants.md.

Importing this package has no side effects.
"""

from pipeline.plants.base import (
    Plant,
    PlantError,
    Signal,
    dump_params,
    load_params,
    rk4_step,
)
from pipeline.plants.ce150 import (
    CE150Nominal,
    CE150Params,
    CE150Truth,
    CE150TruthParams,
    TruthRig,
)

__all__ = [
    "Plant",
    "PlantError",
    "Signal",
    "dump_params",
    "load_params",
    "rk4_step",
    "CE150Nominal",
    "CE150Params",
    "CE150Truth",
    "CE150TruthParams",
    "TruthRig",
]
