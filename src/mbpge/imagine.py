"""The imagination engine: fictitious trajectories on a learned dynamics model, never the simulator.

One function serves every model-based algorithm:

* MBPGE: next states *sampled* from the whole ensemble's predictive Gaussian (eq. 14-15);
* MBPGE-Deterministic: the predictive mean;
* MB-MPO: each chosen member as its own deterministic model, optionally with one policy
  parameter set per member (the adapted policies of MAML's inner step).

All trajectories are rolled out together: the only Python loop is over time steps, and the
result is a :class:`~mbpge.data.TrajectoryBatch` (padded, masked) that the PPO, TRPO and
MB-MPO updates consume as it is. (Real collection is :func:`mbpge.collect.collect_real`.)
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch.func import functional_call, vmap

from mbpge.data import TrajectoryBatch
from mbpge.models import DynamicsModel
from mbpge.nets import GaussianPolicy, gaussian_sample
from mbpge.tasks import Task


@dataclass
class ImagineInfo:
    """What happened in one :func:`imagine` call besides the trajectories it returns."""

    n_diverged: int
    """Trajectories whose state became non-finite or left ``state_bound`` (the model diverged);
    dropped from the batch, or kept with an empty mask when ``drop_diverged=False``."""
    steps: int
    """Imagined steps in the kept trajectories."""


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
    *,
    members: Sequence[int] | None = None,
    policy_params: dict[str, torch.Tensor] | None = None,
    drop_diverged: bool = True,
    start_prev: tuple[np.ndarray, np.ndarray] | None = None,
) -> tuple[TrajectoryBatch, ImagineInfo]:
    """Roll out fictitious trajectories of up to ``horizon`` steps, all at once; returns them
    with an :class:`ImagineInfo`.

    Start states are drawn (with replacement, by ``generator``) from ``start_states``: initial
    states observed in real episodes. Step 0 uses the first-step model f0, later steps the
    second-order model.

    * ``members=None``: ``n_trajectories`` trajectories whose next state is sampled from the
      ensemble's predictive Gaussian, or is its mean when ``deterministic``.
    * ``members=[k, ...]``: ``n_trajectories`` trajectories on *each* listed member, member k
      stepping its own group with its own prediction (MB-MPO's tasks); the batch is member-major
      (row ``j * n_trajectories + i`` is trajectory i of ``members[j]``).
    * ``policy_params``: one parameter set of ``policy`` per member group (leading dimension
      ``len(members)``, e.g. adapted policies); None acts with ``policy`` itself.
    * ``start_prev = (s_prev, a_prev)``: each start state's predecessor state and action (rows
      aligned with ``start_states``), for branching from states inside real trajectories: the
      first step then uses the second-order model too.

    Actions are stored unclipped with their log-probabilities; the model and the reward see them
    clipped to the action box, as the simulator would. Rewards and terminations come from the
    task's functions, or from the model's learned heads where it has them
    (``model.learns_reward`` / ``learns_termination``). A trajectory stops at its first predicted
    termination; later steps are masked out. Trajectories that reach
    ``horizon`` are truncated (bootstrapped). A trajectory whose state becomes non-finite or
    leaves ``|s| <= state_bound`` has diverged: it is dropped, or with ``drop_diverged=False``
    kept with length 0 and an empty mask (so the batch keeps its member-major layout).
    """
    if n_trajectories < 1 or horizon < 1:
        raise ValueError(
            f"n_trajectories and horizon must be >= 1, got {n_trajectories}, {horizon}"
        )
    device = model.device
    if generator.device.type != device.type:
        raise ValueError(
            f"generator is on {generator.device}, the model on {device}: imagine needs a "
            "generator on the model's device (Algorithm.device_gen)"
        )
    if policy_params is not None and members is None:
        raise ValueError("policy_params (one policy per member) needs members")
    starts = torch.as_tensor(np.asarray(start_states), dtype=torch.float32)
    if starts.ndim != 2 or starts.shape[1] != task.obs_dim or len(starts) == 0:
        raise ValueError(
            f"start_states must be [M >= 1, {task.obs_dim}], got {tuple(starts.shape)}"
        )
    if start_prev is not None:
        prev = [torch.as_tensor(np.asarray(x), dtype=torch.float32) for x in start_prev]
        if len(prev[0]) != len(starts) or len(prev[1]) != len(starts):
            raise ValueError("start_prev must have one (state, action) row per start state")
    groups = 1 if members is None else len(members)
    n, T = groups * n_trajectories, horizon
    # start indices are drawn on the CPU generator's stream when the model is on the CPU
    idx = torch.randint(0, len(starts), (n,), generator=generator, device=device)
    s = starts.to(device)[idx]
    act = _actor(policy, policy_params, groups)
    # the model's learned heads where it has them (tasks without the function, or forced)
    # (any object with step/device serves as a model; learned heads are optional)
    reward_fn = model.reward if getattr(model, "learns_reward", False) else task.reward_fn
    learned_done = getattr(model, "learns_termination", False)
    termination_fn = model.terminated if learned_done else task.termination_fn
    step = _stepper(model, members, deterministic, generator)
    low = torch.as_tensor(task.action_low, dtype=torch.float32, device=device)
    high = torch.as_tensor(task.action_high, dtype=torch.float32, device=device)
    bound = (
        None
        if state_bound is None
        else torch.as_tensor(state_bound, dtype=torch.float32, device=device)
    )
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
    if start_prev is not None:
        s_prev, a_prev = (x.to(device)[idx] for x in prev)
    with torch.no_grad():
        for t in range(T):
            a, logp = act(s, generator)
            a_env = torch.minimum(torch.maximum(a, low), high)
            s_next = step(s, a_env, s_prev, a_prev)
            bad = ~torch.isfinite(s_next).all(-1)
            if bound is not None:
                bad |= (s_next.abs() > bound).any(-1)
            diverged |= alive & bad
            s_next = torch.where(bad[:, None], s, s_next)  # keep the batch finite
            r = reward_fn(s, a_env, s_next)
            done = termination_fn(s_next)
            obs[:, t + 1], acts[:, t], rews[:, t], logps[:, t] = s_next, a, r, logp
            ends = alive & done
            lengths = torch.where(ends, torch.full_like(lengths, t + 1), lengths)
            terminated |= ends
            alive &= ~done
            if not bool((alive & ~diverged).any()):
                break
            s_prev, a_prev, s = s, a_env, s_next
    lengths = torch.where(diverged, torch.zeros_like(lengths), lengths)
    mask = torch.arange(T, device=device)[None, :] < lengths[:, None]
    obs_mask = torch.arange(T + 1, device=device)[None, :] <= lengths[:, None]
    obs_mask &= ~diverged[:, None]
    batch = TrajectoryBatch(
        obs=obs * obs_mask[..., None],  # padding is zeros, as in a batch of whole trajectories
        actions=acts * mask[..., None],
        rewards=rews * mask,
        log_probs=logps * mask,
        mask=mask,
        lengths=lengths,
        bootstrap=~terminated,
        is_real=torch.zeros(n, dtype=torch.bool, device=device),
    )
    keep = ~diverged
    batch = batch.select(keep if drop_diverged else torch.ones_like(keep))  # trims padding too
    return batch, ImagineInfo(n_diverged=int(diverged.sum()), steps=int(lengths.sum()))


def _actor(policy: GaussianPolicy, params: dict[str, torch.Tensor] | None, groups: int):
    """``(s [N, obs], generator) -> (a, log pi(a|s))``: the policy itself, or one parameter set
    per member group (rows member-major) through ``torch.func``."""
    if params is None:
        return policy.sample

    def forward(p, o):
        return functional_call(policy, p, (o,))

    batched = vmap(forward)

    def act(s: torch.Tensor, generator: torch.Generator):
        mean, log_std = batched(params, s.reshape(groups, -1, s.shape[-1]))  # [G, n, act], [G, act]
        a, logp = gaussian_sample(mean, log_std[:, None, :], generator)
        return a.reshape(s.shape[0], -1), logp.reshape(-1)

    return act


def _stepper(model, members: Sequence[int] | None, deterministic: bool, generator):
    """``(s, a, s_prev, a_prev) -> s_next`` for ``[N, obs]`` states: the predictive Gaussian (or
    its mean) of the whole ensemble, or each listed member stepping its own row group."""
    if members is None:

        def step(s, a, s_prev, a_prev):
            return model.step(s, a, s_prev, a_prev, sample=not deterministic, generator=generator)

        return step
    members = list(members)
    G = len(members)

    def step_members(s, a, s_prev, a_prev):
        def grouped(x):
            return None if x is None else x.reshape(G, -1, x.shape[-1])

        out = model.step_members(grouped(s), grouped(a), grouped(s_prev), grouped(a_prev), members)
        return out.reshape(s.shape)

    return step_members
