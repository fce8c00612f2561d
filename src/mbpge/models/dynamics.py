"""Second-order dynamics model on two anchored ensembles (paper Appendix A.2, "Dynamics Model").

* main ensemble ``f(s_t, a_t, s_{t-1}, a_{t-1}) -> s_{t+1} - s_t`` (second-order Markov
  assumption, Fu et al. 2015), paper sizes 4 ReLU layers of 1000/900/800/700;
* first-step ensemble ``f0(s_0, a_0) -> s_1 - s_0`` (3 x 50), because ``s_{-1}, a_{-1}`` do not
  exist at the first step of a rollout;
* inputs and targets normalised to zero mean and unit variance from the training data,
  a held-out split (every ``holdout_every``-th trajectory, fixed once assigned), shuffling, early
  stopping with Prechelt's GL criterion (``GL(t) = 100 (E_va(t) / E_opt(t) - 1) > threshold``)
  with each member's best weights restored;
* warm start: refitting continues from the current weights and optimiser state (the anchors
  stay, so the MAP target is unchanged) with a cap on gradient steps per fit.

The model knows nothing of algorithms: it sees a :class:`~mbpge.data.TransitionDataset`.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
import torch

from mbpge.config import (
    boolean,
    layer_sizes,
    non_negative,
    one_of,
    optional,
    positive,
    positive_int,
    setting,
)
from mbpge.data import TransitionDataset
from mbpge.hardware import resolve_bf16
from mbpge.models.ensemble import VARIANCES
from mbpge.models.regressor import EnsembleRegressor
from mbpge.models.scoring import classification_scores, gaussian_scores, regression_scores

MAIN_STAT_KEYS = (
    "epochs",
    "steps",
    "holdout_mse",
    "rmse",
    "rmse_no_change",
    "rmse_normalized",
    "rmse_no_change_normalized",
    "nll",
    "coverage_1sigma",
    "coverage_2sigma",
    "n_holdout",
)

PRESETS: dict[str, tuple[int, ...]] = {
    "paper": (1000, 900, 800, 700),
    "fast": (200, 200, 200, 200),
}


@dataclass
class DynamicsConfig:
    """Dynamics model settings (Appendix A.2 where the paper gives them)."""

    preset: str = setting("fast", one_of(*PRESETS))
    """Main ensemble size: 'paper' (1000/900/800/700 ReLU) or 'fast' (4 x 200, CPU default)."""
    hidden: tuple[int, ...] | None = setting(
        None, optional(layer_sizes), "a non-empty list of positive integers"
    )
    """Explicit main-ensemble hidden layers (overrides preset)."""
    first_hidden: tuple[int, ...] = setting((50, 50, 50), layer_sizes)
    """Hidden layers of the first-step ensemble f0 (paper: 3 x 50)."""
    ensemble_size: int = setting(5, positive_int)
    """K, members per ensemble (Table 1)."""
    noise_var: float = setting(1e-5, positive)
    """sigma_epsilon^2, data-noise variance estimate in normalised target units (Table 1)."""
    lr: float = setting(1e-3, positive)
    """Adam step size."""
    batch_size: int = setting(256, positive_int)
    """Minibatch size per member."""
    max_epochs: int = setting(100, positive_int)
    """Epoch cap of one fit."""
    max_steps: int | None = setting(
        None, optional(positive_int), "an integer from 1 to 2**31 - 1, or null (no cap)"
    )
    """Gradient-step cap of one fit after the first (warm-started refits); None: epochs only."""
    gl_threshold: float = setting(5.0, non_negative)
    """Prechelt's GL_alpha (percent): a member is over-fitting when its GL exceeds it."""
    gl_strips: int = setting(3, positive_int)
    """Stop once every member's GL has exceeded ``gl_threshold`` for this many consecutive epochs
    (a single noisy epoch early in training does not end the fit; best weights are restored)."""
    holdout_every: int = setting(10, positive_int)
    """Every n-th real trajectory is held out (validation, early stopping, calibration)."""
    exclude_position_inputs: bool = setting(True, boolean)
    """Drop absolute root positions (x, and y where observed) from the model inputs; their deltas
    are still predicted. Dynamics do not depend on where the robot stands."""
    bf16: bool | str = setting("auto", one_of(True, False, "auto"))
    """bfloat16 autocast for the training steps of the main ensemble and the heads: 'auto' = true
    exactly on CPUs with AMX (resolved and recorded when a run starts). Costs: docs/speed.md."""
    variance: str = setting("per_dim", one_of(*VARIANCES))
    """Predictive variance (eq. 15): 'per_dim', each output's own member spread (Pearce et al.
    2018), or 'isotropic', eq. 15 as printed (the spread summed over the outputs)."""
    clip_obs: bool = setting(False, boolean)
    """Clip predicted next states to the bounds of the task's observation function (Hopper and
    Walker2d observe velocities clipped to [-10, 10]), so imagined states stay where real ones
    can be."""
    learn_reward: bool = setting(False, boolean)
    """Learn a reward head ``r(s_t, a_t, s_{t+1})`` on D (regression) and score imagined steps
    with it instead of the task's function; always on for a task without a reward function."""
    learn_termination: bool = setting(False, boolean)
    """Learn a termination head on D (a regression on the 0/1 ``terminated`` flag, never on
    truncation; terminal where it predicts > 0.5); always on for a task without a termination
    function."""
    head_hidden: tuple[int, ...] = setting((200, 200), layer_sizes)
    """Hidden layers of the learned reward and termination heads (each an ensemble of K)."""
    anchored: bool = setting(True, boolean)
    """False: plain point-estimate members with Adam weight decay (MB-MPO's models)."""
    weight_decay: float = setting(0.0, non_negative)
    """L2 weight decay when ``anchored=False`` (MB-MPO: 1e-4, Appendix A.2)."""

    def main_hidden(self) -> tuple[int, ...]:
        if self.hidden is not None:
            return tuple(self.hidden)
        if self.preset not in PRESETS:
            raise ValueError(
                f"DynamicsConfig.preset must be one of {sorted(PRESETS)}, got {self.preset!r}"
            )
        return PRESETS[self.preset]


class DynamicsModel(torch.nn.Module):
    """Predicts ``s_{t+1}`` from ``(s_t, a_t, s_{t-1}, a_{t-1})``, or from ``(s_0, a_0)`` at the
    first step, by sampling the anchored ensembles' predictive Gaussians."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        config: DynamicsConfig | None = None,
        position_dims: tuple[int, ...] = (),
        generator: torch.Generator | None = None,
        device: str | torch.device = "cpu",
        obs_bounds: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        super().__init__()
        self.config = cfg = config or DynamicsConfig()
        self.obs_dim, self.act_dim = obs_dim, act_dim
        excluded = set(position_dims) if cfg.exclude_position_inputs else set()
        self.state_inputs = [i for i in range(obs_dim) if i not in excluded]
        ns = len(self.state_inputs)
        self.register_buffer("_state_idx", torch.tensor(self.state_inputs, dtype=torch.long))
        bf16 = resolve_bf16(cfg.bf16, device)
        self.main = EnsembleRegressor(
            2 * (ns + act_dim), obs_dim, cfg.main_hidden(), cfg, generator, device, bf16
        )
        # f0 stays fp32: at 3 x 50 its matmuls are too small for bf16 to pay for the casts
        # (measured slower in bf16 on an AMX CPU)
        self.first = EnsembleRegressor(
            ns + act_dim, obs_dim, tuple(cfg.first_hidden), cfg, generator, device, False
        )
        # learned reward r(s, a, s') from (s, a, s' - s) (the delta carries dx of positions the
        # inputs leave out) and termination from s'
        head = tuple(cfg.head_hidden)
        # the heads (2 x 200) train ~2x faster in bf16 on an AMX CPU, like the main ensemble
        self.reward_head = (
            EnsembleRegressor(ns + act_dim + obs_dim, 1, head, cfg, generator, device, bf16)
            if cfg.learn_reward
            else None
        )
        self.termination_head = (
            EnsembleRegressor(ns, 1, head, cfg, generator, device, bf16)
            if cfg.learn_termination
            else None
        )
        # (low, high) of the observation function; predictions are clipped to it with clip_obs
        self._bounds = None
        if cfg.clip_obs and obs_bounds is not None:
            self._bounds = tuple(
                torch.as_tensor(np.asarray(b), dtype=torch.float32, device=device)
                for b in obs_bounds
            )
        self.generator = generator
        self.trained = False
        self.last_fit: dict[str, float] = {}

    @property
    def device(self) -> torch.device:
        return self.main.ens.device

    # --- inputs ----------------------------------------------------------------------------
    def _in_first(self, s, a) -> torch.Tensor:
        return torch.cat([s[..., self._state_idx], a], -1)

    def _in_main(self, s, a, s_prev, a_prev) -> torch.Tensor:
        i = self._state_idx
        return torch.cat([s[..., i], a, s_prev[..., i], a_prev], -1)

    def _tensors(self, arrays) -> list[torch.Tensor]:
        return [
            torch.as_tensor(np.asarray(x), dtype=torch.float32, device=self.device) for x in arrays
        ]

    def first_step_data(self, dataset: TransitionDataset):
        s0, a0, s1 = self._tensors(dataset.first_step())
        return self._in_first(s0, a0), s1 - s0

    def second_order_data(self, dataset: TransitionDataset):
        s, a, sp, ap, sn = self._tensors(dataset.second_order())
        return self._in_main(s, a, sp, ap), sn - s

    # --- training --------------------------------------------------------------------------
    def fit(self, dataset: TransitionDataset, max_steps: int | None = None) -> dict[str, float]:
        """Fit (or warm-start refit) both ensembles on D; returns holdout losses and calibration.
        ``max_steps`` caps this one fit's gradient steps instead of the config's rule (e.g. to
        pre-fit a model on a large D in benchmarks)."""
        if dataset.n_trajectories == 0:
            raise ValueError("cannot fit a dynamics model on an empty dataset")
        train, val = dataset.split(self.config.holdout_every)
        g = self.generator
        first = self.first.fit(
            *self.first_step_data(train), *self.first_step_data(val), self.config, g, max_steps
        )
        stats = {f"model_first_{k}": v for k, v in first.items()}
        stats.update({f"model_{k}": float("nan") for k in MAIN_STAT_KEYS})  # same keys always
        if train.has_second_order() and val.has_second_order():
            train_xy, val_xy = self.second_order_data(train), self.second_order_data(val)
            main = self.main.fit(*train_xy, *val_xy, self.config, g, max_steps)
            stats.update({f"model_{k}": v for k, v in main.items()})
            # scored from the fit's own last pass over the hold-out (the same numbers)
            calib = self.calibration_of(*val_xy, self.main.holdout_predictions)
            stats.update({f"model_{k}": v for k, v in calib.items()})
        # else: every trajectory so far has one step; the second-order model has nothing to learn
        if self.reward_head is not None or self.termination_head is not None:
            stats.update(self._fit_heads(train, val, max_steps))
        self.trained = True
        self.last_fit = stats
        return stats

    def _reward_inputs(self, s, a, s_next) -> torch.Tensor:
        return torch.cat([s[..., self._state_idx], a, s_next - s], -1)

    def _termination_inputs(self, s_next) -> torch.Tensor:
        return s_next[..., self._state_idx]

    def _fit_heads(self, train, val, max_steps: int | None) -> dict[str, float]:
        """Fit the learned reward / termination heads on D's transitions (same hold-out split)
        and score them on the hold-out: reward RMSE against the constant (training mean)
        predictor; termination precision, recall and F1 at the 0.5 threshold."""
        tr = self._tensors(train.transitions())
        va = self._tensors(val.transitions())
        g, stats = self.generator, {}
        if self.reward_head is not None:
            x, xv = self._reward_inputs(*tr[:3]), self._reward_inputs(*va[:3])
            fit = self.reward_head.fit(
                x, tr[3][:, None], xv, va[3][:, None], self.config, g, max_steps
            )
            with torch.no_grad():
                scores = regression_scores(self.reward(*va[:3]), va[3], tr[3])
            stats.update({"model_reward_steps": fit["steps"]})
            stats.update({f"model_reward_{k}": v for k, v in scores.items()})
        if self.termination_head is not None:
            x, xv = self._termination_inputs(tr[2]), self._termination_inputs(va[2])
            y, yv = tr[4][:, None], va[4][:, None]
            fit = self.termination_head.fit(x, y, xv, yv, self.config, g, max_steps)
            with torch.no_grad():
                scores = classification_scores(self.terminated(va[2]), va[4] > 0.5)
            stats.update({"model_termination_steps": fit["steps"]})
            stats.update({f"model_termination_{k}": v for k, v in scores.items()})
        return stats

    # --- learned reward and termination ----------------------------------------------------
    @property
    def learns_reward(self) -> bool:
        return self.reward_head is not None

    @property
    def learns_termination(self) -> bool:
        return self.termination_head is not None

    def reward(self, s: torch.Tensor, a: torch.Tensor, s_next: torch.Tensor) -> torch.Tensor:
        """The learned reward head's ensemble mean for ``[B, ...]`` transitions -> ``[B]``."""
        x = self._reward_inputs(s, a, s_next)
        return self.reward_head.predict_target(x, False, None)[..., 0]

    def terminated(self, s_next: torch.Tensor) -> torch.Tensor:
        """The learned termination head: True where its ensemble mean exceeds 0.5 -> ``[B]``."""
        x = self._termination_inputs(s_next)
        return self.termination_head.predict_target(x, False, None)[..., 0] > 0.5

    # --- prediction ------------------------------------------------------------------------
    def step(
        self,
        state: torch.Tensor,
        action: torch.Tensor,
        prev_state: torch.Tensor | None = None,
        prev_action: torch.Tensor | None = None,
        sample: bool = True,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Next state for a batch ``[B, obs_dim]``: ``f0`` when ``prev_state`` is None, else the
        second-order ensemble. ``sample=True`` draws from ``N(mean, var)`` (MBPGE);
        ``sample=False`` returns the mean (MBPGE-Deterministic)."""
        with torch.no_grad():
            if prev_state is None:
                delta = self.first.predict_target(self._in_first(state, action), sample, generator)
            else:
                x = self._in_main(state, action, prev_state, prev_action)
                delta = self.main.predict_target(x, sample, generator)
        return self._observe(state + delta)

    def disagreement(
        self,
        state: torch.Tensor,
        action: torch.Tensor,
        prev_state: torch.Tensor | None = None,
        prev_action: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """How far the members disagree on a step ``[B]``: the spread of their predictions about
        their mean (eq. 15's ensemble term), in normalised target units, averaged over the
        output dimensions (the uncertainty MACURA, Frauenknecht et al. 2024, cuts rollouts on)."""
        if prev_state is None:
            return self.first.disagreement(self._in_first(state, action))
        return self.main.disagreement(self._in_main(state, action, prev_state, prev_action))

    def real_disagreement(self, dataset: TransitionDataset) -> torch.Tensor:
        """:meth:`disagreement` on every second-order real transition in D (empty before any)."""
        if not dataset.has_second_order():
            return torch.zeros(0, device=self.device)
        return self.main.disagreement(self.second_order_data(dataset)[0])

    def _observe(self, next_state: torch.Tensor) -> torch.Tensor:
        """The predicted state as the task would observe it (clipped where it clips)."""
        if self._bounds is None:
            return next_state
        return torch.clamp(next_state, *self._bounds)

    def step_members(
        self,
        state: torch.Tensor,
        action: torch.Tensor,
        prev_state: torch.Tensor | None = None,
        prev_action: torch.Tensor | None = None,
        members: list[int] | None = None,
    ) -> torch.Tensor:
        """Every member as its own deterministic model: ``state [M, B, obs] -> [M, B, obs]``,
        member ``members[j]`` (all K when None) stepping batch j (MB-MPO's tasks)."""
        if prev_state is None:
            delta = self.first.member_delta(self._in_first(state, action), members)
        else:
            x = self._in_main(state, action, prev_state, prev_action)
            delta = self.main.member_delta(x, members)
        return self._observe(state + delta)

    # --- calibration -----------------------------------------------------------------------
    def calibration(self, dataset: TransitionDataset) -> dict[str, float]:
        """Held-out quality of the second-order ensemble on real transitions in ``dataset``.

        ``rmse`` / ``rmse_no_change`` are next-state errors in raw units of the model vs the
        "no change" baseline ``s_{t+1} = s_t``; ``*_normalized`` are the same in units of each
        target dimension's training std. ``nll`` is the mean Gaussian negative log-likelihood per
        dimension (normalised units); ``coverage_1sigma`` / ``coverage_2sigma`` are the fractions
        of targets inside the predicted intervals (0.683 / 0.954 for a calibrated Gaussian).
        """
        return self.calibration_of(*self.second_order_data(dataset))

    def calibration_of(
        self, x: torch.Tensor, y: torch.Tensor, members: torch.Tensor | None = None
    ) -> dict[str, float]:
        """:meth:`calibration` on second-order inputs ``x`` and targets ``y``; ``members``: the
        main ensemble's predictions for ``x`` (``[K, N, out]``, normalised) if already made."""
        return gaussian_scores(self.main, x, y, members)

    def _heads(self) -> dict[str, EnsembleRegressor]:
        heads = {"reward": self.reward_head, "termination": self.termination_head}
        return {k: v for k, v in heads.items() if v is not None}

    def extra_state(self) -> dict[str, Any]:
        return {
            "config": asdict(self.config),
            "main_optimizer": self.main.optimizer.state_dict(),
            "first_optimizer": self.first.optimizer.state_dict(),
            "n_fits": [self.main.n_fits, self.first.n_fits],
            "head_optimizers": {
                name: head.optimizer.state_dict() for name, head in self._heads().items()
            },
            "head_fits": {name: head.n_fits for name, head in self._heads().items()},
            "trained": self.trained,
        }

    def load_extra_state(self, state: dict[str, Any]) -> None:
        self.main.optimizer.load_state_dict(state["main_optimizer"])
        self.first.optimizer.load_state_dict(state["first_optimizer"])
        self.main.n_fits, self.first.n_fits = state["n_fits"]
        for name, head in self._heads().items():
            head.optimizer.load_state_dict(state["head_optimizers"][name])
            head.n_fits = state["head_fits"][name]
        self.trained = bool(state["trained"])
