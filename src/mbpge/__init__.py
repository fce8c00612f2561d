"""mbpge: Model-Based Policy Gradient Enrichment and its comparison systems."""

from mbpge import models, tasks
from mbpge.algorithms import (
    MBMPO,
    MBPGE,
    PPO,
    TRPO,
    MBMPOConfig,
    MBPGEConfig,
    PPOConfig,
    TRPOConfig,
)
from mbpge.collect import collect_real
from mbpge.data import Trajectory, TrajectoryBatch
from mbpge.imagine import imagine
from mbpge.tasks import make_task, register_task

__version__ = "0.1.0"

__all__ = [
    "MBMPO",
    "MBMPOConfig",
    "MBPGE",
    "MBPGEConfig",
    "imagine",
    "models",
    "PPO",
    "TRPO",
    "PPOConfig",
    "TRPOConfig",
    "Trajectory",
    "TrajectoryBatch",
    "collect_real",
    "make_task",
    "register_task",
    "tasks",
]
