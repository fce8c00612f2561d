"""Algorithms: PPO, TRPO (model-free) and the model-based ones built on them."""

from mbpge.algorithms.base import ALGORITHMS, Algorithm
from mbpge.algorithms.mbmpo import MBMPO, MBMPOConfig
from mbpge.algorithms.mbpge import MBPGE, MBPGEConfig
from mbpge.algorithms.ppo import PPO, PPOConfig, PPOLearner
from mbpge.algorithms.trpo import TRPO, TRPOConfig
from mbpge.checkpoint import CheckpointError
from mbpge.config import ConfigError

__all__ = [
    "ALGORITHMS",
    "MBMPO",
    "MBMPOConfig",
    "MBPGE",
    "MBPGEConfig",
    "PPO",
    "TRPO",
    "Algorithm",
    "CheckpointError",
    "ConfigError",
    "PPOConfig",
    "PPOLearner",
    "TRPOConfig",
]
