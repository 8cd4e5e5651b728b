"""Training: losses, the single-model trainer with early stopping, the batched population trainer.

The model under training follows :class:`StepModel` (``step`` and ``simulate`` in physical units;
the model package provides implementations). Guide: docs/training.md.

Public API::

    TrainData                                   state/input sequences from a Dataset          (data)
    StepModel, weighted_mse, inverse_variance_weights,
    one_step_loss, multi_step_loss              the losses                                     (losses)
    TrainConfig, FitResult, fit,
    pretrain_then_finetune, PretrainFinetuneResult, resolve_device   Adam + early stopping    (engine)
    Population, fit_population, fit_single, with_ones   many small MLPs at once               (population)
    TrainingError                               non-finite data or loss, divergence           (errors)
"""

from pipeline.training.data import TrainData
from pipeline.training.engine import (FitResult, PretrainFinetuneResult, TrainConfig, fit, pretrain_then_finetune,
                                      resolve_device)
from pipeline.training.errors import TrainingError
from pipeline.training.losses import (StepModel, inverse_variance_weights, multi_step_loss, one_step_loss,
                                      weighted_mse)
from pipeline.training.population import Population, fit_population, fit_single, with_ones

__all__ = [
    "TrainData",
    "StepModel", "weighted_mse", "inverse_variance_weights", "one_step_loss", "multi_step_loss",
    "TrainConfig", "FitResult", "PretrainFinetuneResult", "fit", "pretrain_then_finetune", "resolve_device",
    "Population", "fit_population", "fit_single", "with_ones",
    "TrainingError",
]
