"""Training losses for a one-step model ``step(x, u) -> x_next`` and its simulator.

* :func:`weighted_mse` — the weighted mean squared error, ``mean_{i,j} w_j (y_hat_ij - y_ij)^2``
  over every sample ``i`` (and time step) and output ``j``; with ``w = 1`` it is the plain MSE.
  With ``w_j = 1 / var(y_j)`` (:func:`inverse_variance_weights`) it is the ``Sigma_z^-1``-weighted
  form (diagonal ``Sigma_z``), which makes outputs in different units comparable.
* :func:`one_step_loss` — series-parallel: the measured ``x(k)`` is fed in, ``x(k+1)`` predicted.
* :func:`multi_step_loss` — parallel (truncated simulation): from the measured ``x(0)`` the model
  runs on its own predictions for ``H`` steps; the error of all ``H`` predictions counts.

Every tensor is in physical units; weights have the inverse unit squared of their output.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import torch

from pipeline.training.errors import TrainingError

__all__ = ["StepModel", "weighted_mse", "inverse_variance_weights", "one_step_loss", "multi_step_loss"]


@runtime_checkable
class StepModel(Protocol):
    """What the trainer needs of a model (the model package provides implementations)."""

    def step(self, x: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """x (B, nx), u (B, nu) -> x_next (B, nx)."""
        ...

    def simulate(self, x0: torch.Tensor, u_seq: torch.Tensor) -> torch.Tensor:
        """x0 (B, nx), u_seq (B, H, nu) -> x(1..H) (B, H, nx): x(k+1) = step(x(k), u(k))."""
        ...


def weighted_mse(pred: torch.Tensor, target: torch.Tensor, weights: torch.Tensor | None = None,
                 mask: torch.Tensor | None = None) -> torch.Tensor:
    """``mean(w * m * (pred - target)^2)`` over every element; ``weights`` (n_out,) broadcast over
    the last axis (None: all 1); ``mask`` (same shape as pred, 0/1; None: all 1) drops elements
    (they count as zero error). pred, target (..., n_out) -> scalar."""
    if pred.shape != target.shape:
        raise TrainingError(f"loss: prediction shape {tuple(pred.shape)} != target shape {tuple(target.shape)}")
    err2 = (pred - target) ** 2  # (..., n_out)
    if mask is not None:
        err2 = err2 * mask
    if weights is not None:
        if weights.shape != (pred.shape[-1],):
            raise TrainingError(f"loss: expected weights of shape ({pred.shape[-1]},), got {tuple(weights.shape)}")
        err2 = err2 * weights
    return err2.mean()


def inverse_variance_weights(target: torch.Tensor, floor: float = 1e-12) -> torch.Tensor:
    """``1 / var(target_j)`` per output (the diagonal of ``Sigma_z^-1``); target (..., n_out) ->
    (n_out,). A variance below ``floor`` (a constant output) raises."""
    var = target.reshape(-1, target.shape[-1]).var(dim=0, unbiased=False)  # (n_out,)
    bad = torch.nonzero(var < floor).flatten().tolist()
    if bad:
        raise TrainingError(f"loss: output(s) {bad} have variance < {floor}; cannot weight by 1/variance")
    return 1.0 / var


def one_step_loss(model: StepModel, x: torch.Tensor, u: torch.Tensor, x_next: torch.Tensor,
                  mask: torch.Tensor | None = None, *, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Series-parallel loss: x (B, nx), u (B, nu), x_next (B, nx) -> scalar weighted MSE of
    ``model.step(x, u)`` against ``x_next`` (``mask`` (B, nx): elements that count)."""
    pred = model.step(x, u)  # (B, nx)
    return weighted_mse(pred, x_next, weights, mask)


def multi_step_loss(model: StepModel, x0: torch.Tensor, u_seq: torch.Tensor, target: torch.Tensor,
                    mask: torch.Tensor | None = None, *, weights: torch.Tensor | None = None) -> torch.Tensor:
    """Truncated-simulation loss: x0 (B, nx), u_seq (B, H, nu), target x(1..H) (B, H, nx) ->
    scalar weighted MSE of ``model.simulate(x0, u_seq)`` against ``target``, averaged over the
    ``H`` steps."""
    pred = model.simulate(x0, u_seq)  # (B, H, nx)
    return weighted_mse(pred, target, weights, mask)


def parameter_prior(params: torch.Tensor, prior: torch.Tensor, std: float | torch.Tensor) -> torch.Tensor:
    """Seed 002 eq. 9's regulariser ``1/2 (theta - theta_p)^T Sigma_theta^-1 (theta - theta_p)``
    with a diagonal ``Sigma_theta = std^2``: params, prior (P,) -> scalar."""
    d = (params - prior) / std  # (P,)
    return 0.5 * torch.sum(d * d)
