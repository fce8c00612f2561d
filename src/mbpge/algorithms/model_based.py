"""What the model-based algorithms (MBPGE, MB-MPO) share: the dataset D of real trajectories,
the dynamics model fitted on it, and the state bound that marks diverged imagination."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from mbpge.algorithms.base import Algorithm
from mbpge.data import Trajectory, TransitionDataset
from mbpge.hardware import resolve_bf16
from mbpge.models import DynamicsConfig, DynamicsModel

PAPER_MODEL: dict[str, Any] = {
    "preset": "paper",  # Appendix A.2: 4 ReLU layers of 1000/900/800/700
    "hidden": None,
    "first_hidden": (50, 50, 50),  # f0: 3 ReLU layers of 50
    "ensemble_size": 5,  # Table 1: K = 5
    "noise_var": 1e-5,  # Table 1: sigma_eps^2
    "exclude_position_inputs": False,  # x is part of the state the model sees
    "max_steps": None,  # "early stopping with GL criterion": no step cap on refits
    "variance": "isotropic",  # eq. 15 as printed
}
"""The paper's dynamics model, shared by MBPGE and MB-MPO (Appendix A.2, Table 1)."""


class ModelBasedAlgorithm(Algorithm):
    """An :class:`Algorithm` with ``self.model``, ``self.dataset`` and ``self.state_abs_max``."""

    @classmethod
    def resolve_values(cls, config: Any, task: Any, device: torch.device | None) -> None:
        model: DynamicsConfig = config.model
        # 'auto' precision becomes this machine's choice, kept in the config (and so in
        # config.yaml and the checkpoint: a resumed run keeps its numerics)
        if device is not None:
            model.bf16 = resolve_bf16(model.bf16, device)
        model.hidden = model.main_hidden()  # the layer sizes the preset stands for
        if task is not None:  # a function the task does not have is learned
            model.learn_reward = model.learn_reward or not task.has_reward
            model.learn_termination = model.learn_termination or not task.has_termination

    def setup_model(self, config: DynamicsConfig) -> None:
        self.model = DynamicsModel(
            self.task.obs_dim,
            self.task.act_dim,
            config,
            self.task.position_dims,
            self.torch_gen,
            self.device,
            obs_bounds=(self.task.obs_low, self.task.obs_high),
        )
        self.dataset = TransitionDataset()
        self.state_abs_max = np.zeros(self.task.obs_dim)

    def networks(self) -> dict[str, torch.nn.Module]:
        return {**super().networks(), "model": self.model}

    def add_real(self, real: list[Trajectory]) -> int:
        """Add real trajectories to D, widen the state bound, count the real steps."""
        self.dataset.add(real, self.task.action_low, self.task.action_high)
        for t in real:
            self.state_abs_max = np.maximum(self.state_abs_max, np.abs(t.observations).max(0))
        n = sum(len(t) for t in real)
        self.real_steps += n
        return n

    def state_bound(self) -> np.ndarray:
        """``|s| <= factor * max|s in D| + 1``: beyond it an imagined state counts as diverged."""
        return self.config.state_bound_factor * self.state_abs_max + 1.0

    def model_state(self) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),  # weights, anchors (buffers) and normalisers
            "model_extra": self.model.extra_state(),
            "dataset": self.dataset.state_dict(),
            "state_abs_max": torch.from_numpy(self.state_abs_max.copy()),
        }

    def load_model_state(self, state: dict[str, Any]) -> None:
        self.model.load_state_dict(state["model"])
        self.model.load_extra_state(state["model_extra"])
        self.dataset.load_state_dict(state["dataset"])
        self.state_abs_max = state["state_abs_max"].numpy().copy()
