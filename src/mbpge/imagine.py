"""Imagined (fictitious) trajectories on a learned dynamics model; never touches the simulator.

All trajectories of an iteration are rolled out together as one batch: the only Python loop is
over time steps. (Real collection is :func:`mbpge.collect.collect_real`.)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from mbpge.data import Trajectory
from mbpge.models import DynamicsModel
from mbpge.nets import GaussianPolicy
from mbpge.tasks import Task


@dataclass
class ImagineInfo:
    """What happened in one :func:`imagine` call besides the trajectories it returns."""

    n_requested: int
    n_diverged: int
    """Trajectories dropped because a state left ``state_bound`` or became non-finite."""
    n_terminated: int
    steps: int


def imagine(
    model: DynamicsModel,
    task: Task,
    policy: GaussianPolicy,
    start_states: np.ndarray | torch.Tensor,
    n_trajectories: int,
    horizon: int,
    generator: torch.Generator,
    deterministic: bool = False,
    state_bound: np.ndarray | torch.Tensor | float | None = None,
    return_info: bool = False,
) -> list[Trajectory] | tuple[list[Trajectory], ImagineInfo]:
    """Roll out ``n_trajectories`` fictitious trajectories of up to ``horizon`` steps at once.

    Start states are drawn (with replacement, by ``generator``) from ``start_states``: initial
    states observed in real episodes. Step 0 uses the first-step model f0, later steps the
    second-order model; the next state is sampled from the predictive Gaussian, or its mean when
    ``deterministic`` (MBPGE-Deterministic). Actions come from ``policy`` (stored unclipped with
    their log-probabilities; the model and the reward see them clipped to the action box, as the
    simulator would). A trajectory stops at its first predicted termination
    (``task.termination_fn``); later steps are masked out. Trajectories that reach ``horizon``
    are truncated. A trajectory whose state becomes non-finite or leaves ``|s| <= state_bound``
    is dropped (the model diverged there) and counted in the returned info.
    """
    if n_trajectories < 1 or horizon < 1:
        raise ValueError(
            f"n_trajectories and horizon must be >= 1, got {n_trajectories}, {horizon}"
        )
    device = model.device
    starts = torch.as_tensor(np.asarray(start_states), dtype=torch.float32)
    if starts.ndim != 2 or starts.shape[1] != task.obs_dim or len(starts) == 0:
        raise ValueError(
            f"start_states must be [M >= 1, {task.obs_dim}], got {tuple(starts.shape)}"
        )
    idx = torch.randint(0, len(starts), (n_trajectories,), generator=generator)
    s = starts[idx].to(device)
    low = torch.as_tensor(task.action_low, dtype=torch.float32, device=device)
    high = torch.as_tensor(task.action_high, dtype=torch.float32, device=device)
    bound = (
        None
        if state_bound is None
        else torch.as_tensor(state_bound, dtype=torch.float32, device=device)
    )
    n, T = n_trajectories, horizon
    obs = torch.zeros(n, T + 1, task.obs_dim, device=device)
    acts = torch.zeros(n, T, task.act_dim, device=device)
    rews = torch.zeros(n, T, device=device)
    logps = torch.zeros(n, T, device=device)
    obs[:, 0] = s
    alive = torch.ones(n, dtype=torch.bool, device=device)  # not yet terminated
    diverged = torch.zeros(n, dtype=torch.bool, device=device)
    lengths = torch.full((n,), T, dtype=torch.long, device=device)
    terminated = torch.zeros(n, dtype=torch.bool, device=device)
    s_prev = a_prev = None
    steps = 0
    with torch.no_grad():
        for t in range(T):
            a, logp = policy.sample(s, generator)
            a_env = torch.minimum(torch.maximum(a, low), high)
            s_next = model.step(
                s, a_env, s_prev, a_prev, sample=not deterministic, generator=generator
            )
            bad = ~torch.isfinite(s_next).all(-1)
            if bound is not None:
                bad |= (s_next.abs() > bound).any(-1)
            diverged |= alive & bad
            s_next = torch.where(bad[:, None], s, s_next)  # keep the batch finite
            r = task.reward_fn(s, a_env, s_next)
            done = task.termination_fn(s_next)
            obs[:, t + 1], acts[:, t], rews[:, t], logps[:, t] = s_next, a, r, logp
            steps += int(alive.sum())
            ends = alive & done
            lengths = torch.where(ends, torch.full_like(lengths, t + 1), lengths)
            terminated |= ends
            alive &= ~done
            if not bool((alive & ~diverged).any()):
                break
            s_prev, a_prev, s = s, a_env, s_next
    keep = (~diverged).cpu().numpy()
    L = lengths.cpu().numpy()
    obs_np, acts_np = obs.cpu().double().numpy(), acts.cpu().double().numpy()
    rews_np, logps_np = rews.cpu().double().numpy(), logps.cpu().double().numpy()
    term_np = terminated.cpu().numpy()
    trajectories = [
        Trajectory(
            observations=obs_np[i, : L[i] + 1],
            actions=acts_np[i, : L[i]],
            rewards=rews_np[i, : L[i]],
            log_probs=logps_np[i, : L[i]],
            terminated=bool(term_np[i]),
            truncated=not bool(term_np[i]),
            source="model",
        )
        for i in range(n)
        if keep[i]
    ]
    if not return_info:
        return trajectories
    info = ImagineInfo(n, int((~keep).sum()), int(term_np[keep].sum()), steps)
    return trajectories, info
