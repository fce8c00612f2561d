"""Dynamics models: the anchored ensemble (Pearce et al. 2018) and the second-order model."""

from mbpge.models.dynamics import PRESETS, DynamicsConfig, DynamicsModel
from mbpge.models.ensemble import AnchoredEnsemble

__all__ = ["PRESETS", "AnchoredEnsemble", "DynamicsConfig", "DynamicsModel"]
