"""Validation: the n-step-ahead recurrent predictor for any model, the gray-box and the truth.

Public API (``nstep``): NStepWindows, predict_model, predict_gray_box, predict_truth,
mse_by_horizon, history_needed, ValidationError. Guide: docs/validation.md.
"""

from pipeline.validation.nstep import (NStepWindows, ValidationError, history_needed, mse_by_horizon, predict_gray_box,
                                       predict_model, predict_truth)

__all__ = ["NStepWindows", "ValidationError", "history_needed", "mse_by_horizon", "predict_gray_box", "predict_model",
           "predict_truth"]
