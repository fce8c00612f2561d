"""Held-out scores of fitted models: the predictive Gaussian's accuracy and calibration, a
regressor against the constant predictor, a classifier's precision and recall. Scoring only:
nothing here fits."""

from __future__ import annotations

import math

import torch

from mbpge.models.regressor import EnsembleRegressor


def gaussian_scores(
    regressor: EnsembleRegressor,
    x: torch.Tensor,
    y: torch.Tensor,
    members: torch.Tensor | None = None,
) -> dict[str, float]:
    """Next-state scores of ``regressor`` on inputs ``x`` and raw targets ``y`` (``members``: its
    predictions for ``x``, ``[K, N, out]`` normalised, if already made).

    ``rmse`` / ``rmse_no_change`` are errors in raw units of the model vs the "no change"
    baseline (target 0); ``*_normalized`` the same in units of each target dimension's training
    std. ``nll`` is the mean Gaussian negative log-likelihood per dimension (normalised units);
    ``coverage_1sigma`` / ``coverage_2sigma`` are the fractions of targets inside the predicted
    intervals (0.683 / 0.954 for a calibrated Gaussian)."""
    with torch.no_grad():
        if members is None:
            members = regressor.ens.members(regressor.x_norm(x))
        mean, var = regressor.ens.predictive(members)
        z = regressor.y_norm(y)
        err = z - mean
        nll = 0.5 * (torch.log(2 * math.pi * var) + err**2 / var)
        raw_err = regressor.y_norm.inverse(mean) - y
        std = regressor.y_norm.std
        return {
            "rmse": float(raw_err.pow(2).mean().sqrt()),
            "rmse_no_change": float(y.pow(2).mean().sqrt()),
            "rmse_normalized": float((raw_err / std).pow(2).mean().sqrt()),
            "rmse_no_change_normalized": float((y / std).pow(2).mean().sqrt()),
            "nll": float(nll.mean()),
            "coverage_1sigma": float((err.abs() <= var.sqrt()).float().mean()),
            "coverage_2sigma": float((err.abs() <= 2 * var.sqrt()).float().mean()),
            "n_holdout": int(x.shape[0]),
        }


def regression_scores(
    pred: torch.Tensor, target: torch.Tensor, train_target: torch.Tensor
) -> dict[str, float]:
    """RMSE of ``pred`` and of the constant predictor (the training targets' mean)."""
    return {
        "rmse": float((pred - target).pow(2).mean().sqrt()),
        "rmse_constant": float((target - train_target.mean()).pow(2).mean().sqrt()),
    }


def classification_scores(pred: torch.Tensor, true: torch.Tensor) -> dict[str, float]:
    """Precision, recall and F1 of boolean predictions, and the number of positives."""
    tp = float((pred & true).sum())
    precision = tp / max(float(pred.sum()), 1.0)
    recall = tp / max(float(true.sum()), 1.0)
    return {
        "precision": precision,
        "recall": recall,
        "f1": 2 * precision * recall / max(precision + recall, 1e-12),
        "positives": float(true.sum()),
    }
