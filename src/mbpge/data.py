"""Trajectories from any source (real or imagined), their padded batch, and the dataset D.

A :class:`Trajectory` is one whole episode piece ``s_0, a_0, r_0, ..., a_{T-1}, r_{T-1}, s_T``.
:class:`TrajectoryBatch` pads many of them to ``[N, T_max]`` with a mask so that GAE and the
losses run vectorised over trajectories of different lengths.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, NamedTuple

import numpy as np
import torch

Source = Literal["real", "model"]


@dataclass
class Trajectory:
    """One trajectory. ``observations`` has ``T + 1`` rows; the others have ``T``.

    ``actions`` are the policy's samples (before clipping to the action box; the log-probability
    is of these), ``terminated`` means ``s_T`` is terminal (no bootstrap), ``truncated`` means the
    horizon cut it (bootstrap ``V(s_T)``).
    """

    observations: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    log_probs: np.ndarray
    terminated: bool
    truncated: bool
    source: Source = "real"

    def __post_init__(self) -> None:
        T = len(self.actions)
        if T < 1:
            raise ValueError("a trajectory needs at least one step")
        if self.observations.shape[0] != T + 1:
            raise ValueError(
                f"observations must have T + 1 = {T + 1} rows, got {self.observations.shape[0]}"
            )
        if self.rewards.shape != (T,) or self.log_probs.shape != (T,):
            raise ValueError(
                f"rewards and log_probs must have shape ({T},), got "
                f"{self.rewards.shape} and {self.log_probs.shape}"
            )
        if self.source not in ("real", "model"):
            raise ValueError(f"source must be 'real' or 'model', got {self.source!r}")

    def __len__(self) -> int:
        return len(self.actions)

    @property
    def total_return(self) -> float:
        """Undiscounted return R(tau) = sum_t r_t (the quantity of eq. 16)."""
        return float(self.rewards.sum())


def pad_stack(arrays: list[np.ndarray], length: int) -> np.ndarray:
    """Stack arrays of shape [T_i, ...] into [N, length, ...], zero padded."""
    first = arrays[0]
    out = np.zeros((len(arrays), length, *first.shape[1:]), dtype=first.dtype)
    for i, a in enumerate(arrays):
        out[i, : len(a)] = a
    return out


@dataclass
class TrajectoryBatch:
    """Padded, masked tensors of N trajectories (obs ``[N, T_max + 1, d]``, mask ``[N, T_max]``).

    ``lengths[i]`` is the number of steps of trajectory i; ``bootstrap[i]`` is True when
    ``V(s_T)`` must be used (not terminated).
    """

    obs: torch.Tensor
    actions: torch.Tensor
    rewards: torch.Tensor
    log_probs: torch.Tensor
    mask: torch.Tensor
    lengths: torch.Tensor
    bootstrap: torch.Tensor
    is_real: torch.Tensor

    @classmethod
    def from_trajectories(
        cls, trajectories: list[Trajectory], device: torch.device | str = "cpu"
    ) -> TrajectoryBatch:
        if not trajectories:
            raise ValueError("cannot batch an empty list of trajectories")
        lengths = np.array([len(t) for t in trajectories])
        T = int(lengths.max())

        def as_t(x: np.ndarray, dtype=torch.float32) -> torch.Tensor:
            return torch.as_tensor(x, dtype=dtype, device=device)

        mask = np.arange(T)[None, :] < lengths[:, None]
        return cls(
            obs=as_t(pad_stack([t.observations for t in trajectories], T + 1)),
            actions=as_t(pad_stack([t.actions for t in trajectories], T)),
            rewards=as_t(pad_stack([t.rewards for t in trajectories], T)),
            log_probs=as_t(pad_stack([t.log_probs for t in trajectories], T)),
            mask=as_t(mask, torch.bool),
            lengths=as_t(lengths, torch.long),
            bootstrap=as_t(np.array([not t.terminated for t in trajectories]), torch.bool),
            is_real=as_t(np.array([t.source == "real" for t in trajectories]), torch.bool),
        )

    @classmethod
    def of(
        cls, x: TrajectoryBatch | list[Trajectory], device: torch.device | str = "cpu"
    ) -> TrajectoryBatch:
        """``x`` itself when it is a batch, else the batch of the trajectory list ``x``."""
        return x if isinstance(x, TrajectoryBatch) else cls.from_trajectories(x, device)

    @classmethod
    def cat(cls, batches: list[TrajectoryBatch]) -> TrajectoryBatch:
        """One batch of the trajectories of ``batches``, in order, padded to the longest."""
        batches = [b for b in batches if b.n_trajectories]
        if not batches:
            raise ValueError("cannot concatenate batches that hold no trajectory")
        if len(batches) == 1:
            return batches[0]
        T = max(b.max_length for b in batches)

        def pad(x: torch.Tensor, length: int) -> torch.Tensor:
            x = x[:, :length]
            extra = length - x.shape[1]
            if extra == 0:
                return x
            return torch.cat([x, x.new_zeros((x.shape[0], extra, *x.shape[2:]))], 1)

        return cls(
            obs=torch.cat([pad(b.obs, T + 1) for b in batches]),
            actions=torch.cat([pad(b.actions, T) for b in batches]),
            rewards=torch.cat([pad(b.rewards, T) for b in batches]),
            log_probs=torch.cat([pad(b.log_probs, T) for b in batches]),
            mask=torch.cat([pad(b.mask, T) for b in batches]),
            lengths=torch.cat([b.lengths for b in batches]),
            bootstrap=torch.cat([b.bootstrap for b in batches]),
            is_real=torch.cat([b.is_real for b in batches]),
        )

    def select(self, keep: torch.Tensor) -> TrajectoryBatch:
        """The trajectories where ``keep`` (bool ``[N]``) is True, trimmed to the longest."""
        T = int(self.lengths[keep].max()) if bool(keep.any()) else 0
        return TrajectoryBatch(
            obs=self.obs[keep, : T + 1],
            actions=self.actions[keep, :T],
            rewards=self.rewards[keep, :T],
            log_probs=self.log_probs[keep, :T],
            mask=self.mask[keep, :T],
            lengths=self.lengths[keep],
            bootstrap=self.bootstrap[keep],
            is_real=self.is_real[keep],
        )

    @property
    def n_trajectories(self) -> int:
        return int(self.lengths.shape[0])

    @property
    def max_length(self) -> int:
        return int(self.mask.shape[1])

    @property
    def n_steps(self) -> int:
        return int(self.lengths.sum())

    @property
    def terminated(self) -> torch.Tensor:
        """True where ``s_T`` is terminal (bool ``[N]``)."""
        return ~self.bootstrap

    def returns(self) -> torch.Tensor:
        """Undiscounted return ``R(tau) = sum_t r_t`` of every trajectory (eq. 16), ``[N]``,
        summed in float64."""
        return (self.rewards.double() * self.mask).sum(-1)

    def to_trajectories(self, source: Source = "model") -> list[Trajectory]:
        """The batch as a list of :class:`Trajectory` (float64 numpy; for inspection and tests)."""
        L = self.lengths.cpu().numpy()
        obs, act = self.obs.cpu().double().numpy(), self.actions.cpu().double().numpy()
        rew, logp = self.rewards.cpu().double().numpy(), self.log_probs.cpu().double().numpy()
        term = self.terminated.cpu().numpy()
        return [
            Trajectory(
                observations=obs[i, : L[i] + 1],
                actions=act[i, : L[i]],
                rewards=rew[i, : L[i]],
                log_probs=logp[i, : L[i]],
                terminated=bool(term[i]),
                truncated=not bool(term[i]),
                source=source,
            )
            for i in range(len(L))
        ]

    def advantages(
        self,
        value: Callable[[torch.Tensor], torch.Tensor],
        gamma: float,
        lam: float,
        bootstrap_at_horizon: bool = True,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """:func:`gae` advantages and value targets ``[N, T_max]``, with ``V(s_t)`` from
        ``value`` evaluated on every padded observation (no gradient).
        ``bootstrap_at_horizon=False`` is the paper's finite-horizon return (eq. 2): rewards
        after the horizon T count as 0, so a truncated trajectory adds no ``V(s_T)`` either."""
        with torch.no_grad():
            values = value(self.obs)
        return gae(
            self.rewards,
            values,
            self.mask,
            self.lengths,
            self.bootstraps(bootstrap_at_horizon),
            gamma,
            lam,
        )

    def bootstraps(self, at_horizon: bool = True) -> torch.Tensor:
        """Per trajectory, whether GAE adds ``V(s_T)``: at truncation by the horizon when
        ``at_horizon`` (the infinite-horizon view), never otherwise (eq. 2)."""
        return self.bootstrap if at_horizon else torch.zeros_like(self.bootstrap)


def gae(
    rewards: torch.Tensor,
    values: torch.Tensor,
    mask: torch.Tensor,
    lengths: torch.Tensor,
    bootstrap: torch.Tensor,
    gamma: float = 0.99,
    lam: float = 0.95,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Generalised advantage estimation (Schulman et al. 2015b), vectorised over trajectories.

    ``values`` is ``V(s_t)`` for ``t = 0..T_max`` (shape ``[N, T_max + 1]``). At ``t = T_i`` the
    value is kept only where ``bootstrap`` (truncation) and zeroed at termination. Returns
    ``(advantages, returns)`` of shape ``[N, T_max]``, zero outside the mask;
    ``returns = advantages + V(s_t)`` are the value targets.
    """
    N, T = rewards.shape
    idx = torch.arange(T + 1, device=values.device)
    # V(s_{t+1}) with the terminal value zeroed and everything past the end zeroed
    alive_next = (idx[None, :] < lengths[:, None]) | (
        (idx[None, :] == lengths[:, None]) & bootstrap[:, None]
    )
    v = values * alive_next
    deltas = (rewards + gamma * v[:, 1:] - values[:, :-1]) * mask
    adv = torch.zeros_like(rewards)
    running = torch.zeros(N, dtype=rewards.dtype, device=rewards.device)
    gl = gamma * lam
    for t in range(T - 1, -1, -1):
        running = deltas[:, t] + gl * running * mask[:, t]
        adv[:, t] = running
    adv = adv * mask
    return adv, (adv + values[:, :-1]) * mask


class StoredTrajectory(NamedTuple):
    """One real trajectory in D: observations ``[T+1, obs]``, actions as the env received them
    ``[T, act]``, the simulator's rewards ``[T]`` and whether ``s_T`` is terminal."""

    obs: np.ndarray
    acts: np.ndarray
    rewards: np.ndarray
    terminated: bool


class TransitionDataset:
    """Dataset D of real trajectories kept whole, for fitting dynamics models.

    Stores what a second-order model needs: ``(s_{t-1}, a_{t-1}, s_t, a_t, s_{t+1})`` rows for
    ``t >= 1`` and the first transitions ``(s_0, a_0, s_1)`` separately, plus the initial states;
    and for learned reward and termination heads the rewards and terminal flags.
    Actions are stored as the environment received them (clipped to the action box).
    """

    def __init__(self) -> None:
        self.trajectories: list[StoredTrajectory] = []

    def add(self, trajectories: list[Trajectory], action_low, action_high) -> None:
        for t in trajectories:
            if t.source != "real":
                raise ValueError("only real trajectories belong in the dataset D")
            acts = np.clip(t.actions, action_low, action_high).astype(np.float32)
            self.trajectories.append(
                StoredTrajectory(
                    t.observations.astype(np.float32),
                    acts,
                    np.asarray(t.rewards, dtype=np.float32),
                    bool(t.terminated),
                )
            )

    def __len__(self) -> int:
        return sum(len(t.acts) for t in self.trajectories)

    @property
    def n_trajectories(self) -> int:
        return len(self.trajectories)

    def initial_states(self) -> np.ndarray:
        return np.stack([t.obs[0] for t in self.trajectories])

    def split(self, every: int) -> tuple[TransitionDataset, TransitionDataset]:
        """(train, hold-out) by whole trajectories: every ``every``-th trajectory is held out
        (the last one when none is yet); a single trajectory is both (nothing to hold out)."""
        n = len(self.trajectories)
        hold = np.array([(i % every) == every - 1 for i in range(n)])
        if not hold.any():
            hold[-1] = n > 1
        train, val = TransitionDataset(), TransitionDataset()
        train.trajectories = [t for t, h in zip(self.trajectories, hold, strict=True) if not h]
        val.trajectories = [t for t, h in zip(self.trajectories, hold, strict=True) if h]
        if not val.trajectories:
            val.trajectories = list(train.trajectories)
        return train, val

    def first_step(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(s_0, a_0, s_1) of every trajectory."""
        s0 = np.stack([t.obs[0] for t in self.trajectories])
        a0 = np.stack([t.acts[0] for t in self.trajectories])
        s1 = np.stack([t.obs[1] for t in self.trajectories])
        return s0, a0, s1

    def has_second_order(self) -> bool:
        """True when some trajectory has two steps (a row for the second-order model)."""
        return any(len(t.acts) >= 2 for t in self.trajectories)

    def second_order(self) -> tuple[np.ndarray, ...]:
        """(s_t, a_t, s_{t-1}, a_{t-1}, s_{t+1}) for every t >= 1 of every trajectory."""
        parts = [
            (o[1:-1], a[1:], o[:-2], a[:-1], o[2:]) for o, a, *_ in self.trajectories if len(a) >= 2
        ]
        if not parts:
            raise ValueError("no trajectory has two steps; second-order data is empty")
        return tuple(np.concatenate(col) for col in zip(*parts, strict=True))

    def transitions(self) -> tuple[np.ndarray, ...]:
        """(s_t, a_t, s_{t+1}, r_t, terminated_t) for every step: ``terminated_t`` is True only
        at the last step of a trajectory that ended by termination (never at truncation)."""
        parts = []
        for o, a, r, term in self.trajectories:
            done = np.zeros(len(a), dtype=bool)
            done[-1] = term
            parts.append((o[:-1], a, o[1:], r, done))
        return tuple(np.concatenate(col) for col in zip(*parts, strict=True))

    def state_dict(self) -> dict:
        return {
            "observations": [torch.from_numpy(t.obs) for t in self.trajectories],
            "actions": [torch.from_numpy(t.acts) for t in self.trajectories],
            "rewards": [torch.from_numpy(t.rewards) for t in self.trajectories],
            "terminated": torch.tensor([t.terminated for t in self.trajectories]),
        }

    def load_state_dict(self, state: dict) -> None:
        obs, acts = state["observations"], state["actions"]
        # checkpoints from before learned heads did not keep rewards (NaN: never fitted on)
        rewards = state.get("rewards") or [torch.full((len(a),), float("nan")) for a in acts]
        term = state.get("terminated", torch.zeros(len(acts), dtype=torch.bool))
        self.trajectories = [
            StoredTrajectory(o.numpy(), a.numpy(), r.numpy(), bool(d))
            for o, a, r, d in zip(obs, acts, rewards, term.tolist(), strict=True)
        ]
