"""The closed loop of the data-collection controller and the nominal gray-box model.

Contract: :func:`nominal_closed_loop` runs :class:`~pipeline.experiments.controller.DataCollectionController`
on the noise-free angles of :class:`~pipeline.plants.ce150.CE150Nominal` along given references and
returns the state and input trajectories; deterministic (no noise is drawn here: callers add
measurement noise to the returned angles). Convention: ``X[k]`` is the state when sample ``k`` is
read, ``U[k]`` the input the controller computes from it and applies until sample ``k + 1``.
An ``excitation`` (n, 2) [MU] is added to the controller's output and the sum clipped to the
rig's input range [-1, 1] MU, as the device does (docs/protocol.md 7.10). Both the ``generate`` stage (:mod:`pipeline.experiments.generated`) and the synthetic runs of
:mod:`pipeline.estimation.synthetic` are this loop.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pipeline.experiments.controller import DataCollectionController
    from pipeline.plants.ce150 import CE150Nominal

__all__ = ["nominal_closed_loop"]


def nominal_closed_loop(plant: CE150Nominal, ctrl: DataCollectionController, psi_ref: np.ndarray,
                        phi_ref: np.ndarray, ts: float, *, mode: int = 0, u_fixed: float = 0.0,
                        lock_psi: float | None = None, lock_phi: float | None = None,
                        excitation: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(X, U)``: (n, 6) states and (n, 2) inputs [MU] of ``n = len(psi_ref)`` samples from rest
    (:meth:`CE150Nominal.initial_state`, a locked axis at its lock angle [rad]); the controller
    is reset first and sees the true angles; ``mode`` / ``u_fixed`` as in
    :meth:`DataCollectionController.step`; ``excitation`` as in the module docstring."""
    n = len(psi_ref)
    x = plant.initial_state()
    if lock_psi is not None:  # 'azimuth': the elevation is held at the lock angle
        x[1] = lock_psi
    if lock_phi is not None:  # 'elevation': the azimuth is held
        x[5] = lock_phi
    ctrl.reset()
    X, U = np.zeros((n, 6)), np.zeros((n, 2))
    for k in range(n):
        X[k] = x
        psi, phi = map(float, plant.output(x))
        U[k] = ctrl.step(psi, phi, float(psi_ref[k]), float(phi_ref[k]), mode, u_fixed)
        if excitation is not None:
            U[k] = np.clip(U[k] + excitation[k], -1.0, 1.0)
        x = plant.step(x, U[k], ts, lock_psi=lock_psi, lock_phi=lock_phi)
    return X, U
