"""What every algorithm shares: construction, the learn loop, predict/evaluate, save/load.

The user API follows Stable-Baselines3: ``Algo(task, config, seed).learn(total_steps)``,
``predict(obs)``, ``evaluate(n_episodes)``, ``save(path)`` / ``Algo.load(path)``.
``total_steps`` always counts real (simulator) steps.
"""

from __future__ import annotations

import copy
import dataclasses
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch

from mbpge.callbacks import ProgressBar
from mbpge.checkpoint import (
    CHECKPOINT_FORMAT,
    CheckpointError,
    atomic_torch_save,
    load_checkpoint,
    rng_state,
    set_rng_state,
)
from mbpge.collect import collect_real, run_episode
from mbpge.config import (
    ConfigError,
    as_int,
    boolean,
    check_flag,
    check_sections,
    config_from_dict,
    deep_update,
    layer_sizes,
    non_negative_int,
    one_of,
    positive,
    positive_int,
    real_array,
    require,
    seed_value,
    setting,
    unit_interval,
)
from mbpge.data import Trajectory
from mbpge.errors import NonFiniteError
from mbpge.nets import GaussianPolicy, ObsNorm, ValueNet
from mbpge.tasks import Task, make_task
from mbpge.tasks.base import check_profile


@dataclasses.dataclass
class PolicyConfig:
    """Fields every policy-gradient config shares: returns, advantages and the networks."""

    gamma: float = setting(0.99, unit_interval)
    """Discount factor."""
    gae_lambda: float = setting(0.95, unit_interval)
    """lambda of GAE."""
    hidden: tuple[int, ...] = setting((128, 128), layer_sizes)
    """Hidden layers of the policy mean and the value net (2 x 128 tanh, Appendix A.2)."""
    init_std: float = setting(1.0, positive)
    """Initial standard deviation of the Gaussian policy (Appendix A.2: 1)."""
    init: str = setting("xavier", one_of("xavier", "orthogonal"))
    """Weight init of policy and value nets: 'xavier' (Appendix A.2) or 'orthogonal' (SB3's)."""
    policy_output_scale: float = setting(0.01, positive)
    """Factor on the Xavier init of the policy mean's last layer (1.0: plain Xavier, Appendix A.2;
    0.01 follows Andrychowicz et al. 2021, 'What matters in on-policy RL', sec. 3.2)."""
    bootstrap_at_horizon: bool = setting(True, boolean)
    """True: a trajectory cut by the horizon T adds V(s_T) to its returns (the
    infinite-horizon view of GAE; SB3's). False: the paper's finite-horizon return (eq. 2),
    rewards after T count as 0."""
    obs_norm: bool = setting(False, boolean)
    """Beyond the paper: the policy and value nets see observations standardised by the running
    mean and variance of every real observation so far, clipped to +-10 (SB3's VecNormalize of
    observations, as rl-baselines3-zoo's MuJoCo entries use), updated after each iteration's
    update; False: raw observations (the paper). In full: docs/switches.md."""


PAPER_POLICY: dict[str, Any] = {
    "gamma": 0.99,  # Tables 1-2
    "gae_lambda": 0.95,  # Tables 1-2
    "hidden": (128, 128),  # Appendix A.2: 2 tanh layers of 128
    "init": "xavier",  # Appendix A.2
    "policy_output_scale": 1.0,  # plain Xavier, no down-scaled last layer
    "init_std": 1.0,  # Appendix A.2: sigma_i = 1
    "bootstrap_at_horizon": False,  # the finite-horizon return, eq. 2
}
"""What the paper states for every algorithm's policy, value and returns (the 'paper' profile)."""


class Algorithm:
    """Base class: owns the task, the env, the policy, the value net and all randomness.

    ``profile`` picks the defaults: 'default' (this project's measured choices) or 'paper'
    (every setting the paper states, :meth:`paper_settings`); a task given by name is built in
    that profile's variant (the paper's Swimmer and Ant observe x but not y). An explicit
    ``config`` is used as given.

    Randomness is explicit: ``np_rng`` (actions in the simulator), ``torch_gen`` (network
    initialisation, minibatch order; a CPU generator), ``device_gen`` (imagined actions and next
    states, on ``device``; the same object as ``torch_gen`` on the CPU) and the env's own seeded
    generator.
    """

    name: ClassVar[str] = "algorithm"
    config_cls: ClassVar[type]
    variants: ClassVar[dict[str, dict[str, Any]]] = {}
    """Named forms of the algorithm: config values laid over its defaults (``variant=``)."""

    def __init__(
        self,
        task: Task | str,
        config: Any = None,
        seed: int = 0,
        device: str | torch.device = "cpu",
        profile: str = "default",
        variant: str | None = None,
    ) -> None:
        self.profile = check_profile(profile)
        self.task, config = self._task_and_config(task, config, profile, variant)
        self.device = torch.device(device)
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise ConfigError("device='cuda' was asked for but torch.cuda.is_available() is False")
        # a private copy with every value this task and device decide resolved in it: the
        # config a run records is the one it runs with
        self.config = self.resolve_config(
            self.default_config(self.task.name, profile, self.task.horizon)
            if config is None
            else config,
            self.task,
            self.device,
        )
        self.seed = require(as_int(seed), seed_value, "seed")
        self.np_rng = np.random.default_rng(self.seed)
        self.torch_gen = torch.Generator().manual_seed(self.seed)
        # draws made on the device (imagined actions and next states) need a generator there;
        # on the CPU it is the same generator, so CPU runs keep one random stream
        self.device_gen = (
            self.torch_gen
            if self.device.type == "cpu"
            else torch.Generator(self.device).manual_seed(self.seed)
        )
        self.env = self.task.make_env(seed=self.seed)
        net = self.policy_config()
        hidden = tuple(net.hidden)
        norm = ObsNorm(self.task.obs_dim) if net.obs_norm else None
        self.policy = GaussianPolicy(
            self.task.obs_dim,
            self.task.act_dim,
            hidden,
            net.init_std,
            self.torch_gen,
            output_scale=net.policy_output_scale,
            init=net.init,
            obs_norm=norm,
        ).to(self.device)
        self.value = ValueNet(self.task.obs_dim, hidden, self.torch_gen, net.init, norm)
        self.value.to(self.device)
        self.real_steps = 0
        self.total_steps = 0  # real + fictitious samples used in updates
        self.iteration = 0
        self.history: list[dict[str, float]] = []
        self.setup()

    @classmethod
    def _task_and_config(cls, task: Task | str, config: Any, profile: str, variant: str | None):
        """The :class:`Task` (built by name in ``profile``) and the config asked for: ``config``,
        or the named ``variant``'s (never both), or None for the defaults."""
        if variant is not None:
            if config is not None:
                raise ConfigError(
                    "give a config or a variant, not both (the variant's config: "
                    f"{cls.__name__}.variant_config({variant!r}, task, profile))"
                )
        if isinstance(task, str):
            task = make_task(task, profile=profile)
        if not isinstance(task, Task):
            raise ConfigError(
                f"task must be a task name (e.g. 'Hopper') or a Task from make_task, "
                f"got {type(task).__name__} {task!r}"
            )
        if variant is not None:
            config = cls.variant_config(variant, task.name, profile, task.horizon)
        return task, config

    # --- hooks for subclasses ---------------------------------------------------------------
    def policy_config(self) -> PolicyConfig:
        """The section of the config that sets the policy and value nets (MBPGE nests it)."""
        return self.config

    @classmethod
    def default_config(
        cls, task: str | None = None, profile: str = "default", horizon: int | None = None
    ) -> Any:
        """The config ``task`` starts from in ``profile`` at episodes of ``horizon`` steps:
        the config class's defaults, the per-task settings of the paper (:meth:`task_settings`,
        e.g. MBPGE's alpha 0.8 on Walker2d; in both profiles), in the default profile the
        settings this project measured for that episode length (:meth:`horizon_settings`, e.g.
        PPO's long-episode base at Gymnasium's 1000 steps; None: none), and with
        ``profile='paper'`` every other setting the paper states (:meth:`paper_settings`).
        Python and CLI both start here."""
        check_profile(profile)
        values = deep_update(dataclasses.asdict(cls.config_cls()), cls.task_settings(task))
        if profile == "default":
            values = deep_update(values, cls.horizon_settings(horizon))
        if profile == "paper":
            values = deep_update(values, cls.paper_settings(task))
        return config_from_dict(cls.config_cls, values)

    @classmethod
    def variant_config(
        cls,
        variant: str,
        task: str | None = None,
        profile: str = "default",
        horizon: int | None = None,
    ):
        """The config of a named variant (:attr:`variants`): :meth:`default_config` with the
        variant's values laid over it, as ``mbpge train --algo VARIANT`` builds it."""
        if variant not in cls.variants:
            allowed = ", ".join(cls.variants) or "none"
            raise ConfigError(f"{cls.__name__} has no variant {variant!r}; allowed: {allowed}")
        values = dataclasses.asdict(cls.default_config(task, profile, horizon))
        return config_from_dict(cls.config_cls, deep_update(values, cls.variants[variant]))

    @classmethod
    def horizon_settings(cls, horizon: int | None) -> dict[str, Any]:
        """Values the default profile lays over the defaults for episodes of ``horizon`` steps
        (nested dict; None: the horizon is not known, no values)."""
        return {}

    @classmethod
    def task_settings(cls, task: str | None) -> dict[str, Any]:
        """Per-task values from the paper's tables, used in every profile (nested dict)."""
        return {}

    @classmethod
    def paper_settings(cls, task: str | None) -> dict[str, Any]:
        """Every setting the paper states for this algorithm (nested dict over the config)."""
        return dict(PAPER_POLICY)

    @classmethod
    def validate_config(cls, config: Any) -> None:
        """Raise :class:`ConfigError` before any work if ``config`` is invalid."""

    @classmethod
    def resolve_config(
        cls, config: Any, task: Task | None = None, device: str | torch.device | None = "cpu"
    ) -> Any:
        """A validated copy of ``config`` with every value that the task or the hardware decides
        made explicit (``model.bf16='auto'``, the learned heads a task without functions needs,
        the model's layer sizes): the config a run of ``task`` on ``device`` runs and records.
        The one resolution: ``__init__``, the CLI (``mbpge config``, ``train``) and the
        launchers all call it. Resolving a resolved config changes nothing."""
        if not isinstance(config, cls.config_cls):
            raise ConfigError(
                f"{cls.__name__} needs a {cls.config_cls.__name__}, got {type(config).__name__}"
            )
        check_sections(config)
        config = copy.deepcopy(config)
        cls.validate_config(config)
        cls.resolve_values(config, task, None if device is None else torch.device(device))
        return config

    @classmethod
    def resolve_values(cls, config: Any, task: Task | None, device: torch.device | None) -> None:
        """Fill in, in place, the values of a validated ``config`` that depend on ``task`` and
        ``device`` (None: only the values that do not)."""

    def setup(self) -> None:
        """Create optimisers and algorithm-specific state (after nets exist)."""

    def iterate(self) -> dict[str, float]:
        """One algorithm iteration; returns its statistics (must include real steps used)."""
        raise NotImplementedError

    def extra_state(self) -> dict[str, Any]:
        return {}

    def load_extra_state(self, state: dict[str, Any]) -> None:
        pass

    # --- the loop -----------------------------------------------------------------------------
    def learn(
        self,
        total_steps: int,
        callback: Callable[[Algorithm, dict[str, float]], bool | None] | None = None,
        progress: bool = False,
    ) -> Algorithm:
        """Iterate until ``real_steps >= total_steps`` (real simulator steps, cumulative over
        calls, so ``learn(N); learn(2N)`` trains N more). ``callback(algo, stats)`` runs after
        every iteration; returning ``False`` stops early."""
        total_steps = as_int(total_steps)
        require(total_steps, non_negative_int, "total_steps", "an integer >= 0")
        bar = ProgressBar(total_steps, self.real_steps) if progress else None
        try:
            while self.real_steps < total_steps:
                t0 = time.perf_counter()
                stats = self.iterate()
                self.check_finite(stats)  # before anything of the iteration is kept
                self.iteration += 1
                stats = {
                    "iteration": self.iteration,
                    "real_steps": self.real_steps,
                    "total_steps": self.total_steps,
                    **stats,
                    "time_iteration_s": time.perf_counter() - t0,
                }
                self.history.append(stats)
                if bar is not None:
                    bar(self, stats)
                if callback is not None and callback(self, stats) is False:
                    break
        finally:
            if bar is not None:
                bar.close()
        return self

    def observe_real(self, trajectories: list[Trajectory]) -> None:
        """Merge this iteration's real observations into the policy's :class:`ObsNorm` (when
        ``obs_norm`` is on; a no-op otherwise). Every algorithm calls it after its update."""
        norm = getattr(self.policy, "obs_norm", None)
        if norm is not None and trajectories:
            norm.update(np.concatenate([t.observations for t in trajectories]))

    def networks(self) -> dict[str, torch.nn.Module]:
        """Every network an iteration trains (model-based algorithms add their model)."""
        return {"policy": self.policy, "value": self.value}

    def check_finite(self, stats: dict[str, float]) -> None:
        """:class:`NonFiniteError` after an iteration whose losses, model error on held-out
        real data, or trained weights are NaN or inf (a non-finite loss or gradient shows in
        one of them), so the run stops before the iteration is logged or checkpointed."""
        for key, value in stats.items():
            checked = key.endswith("_loss") or (
                key.endswith("holdout_mse") and stats.get("model_n_holdout", 1) > 0
            )
            if checked and not np.isfinite(value):
                raise NonFiniteError(
                    f"iteration {self.iteration + 1} of {self.name} on {self.task.name}: {key} "
                    f"= {value}; the run stops, its last checkpoint is kept"
                )
        for net, module in self.networks().items():
            for name, p in module.named_parameters():
                if not bool(torch.isfinite(p).all()):
                    raise NonFiniteError(
                        f"iteration {self.iteration + 1} of {self.name} on {self.task.name} "
                        f"made {net} weights non-finite ({name}); the run stops, its last "
                        "checkpoint is kept"
                    )
        # what the next iteration needs of the weights, not only their finiteness: a finite
        # log std whose exp overflows (or underflows to 0) cannot sample an action
        std = self.policy.log_std.detach().exp()
        if not bool((torch.isfinite(std) & (std > 0)).all()):
            raise NonFiniteError(
                f"iteration {self.iteration + 1} of {self.name} on {self.task.name} made the "
                f"policy's std {std.tolist()} (log std {self.policy.log_std.detach().tolist()}) "
                "unusable: not finite or 0; the run stops, its last checkpoint is kept"
            )

    # --- acting -------------------------------------------------------------------------------
    def predict(self, obs: np.ndarray, deterministic: bool = True) -> np.ndarray:
        """Action(s) for ``obs`` of shape ``[obs_dim]`` or ``[B, obs_dim]``, clipped to the box."""
        check_flag(deterministic, "deterministic")
        obs = real_array(obs, "obs").astype(np.float64, copy=False)
        if obs.ndim == 0 or obs.shape[-1] != self.task.obs_dim:
            raise ValueError(f"obs must have shape [..., {self.task.obs_dim}], got {obs.shape}")
        bad = np.argwhere(~np.isfinite(obs))
        if len(bad):
            shown = ", ".join(str(tuple(int(i) for i in b)) for b in bad[:5])
            raise ValueError(
                f"obs has {len(bad)} non-finite entries (NaN or inf) at index {shown}"
                f"{' ...' if len(bad) > 5 else ''}; a policy needs finite observations"
            )
        pol = self.policy.numpy_snapshot()
        act = pol.mean(obs) if deterministic else pol.sample(obs, self.np_rng)[0]
        return np.clip(act, self.task.action_low, self.task.action_high)

    def evaluate(
        self, n_episodes: int = 10, seed: int | None = None, deterministic: bool = True
    ) -> dict[str, float]:
        """Mean and std of the undiscounted return over ``n_episodes`` fresh episodes, on a
        separate env (training randomness untouched)."""
        n_episodes = require(as_int(n_episodes), positive_int, "n_episodes")
        seed = None if seed is None else require(as_int(seed), seed_value, "seed")
        check_flag(deterministic, "deterministic")
        env = self.task.make_env(seed=self.seed + 1_000_003 if seed is None else seed)
        pol, rng = self.policy.numpy_snapshot(), np.random.default_rng(seed)
        episodes = [run_episode(env, pol, rng, deterministic) for _ in range(n_episodes)]
        env.close()
        # summed in step order, as the return accumulates
        returns = [sum(e.rewards.tolist(), 0.0) for e in episodes]
        lengths = [len(e) for e in episodes]
        return {
            "return_mean": float(np.mean(returns)),
            "return_std": float(np.std(returns)),
            "length_mean": float(np.mean(lengths)),
        }

    # --- persistence --------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        env_rng = self.env.unwrapped.np_random
        return {
            "format": CHECKPOINT_FORMAT,
            "algo": self.name,
            "task": self.task.name,
            "task_profile": self.task.profile,
            "horizon": self.task.horizon,
            "config": dataclasses.asdict(self.config),
            "seed": self.seed,
            "policy": self.policy.state_dict(),
            "value": self.value.state_dict(),
            "real_steps": self.real_steps,
            "total_steps": self.total_steps,
            "iteration": self.iteration,
            "history": self.history,
            "np_rng": rng_state(self.np_rng),
            "torch_gen": self.torch_gen.get_state(),
            "device_gen": (
                None if self.device_gen is self.torch_gen else self.device_gen.get_state()
            ),
            "env_rng": rng_state(env_rng),
            "env_action_rng": rng_state(self.env.action_space.np_random),
            "extra": self.extra_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.policy.load_state_dict(state["policy"])
        self.value.load_state_dict(state["value"])
        self.real_steps = int(state["real_steps"])
        self.total_steps = int(state["total_steps"])
        self.iteration = int(state["iteration"])
        self.history = list(state["history"])
        set_rng_state(self.np_rng, state["np_rng"])
        self.torch_gen.set_state(state["torch_gen"])
        if self.device_gen is not self.torch_gen and state.get("device_gen") is not None:
            self.device_gen.set_state(state["device_gen"])
        set_rng_state(self.env.unwrapped.np_random, state["env_rng"])
        set_rng_state(self.env.action_space.np_random, state["env_action_rng"])
        self.load_extra_state(state["extra"])

    def save(self, path: str | os.PathLike) -> None:
        """Everything needed to continue as if never stopped, written atomically to the file
        ``path`` (a folder there is a ValueError: nothing is written)."""
        if Path(path).is_dir():
            raise ValueError(f"{path} is a folder; save writes one file: give a file path, "
                             f"e.g. {Path(path) / 'agent.pt'}")  # fmt: skip
        atomic_torch_save(self.state_dict(), path)

    @classmethod
    def load(
        cls, path: str | os.PathLike, device: str | torch.device = "cpu", task: Task | None = None
    ) -> Algorithm:
        """The agent saved at ``path``. Its task is rebuilt by name, or is ``task`` when given
        (a task with your own reward or termination functions: ``make_task(id, reward_fn=...)``)."""
        return cls.from_state(load_checkpoint(path), device, task, source=str(path))

    @classmethod
    def from_state(
        cls,
        state: dict[str, Any],
        device: str | torch.device = "cpu",
        task: Task | None = None,
        source: str = "checkpoint",
    ) -> Algorithm:
        """The agent of a checkpoint's ``state`` (as :func:`load_checkpoint` returns it)."""
        if state["algo"] not in ALGORITHMS:
            raise CheckpointError(f"{source!r} holds an unknown algorithm {state['algo']!r}")
        if state["algo"] != cls.name and cls is not Algorithm:
            raise CheckpointError(f"{source!r} holds a {state['algo']!r} agent, not {cls.name!r}")
        klass = cls if cls is not Algorithm else ALGORITHMS[state["algo"]]
        config = config_from_dict(klass.config_cls, state["config"])
        if task is None:
            try:
                task = make_task(
                    state["task"],
                    horizon=int(state["horizon"]),
                    profile=state.get("task_profile", "default"),  # checkpoints before profiles
                )
            except (ValueError, TypeError) as e:  # e.g. a module:id whose module is gone
                raise ConfigError(f"{source!r}: its task cannot be made here: {e}") from None
        elif task.name != state["task"] or task.horizon != int(state["horizon"]):
            raise CheckpointError(
                f"{source!r} holds an agent for task {state['task']!r} with horizon "
                f"{state['horizon']}, not {task.name!r} with horizon {task.horizon}"
            )
        agent = klass(task, config, seed=int(state["seed"]), device=device)
        try:
            agent.load_state_dict(state)
        except (KeyError, RuntimeError, ValueError, TypeError) as e:
            raise CheckpointError(
                f"{source!r} does not fit a {klass.name} agent of its own config "
                f"({type(e).__name__}: {e}); it is damaged or from another version"
            ) from e
        return agent


class OnPolicyAlgorithm(Algorithm):
    """Model-free iteration: collect at least ``config.t_min`` real steps of whole episodes
    with the current policy, then one ``update`` on them (PPO, TRPO)."""

    def update(self, trajectories: list[Trajectory]) -> dict[str, float]:
        raise NotImplementedError

    def iterate(self) -> dict[str, float]:
        t0 = time.perf_counter()
        trajs = collect_real(self.env, self.policy, self.np_rng, min_steps=self.config.t_min)
        t1 = time.perf_counter()
        n = sum(len(t) for t in trajs)
        self.real_steps += n
        self.total_steps += n
        stats = self.update(trajs)
        self.observe_real(trajs)
        return {
            **return_stats(trajs, "real"),
            **stats,
            "time_collect_s": t1 - t0,
            "time_update_s": time.perf_counter() - t1,
        }


def return_stats(trajectories: list[Trajectory], prefix: str) -> dict[str, float]:
    """Mean return, count and mean length of real trajectories, for the log (summed in Python,
    as the committed runs logged it; ``mbpge.mean_return`` is eq. 16's numpy mean)."""
    rets = [t.total_return for t in trajectories]
    return {
        f"return_{prefix}_mean": sum(rets) / len(rets),
        f"n_{prefix}": len(trajectories),
        f"length_{prefix}_mean": sum(len(t) for t in trajectories) / len(trajectories),
    }


ALGORITHMS: dict[str, type[Algorithm]] = {}


def register_algorithm(cls: type[Algorithm]) -> type[Algorithm]:
    ALGORITHMS[cls.name] = cls
    return cls
