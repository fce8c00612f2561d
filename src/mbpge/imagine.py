"""The imagination engine: fictitious trajectories on a learned dynamics model, never the simulator.

One engine (:class:`Imagination`, or :func:`imagine` for a single call) serves every
model-based algorithm:

* MBPGE: next states *sampled* from the whole ensemble's predictive Gaussian (eq. 14-15);
* MBPGE-Deterministic: the predictive mean;
* MB-MPO: each chosen member as its own deterministic model, optionally with one policy
  parameter set per member (the adapted policies of MAML's inner step).

All trajectories are rolled out together: the only Python loop is over time steps, and the
result is a :class:`~mbpge.data.TrajectoryBatch` (padded, masked) that the PPO, TRPO and
MB-MPO updates consume as it is. (Real collection is :func:`mbpge.collect.collect_real`.)

Actions are stored unclipped with their log-probabilities; the model and the reward see them
clipped to the action box, as the simulator would. Rewards and terminations come from the
task's functions, or from the model's learned heads where it has them
(``model.learns_reward`` / ``learns_termination``). A trajectory stops at its first predicted
termination (later steps masked out); one that reaches the horizon is truncated
(bootstrapped). A trajectory whose state becomes non-finite or leaves ``|s| <= state_bound``
has diverged: it is dropped, or with ``drop_diverged=False`` kept with length 0 and an empty
mask (so the batch keeps its member-major layout). With a disagreement ``cut`` (beyond the
paper) it is kept up to its last state inside the bound instead, cut there and bootstrapped
like a trajectory that reaches the horizon (dropped only where it diverged at its first step).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch.func import functional_call, vmap

from mbpge.config import as_int, check_flag, positive_int, real_array, require
from mbpge.data import TrajectoryBatch
from mbpge.errors import NonFiniteError
from mbpge.models import DynamicsModel
from mbpge.models.ensemble import member_indices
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
    diverged_step: float = float("nan")
    """Median step at which the diverged trajectories left the bound (NaN where none did)."""
    diverged_dim: int = -1
    """The observation dimension that most often left the bound first (-1 where none did)."""


PROPAGATIONS = ("sample", "mean", "per_member")
"""How an imagined state steps: 'sample' draws it from the ensemble's predictive Gaussian (eq.
14-15; MBPGE), 'mean' takes its mean (MBPGE-Deterministic), 'per_member' steps each listed
member's group of trajectories on that member alone (MB-MPO's tasks)."""


class Imagination:
    """The imagination engine of one iteration (mbrl-lib's ``ModelEnv`` holds the same state):
    the dynamics model, the task's reward and termination functions (or the model's learned
    heads), the propagation mode (:data:`PROPAGATIONS`), the state bound beyond which a
    trajectory has diverged, and the generator of every draw. :meth:`rollout` does the rest.

    ``state_bound``: imagined states must keep ``|s| <= state_bound`` (elementwise), else the
    trajectory has diverged; None: no bound. ``cut`` (beyond the paper, MACURA's idea): a
    second-order step whose ensemble disagreement (``model.disagreement``) exceeds it ends the
    trajectory there as a divergence would, and the trajectory is truncated (bootstrapped) at
    its last trusted state; with a cut, a trajectory that leaves the state bound is truncated
    there too, not dropped."""

    def __init__(
        self,
        model: DynamicsModel,
        task: Task,
        generator: torch.Generator,
        propagation: str = "sample",
        state_bound: np.ndarray | torch.Tensor | float | None = None,
        cut: float | None = None,
    ) -> None:
        if propagation not in PROPAGATIONS:
            raise ValueError(
                f"propagation must be one of {', '.join(PROPAGATIONS)}, got {propagation!r}"
            )
        if not isinstance(task, Task):
            raise TypeError(f"task must be an mbpge Task (mbpge.make_task('Hopper')), got "
                            f"{type(task).__name__} {task!r:.40}")  # fmt: skip
        method = "step_members" if propagation == "per_member" else "step"
        if not (callable(getattr(model, method, None)) and hasattr(model, "device")):
            raise TypeError(f"model must be a dynamics model (a {method} method and a device, as "
                            f"agent.model has), got {type(model).__name__}")  # fmt: skip
        if generator.device.type != model.device.type:
            raise ValueError(
                f"generator is on {generator.device}, the model on {model.device}: imagine needs "
                "a generator on the model's device (Algorithm.device_gen)"
            )
        self.model, self.task, self.generator = model, task, generator
        self.propagation = propagation
        self.state_bound = _checked_bound(state_bound, task.obs_dim)
        self.cut = cut  # a step whose ensemble disagreement passes it leaves the trusted region
        self.truncate = cut is not None  # a cut trajectory, and a diverged one, bootstraps

    def rollout(
        self,
        policy: GaussianPolicy,
        start_states: np.ndarray | torch.Tensor,
        n_trajectories: int,
        horizon: int,
        *,
        start_prev: tuple[np.ndarray, np.ndarray] | None = None,
        members: Sequence[int] | None = None,
        policy_params: dict[str, torch.Tensor] | None = None,
        drop_diverged: bool = True,
    ) -> tuple[TrajectoryBatch, ImagineInfo]:
        """Roll out fictitious trajectories of up to ``horizon`` steps with ``policy``, all at
        once; returns them with an :class:`ImagineInfo`.

        Start states are drawn (with replacement, by the generator) from ``start_states``:
        initial states observed in real episodes. Step 0 uses the first-step model f0, later
        steps the second-order model; ``start_prev = (s_prev, a_prev)``, each start state's
        predecessor state and action (rows aligned with ``start_states``), branches from states
        inside real trajectories: the first step then uses the second-order model too.

        * 'sample' and 'mean': ``n_trajectories`` trajectories;
        * 'per_member': ``n_trajectories`` trajectories on *each* of ``members``, member k
          stepping its own group; the batch is member-major (row ``j * n_trajectories + i`` is
          trajectory i of ``members[j]``); ``policy_params`` gives one parameter set of
          ``policy`` per member group (leading dimension ``len(members)``, e.g. adapted
          policies), None acts with ``policy`` itself.

        Clipping, rewards, terminations and divergence: see the module docstring.
        """
        n_trajectories, horizon, members = self._checked(
            policy, n_trajectories, horizon, members, policy_params
        )
        task, model, generator = self.task, self.model, self.generator
        starts, prev = _checked_starts(task, start_states, start_prev)
        device = model.device
        groups = 1 if members is None else len(members)
        n = groups * n_trajectories
        # start indices are drawn on the CPU generator's stream when the model is on the CPU
        idx = torch.randint(0, len(starts), (n,), generator=generator, device=device)
        s = starts.to(device)[idx]
        s_prev, a_prev = (None, None) if prev is None else (x.to(device)[idx] for x in prev)
        act = _actor(policy, policy_params, groups)
        step = _stepper(model, members, self.propagation == "mean", generator)
        out = _Rollout(n, horizon, task.obs_dim, task.act_dim, device)
        fns, box = _reward_and_termination(model, task), (task.action_low, task.action_high)
        out.run((s, s_prev, a_prev), act, step, fns, box, (self.state_bound, self.uncertain()),
                generator)  # fmt: skip
        batch = out.batch(self.truncate)
        keep = ~out.diverged | (out.lengths > 0) if self.truncate else ~out.diverged
        batch = batch.select(keep if drop_diverged else torch.ones_like(keep))  # trims padding
        return batch, out.info()

    def _checked(self, policy, n_trajectories, horizon, members, policy_params):
        """:meth:`rollout`'s policy, counts, members and per-member parameters checked, each
        mistake one error; returns the counts and the members as Python ints."""
        if (self.propagation == "per_member") != (members is not None):
            raise ValueError("members go with propagation='per_member', and only with it")
        if policy_params is not None and members is None:
            raise ValueError("policy_params (one policy per member) needs members")
        if not isinstance(policy, GaussianPolicy):
            raise TypeError(f"policy must be a GaussianPolicy (agent.policy), got "
                            f"{type(policy).__name__}")  # fmt: skip
        for name, value in (("n_trajectories", n_trajectories), ("horizon", horizon)):
            require(as_int(value), positive_int, name)
        if members is not None:
            K = getattr(getattr(self.model, "config", None), "ensemble_size", None)
            members = member_indices(members, K)  # any object with step may serve as a model
        if policy_params is not None:
            _check_params(policy, policy_params, len(members))
        return as_int(n_trajectories), as_int(horizon), members

    def uncertain(self):
        """``(s, a, s_prev, a_prev) -> [N] bool``: the steps past ``cut`` (None without one)."""
        if self.cut is None:
            return None
        model, cut = self.model, self.cut

        def past_cut(s, a, s_prev, a_prev):
            if s_prev is None:  # the first-step model's disagreement has its own scale
                return torch.zeros(len(s), dtype=torch.bool, device=s.device)
            return model.disagreement(s, a, s_prev, a_prev) > cut

        return past_cut


def imagine(
    model: DynamicsModel,
    task: Task,
    policy: GaussianPolicy,
    start_states: np.ndarray | torch.Tensor,
    n_trajectories: int,
    horizon: int,
    generator: torch.Generator,
    **options: Any,
) -> tuple[TrajectoryBatch, ImagineInfo]:
    """One :meth:`Imagination.rollout` in a call, for one-off use (an algorithm builds an
    :class:`Imagination` once per iteration). ``options``: the engine's ``deterministic``
    (False) and ``state_bound`` (None), and the rollout's keywords (``members``,
    ``policy_params``, ``drop_diverged``, ``start_prev``); propagation 'per_member' where
    ``members`` are given, else 'mean' with ``deterministic``, else 'sample'."""
    engine_keys = {"deterministic": False, "state_bound": None}
    rollout_keys = {"members", "policy_params", "drop_diverged", "start_prev"}
    unknown = set(options) - set(engine_keys) - rollout_keys
    if unknown:
        raise TypeError(f"imagine got {sorted(unknown)}; it takes "
                        f"{', '.join([*engine_keys, *sorted(rollout_keys)])}")  # fmt: skip
    if not isinstance(generator, torch.Generator):
        raise TypeError(f"generator must be a torch.Generator (imagination's randomness is "
                        f"explicit), got {type(generator).__name__}")  # fmt: skip
    engine = {k: options.pop(k, v) for k, v in engine_keys.items()}
    check_flag(engine["deterministic"], "deterministic")
    check_flag(options.get("drop_diverged", True), "drop_diverged")
    members = options.get("members")
    propagation = (
        "per_member" if members is not None else "mean" if engine["deterministic"] else "sample"
    )
    imagination = Imagination(model, task, generator, propagation, engine["state_bound"])
    return imagination.rollout(policy, start_states, n_trajectories, horizon, **options)


def _check_params(policy: GaussianPolicy, params: Any, groups: int) -> None:
    """``policy_params``: every parameter of ``policy`` by name, each a tensor of its dtype with
    one leading row per member group; else one error (a missing key silently kept the
    policy's own weights, an extra one was ignored)."""
    own = dict(policy.named_parameters())
    if not isinstance(params, dict):
        raise TypeError(f"policy_params must be a dict of the policy's parameters by name "
                        f"(each [members, *shape]), got {type(params).__name__}")  # fmt: skip
    if set(params) != set(own):
        missing, extra = sorted(set(own) - set(params)), sorted(set(params) - set(own))
        raise ValueError(f"policy_params must name each of the policy's parameters once "
                         f"({', '.join(own)}); missing {missing}, unknown {extra}")  # fmt: skip
    for name, value in params.items():
        want = (groups, *own[name].shape)
        if not torch.is_tensor(value) or value.dtype != own[name].dtype or value.shape != want:
            got = (f"{value.dtype} {tuple(value.shape)}" if torch.is_tensor(value)
                   else type(value).__name__)  # fmt: skip
            raise ValueError(f"policy_params[{name!r}] must be a {own[name].dtype} tensor of "
                             f"shape {want} (one row per member), got {got}")  # fmt: skip
        if not bool(torch.isfinite(value).all()):
            raise NonFiniteError(f"policy_params[{name!r}] holds NaN or inf")


def _reward_and_termination(model, task):
    """The model's learned heads where it has them (tasks without the function, or forced),
    else the task's functions (any object with step/device serves as a model)."""
    reward_fn = model.reward if getattr(model, "learns_reward", False) else task.reward_fn
    learned_done = getattr(model, "learns_termination", False)
    return reward_fn, model.terminated if learned_done else task.termination_fn


def _checked_bound(bound, obs_dim: int) -> torch.Tensor | None:
    """``state_bound`` as a float32 tensor (a number, or one per observation dimension), each
    positive (inf: that dimension unbounded), or None; else one error naming what is
    allowed."""
    if bound is None:
        return None
    array = real_array(bound, "state_bound")
    out = torch.as_tensor(array.astype(np.float64), dtype=torch.float32)
    shaped = array.dtype.kind != "b" and out.ndim <= 1 and out.numel() in (1, obs_dim)
    if not shaped or not bool((out > 0).all()):  # NaN fails this too
        shown = repr(bound) if out.ndim == 0 else f"shape {tuple(out.shape)}"
        raise ValueError(f"state_bound = {shown} is invalid; allowed: None, or a positive "
                         f"number (float32: from 1.2e-38), or {obs_dim} of them (one per "
                         "observation)")  # fmt: skip
    return out


def _rows(x, name: str, width: int, what: str) -> torch.Tensor:
    """``x`` as a float32 ``[M, width]`` tensor of finite numbers, else one error."""
    array = real_array(x, name)
    if array.ndim != 2 or array.shape[1] != width or len(array) == 0:
        shape = f"{x!r:.60}" if array.ndim == 0 else f"shape {array.shape}"
        raise ValueError(f"{name} must be [M >= 1, {width}] ({what}), got {shape}")
    wide = array.astype(np.float64)
    rows = torch.as_tensor(wide, dtype=torch.float32)
    for values, what in ((torch.as_tensor(wide), "non-finite values"),
                         (rows, "values beyond float32's range (|x| > 3.4e38)")):  # fmt: skip
        if not bool(torch.isfinite(values).all()):
            bad = (~torch.isfinite(values)).any(-1).nonzero().reshape(-1).tolist()
            raise ValueError(f"{name} hold {what} (rows {bad[:5]}); imagination starts from "
                             "real, finite states")  # fmt: skip
    return rows


def _checked_starts(
    task, start_states, start_prev
) -> tuple[torch.Tensor, list[torch.Tensor] | None]:
    """The start states (and their predecessors) as float32 tensors, shapes and values
    checked."""
    starts = _rows(start_states, "start_states", task.obs_dim, "one observation per row")
    if start_prev is None:
        return starts, None
    if not isinstance(start_prev, list | tuple) or len(start_prev) != 2:
        raise ValueError("start_prev must be a pair (s_prev [M, obs_dim], a_prev [M, act_dim]), "
                         f"got {type(start_prev).__name__}")  # fmt: skip
    prev = [
        _rows(x, name, width, "one row per start")
        for x, name, width in zip(
            start_prev,
            ("start_prev[0]", "start_prev[1]"),
            (task.obs_dim, task.act_dim),
            strict=True,
        )
    ]
    if len(prev[0]) != len(starts) or len(prev[1]) != len(starts):
        raise ValueError("start_prev must have one (state, action) row per start state")
    return starts, prev


class _Rollout:
    """The padded buffers of ``n`` imagined trajectories of up to ``T`` steps and their
    per-trajectory state (alive, diverged, terminated, length), filled by :meth:`run`. The
    buffers grow with the steps actually taken (doubling, up to ``T``): memory follows the
    longest imagined trajectory, not the horizon."""

    FIRST_WIDTH = 64

    def __init__(self, n: int, T: int, obs_dim: int, act_dim: int, device) -> None:
        self.T, self.device = T, device
        self.width = min(T, self.FIRST_WIDTH)
        self.obs = torch.zeros(n, self.width + 1, obs_dim, device=device)
        self.acts = torch.zeros(n, self.width, act_dim, device=device)
        self.rews = torch.zeros(n, self.width, device=device)
        self.logps = torch.zeros(n, self.width, device=device)
        self.alive = torch.ones(n, dtype=torch.bool, device=device)  # not yet terminated
        self.diverged = torch.zeros(n, dtype=torch.bool, device=device)
        self.lengths = torch.full((n,), T, dtype=torch.long, device=device)
        self.terminated = torch.zeros(n, dtype=torch.bool, device=device)
        self.diverged_at = torch.full((n,), T, dtype=torch.long, device=device)
        self.diverged_dim = torch.full((n,), -1, dtype=torch.long, device=device)

    def grow(self) -> None:
        """Double the buffers' width (at most ``T``), the new steps zero."""
        extra = min(self.T, 2 * self.width) - self.width

        def wider(x: torch.Tensor) -> torch.Tensor:
            pad = torch.zeros(x.shape[0], extra, *x.shape[2:], dtype=x.dtype, device=x.device)
            return torch.cat([x, pad], dim=1)

        self.obs, self.acts, self.rews, self.logps = map(
            wider, (self.obs, self.acts, self.rews, self.logps)
        )
        self.width += extra

    def run(self, start, act, step, fns, box, limits, generator) -> None:
        """Step every trajectory from ``start = (s, s_prev, a_prev)`` until the horizon, or
        until none is alive; ``fns = (reward_fn, termination_fn)``, ``box = (low, high)``,
        ``limits = (state bound or None, uncertain step test or None)``."""
        s, s_prev, a_prev = start
        bound, uncertain = limits
        reward_fn, termination_fn = fns
        low, high = (torch.as_tensor(x, dtype=torch.float32, device=self.device) for x in box)
        if bound is not None:
            bound = bound.to(self.device)
        self.obs[:, 0] = s
        with torch.no_grad():
            for t in range(self.T):
                if t == self.width:
                    self.grow()
                a, logp = act(s, generator)
                a_env = torch.minimum(torch.maximum(a, low), high)
                s_next = step(s, a_env, s_prev, a_prev)
                out_of = ~torch.isfinite(s_next)
                if bound is not None:
                    out_of |= s_next.abs() > bound
                left = out_of.any(-1)
                bad = left | uncertain(s, a_env, s_prev, a_prev) if uncertain else left
                first = self.alive & bad & ~self.diverged
                self.diverged_at = torch.where(first, t, self.diverged_at)
                dim = torch.where(left, out_of.int().argmax(-1), -1)  # -1: cut, no dimension
                self.diverged_dim = torch.where(first, dim, self.diverged_dim)
                self.diverged |= self.alive & bad
                s_next = torch.where(bad[:, None], s, s_next)  # keep the batch finite
                r = reward_fn(s, a_env, s_next)
                done = termination_fn(s_next)
                self.obs[:, t + 1], self.acts[:, t] = s_next, a
                self.rews[:, t], self.logps[:, t] = r, logp
                ends = self.alive & done
                self.lengths = torch.where(ends, torch.full_like(self.lengths, t + 1), self.lengths)
                self.terminated |= ends
                self.alive &= ~done
                if not bool((self.alive & ~self.diverged).any()):
                    break
                s_prev, a_prev, s = s, a_env, s_next

    def info(self) -> ImagineInfo:
        """The :class:`ImagineInfo` of the rollout (after :meth:`batch`)."""
        d = self.diverged
        if not bool(d.any()):
            return ImagineInfo(0, int(self.lengths.sum()))
        step = float(self.diverged_at[d].float().median())
        dim = int(torch.mode(self.diverged_dim[d]).values)
        return ImagineInfo(int(d.sum()), int(self.lengths.sum()), step, dim)

    def batch(self, truncate: bool = False) -> TrajectoryBatch:
        """The trajectories, diverged ones with length 0 (``truncate``: cut at their last state
        inside the bound, not terminated), padding zeroed (no trajectory is longer than the
        buffers: the loop stops once none is alive)."""
        T, device, diverged = self.width, self.device, self.diverged
        # a trajectory diverged while alive, so it had not terminated before its cut
        kept = self.diverged_at if truncate else torch.zeros_like(self.lengths)
        self.lengths = torch.where(diverged, kept, self.lengths)
        if truncate:  # a cut trajectory bootstraps where it stops
            self.terminated &= ~diverged
        lengths = self.lengths
        mask = torch.arange(T, device=device)[None, :] < lengths[:, None]
        obs_mask = torch.arange(T + 1, device=device)[None, :] <= lengths[:, None]
        if not truncate:
            obs_mask &= ~diverged[:, None]
        return TrajectoryBatch(
            obs=self.obs * obs_mask[..., None],  # padding is zeros, as in whole trajectories
            actions=self.acts * mask[..., None],
            rewards=self.rews * mask,
            log_probs=self.logps * mask,
            mask=mask,
            lengths=lengths,
            bootstrap=~self.terminated,
            is_real=torch.zeros(len(lengths), dtype=torch.bool, device=device),
        )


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
