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
    "ALGO_VARIANTS",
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

ALGO_VARIANTS: dict[str, tuple[str, dict]] = {
    **{name: (name, {}) for name in ("ppo", "trpo", "mbpge")},
    **{v: (name, values) for name, cls in ALGORITHMS.items() for v, values in cls.variants.items()},
    "mbmpo": ("mbmpo", {}),
}
"""The names ``--algo`` takes -> (registered algorithm, the config values that define the
variant): each algorithm and its named variants, declared beside it (``MBPGE.variants``)."""
