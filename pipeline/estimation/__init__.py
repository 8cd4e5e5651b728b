"""State estimation for the CE 150: offline reconstruction by EKF + RTS smoother.

- :mod:`pipeline.estimation.ekf` — :func:`reconstruct` / :func:`reconstruct_batch` (the batched
  production path), :class:`ReconstructParams` (``params.yaml`` section ``reconstruct``),
  :class:`Reconstruction`, the diagnostics :func:`consistency` and :func:`rmse`,
  :func:`ekf_rts_batch` (the model-agnostic batched core, any :data:`Transition`) and, re-exported
  from :mod:`pipeline.plants.ce150.transition`, :func:`discrete_step` (the nominal discrete step
  with its exact Jacobian);
- :mod:`pipeline.estimation.reference` — the same filter with filterpy's
  ``ExtendedKalmanFilter``, one step at a time (reference and benchmark baseline);
- :mod:`pipeline.estimation.runs` — :func:`contiguous_runs`, a table split into the runs the
  filter takes;
- :mod:`pipeline.estimation.synthetic` — closed-loop runs with a known true state.

See docs/estimation.md. Importing this package has no side effects.
"""

from pipeline.estimation.ekf import (
    MEASURED,
    STATE_NAMES,
    UNMEASURED,
    EstimationError,
    Reconstruction,
    ReconstructParams,
    Transition,
    consistency,
    discrete_step,
    ekf_rts_batch,
    reconstruct,
    reconstruct_batch,
    rmse,
)
from pipeline.estimation.runs import contiguous_runs

__all__ = [
    "MEASURED",
    "STATE_NAMES",
    "UNMEASURED",
    "EstimationError",
    "Reconstruction",
    "ReconstructParams",
    "Transition",
    "consistency",
    "contiguous_runs",
    "discrete_step",
    "ekf_rts_batch",
    "reconstruct",
    "reconstruct_batch",
    "rmse",
]
