"""Model-Based Policy Gradient Enrichment (paper sec. 3, Algorithm 2, eq. 16-17).

PPO whose update batch U_PPO holds ``n_k`` real trajectories and ``ñ_k`` fictitious ones
imagined on an anchored ensemble (next states sampled from its predictive Gaussian); the share of
fictitious trajectories follows the ratio of real to fictitious mean return.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch

from mbpge.algorithms.base import (
    PAPER_POLICY,
    register_algorithm,
    return_stats,
)
from mbpge.algorithms.model_based import PAPER_MODEL, ModelBasedAlgorithm
from mbpge.algorithms.ppo import (
    LONG_EPISODE_PPO,
    PAPER_PPO,
    PPOConfig,
    PPOLearner,
    check_ppo,
)
from mbpge.collect import collect_real
from mbpge.config import (
    ConfigError,
    boolean,
    check_config,
    one_of,
    open_unit_interval,
    optional,
    positive,
    positive_int,
    setting,
    step_count,
    unit_interval,
)
from mbpge.data import Trajectory, TrajectoryBatch
from mbpge.imagine import Imagination
from mbpge.models import DynamicsConfig


class InitialStarts:
    """``imagine_start='initial'`` (Algorithm 2, line 9): imagination starts from the initial
    states in D; eq. 16's R is the real trajectories' whole return (their first H steps' when
    ``imagine_horizon`` cuts the imagined ones at H < T)."""

    def starts(self, real: list[Trajectory], dataset, box):
        """(start states, their predecessors: None, the first state has none)."""
        return dataset.initial_states(), None

    def real_return(self, real: list[Trajectory], dataset, H: int, whole: bool, box) -> float:
        """Eq. 16's R: the real trajectories' mean return (of their first H steps unless
        ``whole``)."""
        return mean_return(real, None if whole else H)

    def returns_over_d(self, dataset, H: int) -> np.ndarray:
        """The real returns over D that R averages (``ratio_scale='real_std'`` takes their
        std): each trajectory's first H steps."""
        return np.array([t.rewards[:H].sum(dtype=np.float64) for t in dataset.trajectories])


class VisitedStarts:
    """``imagine_start='visited'`` (beyond the paper, MBPO-style branching): imagination starts
    from every s_t, t >= 1, of this iteration's real trajectories (with ``window``, of the newest
    trajectories in D that hold at least ``window`` real steps: a window over D), with
    (s_{t-1}, a_{t-1}) for the second-order model; eq. 16's R is the mean over those states of
    the real return of the H steps from t (imagined starts are drawn uniformly from the same
    states)."""

    def __init__(self, window: int | None = None) -> None:
        self.window = window

    def pieces(self, real: list[Trajectory], dataset, box) -> list[tuple[np.ndarray, ...]]:
        """``(observations, actions clipped to the box, rewards)`` of the trajectories to
        branch from (those of at least 2 steps)."""
        if self.window is None:
            low, high = box
            out = [(t.observations, np.clip(t.actions, low, high), t.rewards) for t in real]
        else:
            out, steps = [], 0
            for t in reversed(dataset.trajectories):  # the newest first, until the window is full
                out.append((t.obs, t.acts, t.rewards))
                steps += len(t.acts)
                if steps >= self.window:
                    break
            out.reverse()
        return [p for p in out if len(p[1]) >= 2]

    def starts(self, real: list[Trajectory], dataset, box):
        """(every s_t, t >= 1, of the trajectories branched from, (s_{t-1}, a_{t-1}))."""
        branch = self.pieces(real, dataset, box)
        if not branch:  # no state inside a trajectory to branch from
            return InitialStarts().starts(real, dataset, box)
        states = np.concatenate([o[1 : len(a)] for o, a, _ in branch])
        prev_s = np.concatenate([o[: len(a) - 1] for o, a, _ in branch])
        prev_a = np.concatenate([a[: len(a) - 1] for _, a, _ in branch])
        return states, (prev_s, prev_a)

    def real_return(self, real: list[Trajectory], dataset, H: int, whole: bool, box) -> float:
        """Eq. 16's R: the mean over the start states of the real return of the H steps from
        each (from initial states, :class:`InitialStarts`', where there is no branch)."""
        branch = self.pieces(real, dataset, box)
        if not branch:
            return InitialStarts().real_return(real, dataset, H, whole, box)
        return float(segment_returns([r for _, _, r in branch], H).mean())

    def returns_over_d(self, dataset, H: int) -> np.ndarray:
        rewards = [t.rewards for t in dataset.trajectories]
        return segment_returns([r for r in rewards if len(r) >= 2], H)


IMAGINE_STARTS = {"initial": InitialStarts, "visited": VisitedStarts}
"""Where imagination starts, by the name ``MBPGEConfig.imagine_start`` gives."""

RATIO_SCALES = {
    "none": None,  # eq. 16 as printed: no scale
    "real_std": lambda returns: float(np.nanstd(returns)) if returns.size else 0.0,
}
"""How eq. 16 is read, by the name ``MBPGEConfig.ratio_scale`` gives: the ``scale`` of
:func:`return_ratio` from the real returns over D that R averages (None: 0, eq. 16 itself)."""


class Enrichment:
    """How imagination enriches U, built once from the config (Algorithm 2's when every switch
    is off): the imagined horizon H, where rollouts start (:meth:`starts`, line 9), how many
    rollouts (:meth:`count`, line 9), what eq. 16's R is (:meth:`real_return`, line 10) and
    how eq. 16 is read (:meth:`scale`, line 10)."""

    def __init__(self, config: MBPGEConfig, task_horizon: int, action_box) -> None:
        self.config, self.box = config, action_box
        self.horizon = min(config.imagine_horizon or task_horizon, task_horizon)
        """H of the fictitious trajectories: the task's horizon unless the config cuts it."""
        self.whole = self.horizon >= task_horizon and config.imagine_start == "initial"
        """Algorithm 2's imagination: whole trajectories from initial states."""
        self.segments = math.ceil(task_horizon / self.horizon)
        """Imagined trajectories per one of eq. 16's: ceil(T / H) segments of H steps when the
        horizon is cut (as many imagined steps), 1 in Algorithm 2."""
        self.start = (
            VisitedStarts(config.start_window)
            if config.imagine_start == "visited"
            else InitialStarts()
        )

    def starts(self, real: list[Trajectory], dataset):
        """(start states, their predecessors or None) of line 9's rollouts."""
        return self.start.starts(real, dataset, self.box)

    def real_return(self, real: list[Trajectory], dataset, H: int | None = None) -> float:
        """Eq. 16's R, the real mean return the imagined one is compared with: over the same
        starts and the same horizon H as the imagined trajectories."""
        return self.start.real_return(real, dataset, H or self.horizon, self.whole, self.box)

    def count(self, n_k: int, n_fict_k: int) -> int:
        """Imagined rollouts of up to H steps: Algorithm 2's ñ_k (times the multiplier, capped;
        times the segments of a cut horizon), or with ``imagined_steps`` S the model's share
        ñ_k / N_r of S steps, in rollouts of H."""
        cfg = self.config
        if cfg.imagined_steps is not None:
            return max(1, math.ceil(n_fict_k / cfg.n_r * cfg.imagined_steps / self.horizon))
        n_fict = n_imagined(n_k, n_fict_k, cfg.fict_multiplier, cfg.fict_per_real_max)
        return n_fict * self.segments

    def scale(self, dataset, H: int | None = None) -> float:
        """The ``scale`` of :func:`return_ratio` that ``ratio_scale`` names: 0 (eq. 16 as
        printed) for 'none'; for 'real_std' the std over D of the real returns R averages."""
        read = RATIO_SCALES[self.config.ratio_scale]
        return 0.0 if read is None else read(self.start.returns_over_d(dataset, H or self.horizon))


@dataclass
class MBPGEConfig:
    """MBPGE settings; defaults are the paper's Table 1."""

    n_r: int = setting(15, positive_int)
    """N_r: trajectories per PPO update (real + fictitious)."""
    n_min: int = setting(1, positive_int)
    """n_min: minimum real trajectories per update (eq. 17)."""
    alpha: float = setting(1.0, unit_interval)
    """alpha in [0, 1]: cap on the fictitious share (eq. 16); the paper uses 0.8 for Walker2d."""
    deterministic_model: bool = setting(False, boolean)
    """True: MBPGE-Deterministic, imagined next state = the ensemble mean (paper's ablation)."""
    member_rollouts: bool = setting(False, boolean)
    """Beyond the paper (PETS's TS-inf, Chua et al. 2018), with ``deterministic_model``: each
    imagined trajectory follows one member of the ensemble for its whole length, the K members
    taking equal shares (ceil(n / K) each), instead of the members' mean; false: Algorithm 2's
    propagation. In full: docs/switches.md."""
    state_bound_factor: float = setting(10.0, positive)
    """Imagined trajectories leaving |s| <= factor * (max |s| seen in D) + 1 are dropped as
    diverged (counted in the log)."""
    imagine_horizon: int | None = setting(None, optional(positive_int))
    """Beyond the paper: imagined trajectories stop after H steps, V bootstraps the cut; None:
    the task's horizon T (Algorithm 2). In full: docs/switches.md."""
    imagine_start: str = setting("initial", one_of(*IMAGINE_STARTS))
    """Where imagination starts: 'initial', D's initial states (Algorithm 2); 'visited' (beyond
    the paper), this iteration's real states. In full: docs/switches.md."""
    start_window: int | None = setting(
        None, optional(step_count), "an integer from 1 to 1e+12 (real steps), or null"
    )
    """Beyond the paper, with ``imagine_start='visited'``: branch from the states of the newest
    real trajectories in D holding at least this many steps (a window over D), not only this
    iteration's; null: this iteration's. In full: docs/switches.md."""
    ratio_scale: str = setting("none", one_of(*RATIO_SCALES))
    """How eq. 16 is read: 'none', as printed (Algorithm 2); 'real_std' (beyond the paper),
    defined near zero and across signs. In full: docs/switches.md."""
    fict_multiplier: int = setting(1, positive_int)
    """Beyond the paper: m imagined trajectories per slot of eq. 16's ñ (up to
    ``fict_per_real_max``); 1: Algorithm 2. In full: docs/switches.md."""
    fict_per_real_max: float | None = setting(
        None, optional(positive), "a number > 0, or null (no cap)"
    )
    """Beyond the paper: ``fict_multiplier`` adds imagined trajectories up to this many per real
    one, never below ñ (:func:`n_imagined`); None: no cap. In full: docs/switches.md."""
    imagined_steps: int | None = setting(None, optional(positive_int))
    """Beyond the paper: the imagined batch holds ceil(ñ_k / N_r x S / H) trajectories of up to
    H steps, sized by S imagined steps instead of by eq. 16's ñ_k alone; eq. 16-17 still set
    ñ_k / N_r, the model's share; null: Algorithm 2's ñ_k. In full: docs/switches.md."""
    real_steps_min: int | None = setting(
        None, optional(step_count), "an integer from 1 to 1e+12 (real steps), or null"
    )
    """Beyond the paper: line 7 collects eq. 17's n_k real trajectories and more, whole, until
    the iteration holds at least this many real steps (PPO's T_min), so that short episodes do
    not multiply the iterations (a refit and an update each); null: n_k trajectories
    (Algorithm 2). In full: docs/switches.md."""
    updates_per_iteration: int = setting(1, positive_int)
    """Beyond the paper: PPO updates per real collection, the first on U (real + imagined), each
    further one on a fresh imagined batch of the same size; 1: Algorithm 2, line 12."""
    updates_per_1k_real: float | None = setting(None, optional(positive))
    """Beyond the paper: PPO updates per 1000 real steps collected instead of per collection:
    an iteration makes max(1, round(u x its real steps / 1000)) updates, the further ones on
    fresh imagined batches; null: ``updates_per_iteration``. In full: docs/switches.md."""
    model_refit_every: int | None = setting(
        None, optional(step_count), "an integer from 1 to 1e+12 (real steps), or null"
    )
    """Beyond the paper: refit the model (warm start) only once this many real steps have come
    since its last fit; null: every iteration (Algorithm 2, line 8)."""
    imagine_cut_quantile: float | None = setting(None, optional(open_unit_interval))
    """Beyond the paper (MACURA's idea): an imagined trajectory is cut, V bootstrapping it, at
    the first step where the ensemble's disagreement passes this quantile of its disagreement
    on D's real transitions; null: no cut. In full: docs/switches.md."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """PPO settings of the update (Table 1: lambda 0.95, gamma 0.99, M 64, eps 0.2, Adam 3e-4);
    ``t_min`` is unused (MBPGE's batch is N_r trajectories)."""
    model: DynamicsConfig = field(default_factory=lambda: DynamicsConfig(max_steps=100))
    """Dynamics model (anchored ensemble, K = 5, noise_var 1e-5; warm-started refits capped at
    ``max_steps`` gradient steps)."""


PLUS_SETTINGS: dict[str, Any] = {
    "deterministic_model": True,  # imagined next state = the ensemble mean (the paper's ablation)
    "ratio_scale": "real_std",  # eq. 16 defined where returns are near zero or of both signs
}
"""``--algo mbpge-plus`` (beyond the paper): MBPGE with these switches, every other
setting MBPGE's. Why each, and what it does: docs/results.md (mbpge-plus)."""

PLUS_FM_SETTINGS: dict[str, Any] = {
    **PLUS_SETTINGS,
    "fict_multiplier": 4,  # 4 imagined trajectories per slot of eq. 16's ñ ...
    "fict_per_real_max": 14,  # ... but never more than 14 per real one (nor fewer than ñ)
}
"""``--algo mbpge-plus-fm4-cap14`` (beyond the paper): ``mbpge-plus`` with more imagined
trajectories where eq. 16 gives few, capped so that the policy cannot exploit the model. Why,
and what it did: docs/switches.md, docs/results.md."""

PLUS_NR5_SETTINGS: dict[str, Any] = {**PLUS_SETTINGS, "n_r": 5}
"""``--algo mbpge-plus-nr5`` (beyond the paper): ``mbpge-plus`` with N_r = 5, for long
episodes, where eq. 16-17's whole trajectories buy few updates per real step. Why, and what it
did: docs/switches.md, docs/results.md (standard benchmarks)."""

BRANCHED_SETTINGS: dict[str, Any] = {
    **PLUS_NR5_SETTINGS,
    "imagine_start": "visited",  # imagined rollouts branch from states of D ...
    "imagine_horizon": 100,  # ... for at most 100 model steps, V bootstrapping the cut
    "updates_per_1k_real": 2,  # policy updates scale with real steps, not with collections
}
"""``--algo mbpge-plus-branched`` (beyond the paper): ``mbpge-plus-nr5`` learning more from its
model at long episodes: the form issue 39's screens chose, by a rule written before the last
screen's 50k returns, and the one its confirmation runs (results/beyond/model_use/README.md)."""

WIDE_SETTINGS: dict[str, Any] = {
    **BRANCHED_SETTINGS,
    "updates_per_1k_real": 0.5,  # a fixed gradient budget: 0.5 updates per 1000 real steps ...
    "real_steps_min": 2000,  # ... of iterations of at least 2000 real steps ...
    "start_window": 20000,  # ... branched from the newest 20k real steps of D ...
    "imagined_steps": 64000,  # ... on a fresh imagined batch of ñ / N_r x 64k steps each
    "ppo": {
        **{k: v for k, v in LONG_EPISODE_PPO.items() if k != "t_min"},  # PPO's base; no T_min
        "n_minibatches": 32,  # 10 epochs x 32 minibatches: 160 gradient steps per 1000 real
    },
}
"""``--algo mbpge-plus-wide`` (beyond the paper): ``mbpge-plus-branched`` on PPO's
long-episode base, its imagined data spent on larger minibatches at a fixed gradient budget,
not on more steps: the form issue 50's imagined-batch screen chose by a rule written before its
returns (results/beyond/imagined_batch/README.md)."""

VARIANTS: dict[str, dict[str, Any]] = {
    "mbpge": {},  # Algorithm 2
    "mbpge-det": {"deterministic_model": True},  # the paper's MBPGE-Deterministic
    "mbpge-plus": PLUS_SETTINGS,  # beyond the paper
    "mbpge-plus-fm4-cap14": PLUS_FM_SETTINGS,  # beyond the paper
    "mbpge-plus-nr5": PLUS_NR5_SETTINGS,  # beyond the paper: for long episodes
    "mbpge-plus-branched": BRANCHED_SETTINGS,  # beyond the paper: issue 39's chosen form
    "mbpge-plus-wide": WIDE_SETTINGS,  # beyond the paper: issue 50's chosen form
}
"""The named forms of MBPGE: each is Algorithm 2's config with these values laid over it
(``MBPGE(task, variant=name)``, ``mbpge train --algo name``)."""

PHASES = ("collect", "model_fit", "imagine", "update")
"""The timed phases of an iteration, in order (``time_<phase>_s`` in the log)."""

PAPER_ALPHA = {"Walker2d": 0.8}
"""Per-task alpha of the paper's Table 1 (tasks not listed: 1)."""


def return_ratio(r_real: float, r_fict: float, scale: float = 0.0) -> float:
    """``min(|R/R~|, |R~/R|)`` of eq. 16 (read as the paper intends), with its edge cases defined:

    * both returns zero: the model agrees exactly, ratio 1;
    * exactly one return zero: ratio 0 (``min(0, inf)``);
    * opposite signs: ratio 0. The absolute values let negative returns (costs) compare, but a
      model that predicts a gain where the simulator shows a loss (or vice versa) is not to be
      trusted however close the magnitudes are;
    * a non-finite return (NaN or inf, e.g. diverged imagination): ratio 0.
    The result always lies in [0, 1].

    ``scale > 0`` (beyond the paper): ``max(0, 1 - |R - R~| / max(|R|, |R~|, scale))``, which
    is ``min(|R/R~|, |R~/R|)`` for same-signed returns of magnitude >= ``scale`` and stays
    informative for returns near zero or of opposite signs.
    """
    if not (math.isfinite(r_real) and math.isfinite(r_fict)):
        return 0.0
    if r_real == 0.0 and r_fict == 0.0:
        return 1.0
    if scale > 0:
        return max(0.0, 1.0 - abs(r_real - r_fict) / max(abs(r_real), abs(r_fict), scale))
    if r_real == 0.0 or r_fict == 0.0 or (r_real > 0) != (r_fict > 0):
        return 0.0
    a, b = abs(r_real), abs(r_fict)
    return min(a / b, b / a)


def round_half_up(x: float) -> int:
    """Integer rounding used for ñ: halves round up (7.5 -> 8), deterministic across platforms."""
    return int(math.floor(x + 0.5))


def schedule(
    r_real: float, r_fict: float, alpha: float, n_r: int, n_min: int, scale: float = 0.0
) -> tuple[int, int]:
    """(n_{k+1}, ñ_{k+1}) from this iteration's mean real and fictitious returns (``scale``:
    see :func:`return_ratio`).

    eq. 16: ``ñ = max(round(min(|R/R~|, |R~/R|) * alpha * N_r), 1)``;
    eq. 17: ``n = max(N_r - ñ, n_min)``.
    """
    n_fict = max(round_half_up(return_ratio(r_real, r_fict, scale) * alpha * n_r), 1)  # eq. 16
    n_real = max(n_r - n_fict, n_min)  # eq. 17
    return n_real, n_fict


def n_imagined(n_real: int, n_fict: int, multiplier: int, per_real_max: float | None) -> int:
    """Fictitious trajectories in U_PPO: ``multiplier * ñ``, capped at ``floor(per_real_max *
    n)`` when a cap is given, but never fewer than eq. 16's ñ (Algorithm 2: ñ)."""
    m_n = multiplier * n_fict
    if per_real_max is None:
        return m_n
    return max(n_fict, min(m_n, math.floor(per_real_max * n_real)))


def mean_return(
    trajectories: list[Trajectory] | TrajectoryBatch, steps: int | None = None
) -> float:
    """Mean undiscounted return ``R(tau)`` of eq. 16 (NaN for no trajectory); with ``steps``,
    of each trajectory's first ``steps`` rewards (real lists only)."""
    if isinstance(trajectories, TrajectoryBatch):
        if trajectories.n_trajectories == 0:
            return float("nan")
        return float(trajectories.returns().mean())  # float64 sums
    if not trajectories:
        return float("nan")
    if steps is None:
        return float(np.mean([t.total_return for t in trajectories]))
    return float(np.mean([float(t.rewards[:steps].sum()) for t in trajectories]))


def segment_returns(rewards: list[np.ndarray], H: int) -> np.ndarray:
    """Real return of the H steps from every t >= 1 of each reward sequence (cut at its end)."""
    out = []
    for r in rewards:
        c = np.concatenate([[0.0], np.cumsum(r, dtype=np.float64)])
        ts = np.arange(1, len(r))
        out.append(c[np.minimum(ts + H, len(r))] - c[ts])
    return np.concatenate(out) if out else np.zeros(0)


class PhaseTimer:
    """Seconds of an iteration's phases, one :meth:`lap` at the end of each
    (``time_<phase>_s`` in the log, :data:`PHASES`)."""

    def __init__(self) -> None:
        self.last, self.times = time.perf_counter(), {}

    def lap(self, phase: str) -> None:
        now = time.perf_counter()
        self.times[f"time_{phase}_s"], self.last = now - self.last, now


@dataclass
class Iteration:
    """What one iteration of Algorithm 2 made, as :meth:`MBPGE.iterate` fills it in."""

    n_k: int
    n_fict_k: int
    real: list[Trajectory] = field(default_factory=list)
    n_real_steps: int = 0
    learned: dict[str, float] = field(default_factory=dict)
    """The model's fit statistics, then the PPO update's."""
    r_real: float = float("nan")
    fict: TrajectoryBatch | None = None
    info: Any = None
    r_fict: float = float("nan")
    ratio: float = 0.0
    n_updates: int = 1


@register_algorithm
class MBPGE(ModelBasedAlgorithm):
    """Algorithm 2. ``learn(total_steps)`` counts real steps only."""

    name = "mbpge"
    config_cls = MBPGEConfig
    variants = VARIANTS

    @classmethod
    def task_settings(cls, task: str | None) -> dict[str, Any]:
        """Table 1: alpha = 0.8 on Walker2d, 1 elsewhere."""
        return {"alpha": PAPER_ALPHA.get(task or "", 1.0)}

    @classmethod
    def paper_settings(cls, task: str | None) -> dict[str, Any]:
        """Table 1 and Appendix A.2: the PPO update's settings, the paper's model, alpha."""
        return {
            "n_r": 15,
            "n_min": 1,
            "deterministic_model": False,
            "ppo": {**PAPER_POLICY, **PAPER_PPO},
            "model": dict(PAPER_MODEL),
            **cls.task_settings(task),
        }

    @classmethod
    def validate_config(cls, config: MBPGEConfig) -> None:
        check_config(config)
        if config.n_min > config.n_r:
            raise ConfigError(
                f"MBPGEConfig.n_min = {config.n_min} is invalid; allowed: an integer in "
                f"[1, n_r = {config.n_r}]"
            )
        check_ppo(config.ppo)
        check_config(config.model)
        for key, value, off in (
            ("imagine_horizon", config.imagine_horizon, None),
            ("imagine_cut_quantile", config.imagine_cut_quantile, None),
        ):
            if value != off and not config.ppo.bootstrap_at_horizon:
                raise ConfigError(
                    f"MBPGEConfig.{key} = {value!r} needs ppo.bootstrap_at_horizon = true (V "
                    f"must bootstrap the cut); allowed: {off!r}, or set "
                    "ppo.bootstrap_at_horizon=true"
                )
        if config.member_rollouts and not config.deterministic_model:
            raise ConfigError(
                "MBPGEConfig.member_rollouts steps each member's mean (there is no per-member "
                "draw); allowed with deterministic_model = true only (set "
                "deterministic_model=true)"
            )
        if config.start_window is not None and config.imagine_start != "visited":
            raise ConfigError(
                "MBPGEConfig.start_window sets where branched rollouts start; allowed with "
                "imagine_start = 'visited' only (set imagine_start=visited)"
            )
        if config.updates_per_1k_real is not None and config.updates_per_iteration != 1:
            raise ConfigError(
                "MBPGEConfig.updates_per_1k_real sets the updates per iteration itself; allowed "
                "with it: updates_per_iteration = 1"
            )
        if config.imagined_steps is not None and (
            config.fict_multiplier != 1 or config.fict_per_real_max is not None
        ):
            raise ConfigError(
                "MBPGEConfig.imagined_steps sizes the imagined batch itself; allowed with it: "
                "fict_multiplier = 1 and fict_per_real_max = null"
            )

    def policy_config(self) -> PPOConfig:
        return self.config.ppo

    def setup(self) -> None:
        cfg = self.config
        self.learner = PPOLearner(self.policy, self.value, cfg.ppo, self.torch_gen, self.device)
        self.setup_model(cfg.model)
        box = (self.task.action_low, self.task.action_high)
        self.enrichment = Enrichment(cfg, self.task.horizon, box)
        self.n_real, self.n_fict = cfg.n_r, 1  # Algorithm 2, lines 3-4: n_0 = N_r, ñ_0 = 1
        self.steps_since_fit = 0  # real steps since the model's last fit (model_refit_every)

    def iterate(self) -> dict[str, float]:
        cfg, enrich, clock = self.config, self.enrichment, PhaseTimer()
        it = Iteration(n_k=self.n_real, n_fict_k=self.n_fict)
        # line 7: collect n_k real trajectories into U and D (beyond the paper: and at least
        # real_steps_min real steps, where set)
        it.real = collect_real(
            self.env, self.policy, self.np_rng, it.n_k, min_steps=cfg.real_steps_min
        )
        it.n_real_steps = self.add_real(it.real)
        clock.lap("collect")
        # line 8: train the anchored ensemble on D (warm start)
        it.learned = self.refit_model(it.n_real_steps)
        clock.lap("model_fit")
        # line 9: imagine ñ_k trajectories with the current policy into U (from where, how many
        # and how long: the enrichment; Algorithm 2: ñ_k whole ones from initial states)
        starts, prev = enrich.starts(it.real, self.dataset)
        n_rollouts, H = enrich.count(it.n_k, it.n_fict_k), enrich.horizon
        engine = self.imagination()
        it.fict, it.info = self.imagine(engine, starts, n_rollouts, H, prev)
        clock.lap("imagine")
        # lines 10-11: eq. 16 and eq. 17 from this iteration's mean returns, the real R over
        # the imagined trajectories' starts and horizon
        it.r_real, it.r_fict = enrich.real_return(it.real, self.dataset), mean_return(it.fict)
        r_real, r_fict, scale = it.r_real, it.r_fict, enrich.scale(self.dataset)
        it.ratio = return_ratio(r_real, r_fict, scale)
        self.n_real, self.n_fict = schedule(r_real, r_fict, cfg.alpha, cfg.n_r, cfg.n_min, scale)
        # line 12: the PPO update on U = real + fictitious (norm_reward, beyond the paper:
        # the real trajectories update the return statistics first; a no-op in Algorithm 2)
        self.learner.observe_real(it.real)
        real_batch = TrajectoryBatch.from_trajectories(it.real, self.device)
        U = TrajectoryBatch.cat([real_batch, it.fict])
        it.n_updates = self.n_updates(it.n_real_steps)
        more = lambda: self.imagine(engine, starts, n_rollouts, H, prev)[0]  # noqa: E731
        it.learned = {**it.learned, **self.update(U, it.n_updates, more)}
        self.observe_real(it.real)
        clock.lap("update")
        return self.log_row(it, clock.times)

    def log_row(self, it: Iteration, times: dict[str, float]) -> dict[str, float]:
        """The iteration's row of ``progress.csv``: the schedule, eq. 16's returns and ratio,
        the model's and the update's statistics, the phases' seconds."""
        real, fict = it.real, it.fict
        # what eq. 16 compared, where it is not the real trajectories' whole return
        compared = {} if self.enrichment.whole else {"return_real_compared": it.r_real}
        return {
            "n_real_k": it.n_k,
            "n_fict_k": it.n_fict_k,
            "n_fict_used": fict.n_trajectories,
            "n_fict_diverged": it.info.n_diverged,
            "n_real_next": self.n_real,
            "n_fict_next": self.n_fict,
            "return_real_mean": mean_return(real),
            **compared,
            "return_fict_mean": it.r_fict,
            "return_ratio": it.ratio,
            "real_steps_iter": it.n_real_steps,
            "fict_steps_iter": fict.n_steps,
            "upscale": self.total_steps / max(self.real_steps, 1),
            **{k: x for k, x in return_stats(real, "real").items() if k != "return_real_mean"},
            **it.learned,
            **times,
            **self.form_stats(it),
        }

    def update(self, U: TrajectoryBatch, n_updates: int, more) -> dict[str, float]:
        """Line 12: one PPO update on U (Algorithm 2); beyond the paper, ``n_updates - 1``
        more, each on a fresh imagined batch ``more()`` of line 9's size (none where it is
        empty). Returns the last update's statistics."""
        self.total_steps += U.n_steps
        stats = self.learner.update(U)
        for _ in range(n_updates - 1):
            batch = more()
            if batch.n_trajectories:
                self.total_steps += batch.n_steps
                stats = self.learner.update(batch)
        return stats

    def n_updates(self, n_real_steps: int) -> int:
        """PPO updates this iteration: ``updates_per_iteration``, or with ``updates_per_1k_real``
        u, max(1, round(u x the iteration's real steps / 1000)) (halves up)."""
        u = self.config.updates_per_1k_real
        if u is None:
            return self.config.updates_per_iteration
        return max(1, round_half_up(u * n_real_steps / 1000))

    def form_stats(self, it: Iteration) -> dict[str, float]:
        """The log columns of the forms beyond the paper that are on (none in Algorithm 2)."""
        cfg, out, info, learned = self.config, {}, it.info, it.learned
        if cfg.imagine_cut_quantile is not None:
            out.update(fict_diverged_step=info.diverged_step, fict_diverged_dim=info.diverged_dim)
        if cfg.model_refit_every is not None:
            out["model_refit"] = learned["model_refit"]
        if cfg.updates_per_1k_real is not None:
            out["ppo_updates"] = it.n_updates
        return out

    def refit_model(self, n_real_steps: int) -> dict[str, float]:
        """Line 8: fit the ensemble on D (warm start); with ``model_refit_every`` only once that
        many real steps have come since the last fit (the last fit's statistics otherwise)."""
        every = self.config.model_refit_every
        if every is None:
            return self.model.fit(self.dataset)
        self.steps_since_fit += n_real_steps
        if self.model.trained and self.steps_since_fit < every:
            return {**self.model.last_fit, "model_refit": 0}
        self.steps_since_fit = 0
        return {**self.model.fit(self.dataset), "model_refit": 1}

    def imagine(self, engine: Imagination, starts, n: int, H: int, prev):
        """Line 9's rollouts of up to H steps with the current policy: n on the ensemble, or
        with ``member_rollouts`` ceil(n / K) on each of its K members."""
        if not self.config.member_rollouts:
            return engine.rollout(self.policy, starts, n, H, start_prev=prev)
        K = self.config.model.ensemble_size
        members = list(range(K))
        return engine.rollout(self.policy, starts, -(-n // K), H, start_prev=prev, members=members)

    def imagination(self) -> Imagination:
        """This iteration's imagination engine: the ensemble's predictive Gaussian sampled
        (Algorithm 2), its mean (``deterministic_model``) or each member's own
        (``member_rollouts``), within the state bound (and the disagreement cut where
        ``imagine_cut_quantile`` is set)."""
        cfg = self.config
        mode = (
            "per_member" if cfg.member_rollouts else "mean" if cfg.deterministic_model else "sample"
        )
        bound = self.state_bound()
        cut = self.cut_threshold()
        return Imagination(self.model, self.task, self.device_gen, mode, bound, cut=cut)

    def cut_threshold(self) -> float | None:
        """``imagine_cut_quantile`` of the ensemble's disagreement on D's real transitions (None
        without the switch, or before D holds a second-order transition)."""
        q = self.config.imagine_cut_quantile
        if q is None:
            return None
        real = self.model.real_disagreement(self.dataset)
        return float(torch.quantile(real, q)) if real.numel() else None

    # --- persistence --------------------------------------------------------------------------
    def extra_state(self) -> dict[str, Any]:
        return {
            "ppo": self.learner.state_dict(),
            **self.model_state(),
            "schedule": {"n_real": self.n_real, "n_fict": self.n_fict},
            "steps_since_fit": self.steps_since_fit,
        }

    def load_extra_state(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["ppo"])
        self.load_model_state(state)
        self.n_real = int(state["schedule"]["n_real"])
        self.n_fict = int(state["schedule"]["n_fict"])
        self.steps_since_fit = int(state.get("steps_since_fit", 0))  # older checkpoints: 0
