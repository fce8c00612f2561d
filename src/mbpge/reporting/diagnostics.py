"""Diagnostics of a trained model-based agent that the per-iteration logs cannot show.

**Compounding error**: for the agent's own policy and the start states of fresh real
episodes, how far imagination drifts from the simulator as the prefix grows.

* *Closed loop* (what eq. 16 compares): the real episode's return over its first t steps
  against the mean return of imagined trajectories that start from the same state and act with
  the same policy, for every prefix length t = 1..T, with next states sampled (MBPGE) and with
  the ensemble mean (MBPGE-Deterministic), through the one imagination engine.
* *Open loop* (the model's error alone): the real episode's actions replayed on the model from
  the same start state; the state error per step, in units of each dimension's spread over the
  real states, and the fraction of copies still alive.
* *Value bias*: the value net's error on real returns against its error on imagined ones.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from mbpge.algorithms.mbpge import return_ratio
from mbpge.collect import collect_real
from mbpge.data import TrajectoryBatch
from mbpge.imagine import imagine
from mbpge.reporting.loading import group
from mbpge.reporting.plots import save_figure
from mbpge.reporting.statistics import finite_mean
from mbpge.reporting.tables import markdown_table, markdown_text

PREFIXES = (1, 5, 10, 25, 50, 100, 150, 200)
"""Prefix lengths of the compounding table on the paper's 200-step tasks; longer horizons add
300, 500, 750, every 1000 and the horizon itself (:func:`prefixes_for`)."""


def prefixes_for(horizon: int) -> tuple[int, ...]:
    """The table's prefix lengths for episodes of ``horizon`` steps (:data:`PREFIXES` at 200)."""
    longer = (*PREFIXES, 300, 500, 750, *range(1000, horizon + 1, 1000), horizon)
    return tuple(sorted({t for t in longer if t <= horizon}))


@dataclass
class Compounding:
    """Per prefix length t = 1..T (index t - 1), means over episodes (and imagined copies)."""

    real_return: np.ndarray
    imagined_return: dict[str, np.ndarray]
    """'sampled' and 'mean' next states: closed-loop imagined prefix return."""
    state_error: dict[str, np.ndarray]
    """'sampled' and 'mean': open-loop normalised state RMSE at step t (NaN once every copy or
    its real episode has ended)."""
    real_alive: np.ndarray
    imagined_alive: dict[str, np.ndarray]
    """Closed loop: fraction of real episodes / imagined trajectories not yet ended at step t."""
    n_episodes: int
    n_copies: int
    value_error: dict[str, float]
    """RMSE of ``V(s_t)`` against the discounted return-to-go (lambda = 1, bootstrapped as the
    update does), over its std: on the real episodes and on the sampled imagined ones."""


def prefix_returns(rewards: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``[N, T]`` rewards and validity mask -> cumulative return over the first t steps
    (steps after a trajectory's end add nothing)."""
    return np.cumsum(np.where(mask, rewards, 0.0), axis=1)


def compounding_error(
    agent, n_episodes: int = 10, n_copies: int = 10, seed: int = 12345
) -> Compounding:
    """See the module docstring; ``agent`` is a trained MBPGE (or any agent with ``model``,
    ``policy``, ``task``, ``state_bound``). Uses its own generators only (seeded by ``seed``)."""
    task, model = agent.task, agent.model
    T = task.horizon
    env = task.make_env(seed=seed)
    real = collect_real(env, agent.policy, np.random.default_rng(seed), n_trajectories=n_episodes)
    env.close()
    r_real = np.zeros((n_episodes, T))
    m_real = np.zeros((n_episodes, T), dtype=bool)
    for i, tr in enumerate(real):
        r_real[i, : len(tr)] = tr.rewards
        m_real[i, : len(tr)] = True
    spread = np.concatenate([t.observations for t in real]).std(0) + 1e-8
    out = Compounding(
        prefix_returns(r_real, m_real).mean(0), {}, {}, m_real.mean(0), {}, n_episodes, n_copies, {}
    )
    real_batch = TrajectoryBatch.from_trajectories(real)
    out.value_error["real"] = value_error(agent, real_batch)
    out.value_error["real_bias"] = value_bias(agent, real_batch)
    imagined_batches = []
    gen = torch.Generator().manual_seed(seed)
    for name, deterministic in (("sampled", False), ("mean", True)):
        rets, alive = [], []
        for tr in real:
            batch, _ = imagine(
                model,
                task,
                agent.policy,
                tr.observations[:1],
                n_copies,
                T,
                gen,
                deterministic=deterministic,
                state_bound=agent.state_bound(),
                drop_diverged=False,
            )
            r = np.zeros((n_copies, T))
            m = np.zeros((n_copies, T), dtype=bool)
            r[:, : batch.max_length] = batch.rewards.double().cpu().numpy()
            m[:, : batch.max_length] = batch.mask.cpu().numpy()
            rets.append(prefix_returns(r, m).mean(0))
            alive.append(m.mean(0))
            if not deterministic:
                imagined_batches.append(batch)
        out.imagined_return[name] = np.mean(rets, 0)
        out.imagined_alive[name] = np.mean(alive, 0)
        sq_err = open_loop_error(model, task, real, n_copies, deterministic, gen)
        out.state_error[name] = np.sqrt((sq_err / spread**2).mean(-1))  # RMSE in spread units
    imagined_batch = TrajectoryBatch.cat(imagined_batches)
    out.value_error["imagined"] = value_error(agent, imagined_batch)
    out.value_error["imagined_bias"] = value_bias(agent, imagined_batch)
    return out


def value_error(agent, batch: TrajectoryBatch) -> float:
    """Normalised RMSE of the value net on ``batch`` (see :attr:`Compounding.value_error`)."""
    cfg = agent.config.ppo
    with torch.no_grad():
        adv, ret = batch.advantages(agent.value, cfg.gamma, 1.0, cfg.bootstrap_at_horizon)
    err, target = adv[batch.mask], ret[batch.mask]  # lambda = 1: adv = G - V
    return float(err.pow(2).mean().sqrt() / (target.std() + 1e-8))


def value_bias(agent, batch: TrajectoryBatch) -> float:
    """Mean of ``V(s_t) - G_t`` over the std of ``G_t`` (positive: the value net is optimistic)."""
    cfg = agent.config.ppo
    with torch.no_grad():
        adv, ret = batch.advantages(agent.value, cfg.gamma, 1.0, cfg.bootstrap_at_horizon)
    return float(-adv[batch.mask].mean() / (ret[batch.mask].std() + 1e-8))


def open_loop_error(model, task, real, n_copies, deterministic, gen) -> np.ndarray:
    """Squared state error per step and dimension, ``[T, obs_dim]``, averaged over the copies
    still alive (NaN where none is); the model replays each real episode's actions."""
    T = task.horizon
    total = np.zeros((T, task.obs_dim))
    count = np.zeros(T)
    learned = getattr(model, "learns_termination", False)
    termination = model.terminated if learned else task.termination_fn
    for tr in real:
        obs = torch.as_tensor(tr.observations, dtype=torch.float32)
        act = torch.as_tensor(
            np.clip(tr.actions, task.action_low, task.action_high), dtype=torch.float32
        )
        s = obs[:1].repeat(n_copies, 1)
        s_prev = a_prev = None
        alive = torch.ones(n_copies, dtype=torch.bool)
        for t in range(len(tr)):
            a = act[t].expand(n_copies, -1)
            s_next = model.step(s, a, s_prev, a_prev, sample=not deterministic, generator=gen)
            alive &= torch.isfinite(s_next).all(-1)
            err = (s_next - obs[t + 1]).double().pow(2)
            if alive.any():
                total[t] += err[alive].mean(0).numpy()
                count[t] += 1
            alive &= ~termination(s_next)
            s_prev, a_prev, s = s, a, s_next
    with np.errstate(invalid="ignore"):
        return total / count[:, None]


def compounding_table(c: Compounding, prefixes: tuple[int, ...] | None = None) -> list[str]:
    lines = [
        f"{c.n_episodes} real episodes, {c.n_copies} imagined copies each. Value net error "
        f"(RMSE / std of the return-to-go): real {c.value_error['real']:.2f}, imagined "
        f"{c.value_error['imagined']:.2f}; its bias (mean V - G over that std): real "
        f"{c.value_error['real_bias']:+.2f}, imagined {c.value_error['imagined_bias']:+.2f}.",
        "",
    ]
    header = ["prefix t", "real return", "imagined, sampled", "imagined, mean"]
    header += ["ratio sampled (eq. 16 form)", "state error sampled", "state error mean"]
    header += ["real alive", "imagined alive (sampled)"]
    rows = []
    for t in prefixes or prefixes_for(len(c.real_return)):
        if t > len(c.real_return):
            continue
        i = t - 1
        r, s, m = c.real_return[i], c.imagined_return["sampled"][i], c.imagined_return["mean"][i]
        rows.append(
            [str(t), f"{r:.1f}", f"{s:.1f}", f"{m:.1f}", f"{return_ratio(r, s):.2f}"]
            + [f"{c.state_error['sampled'][i]:.3f}", f"{c.state_error['mean'][i]:.3f}"]
            + [f"{c.real_alive[i]:.2f}", f"{c.imagined_alive['sampled'][i]:.2f}"]
        )
    return lines + markdown_table(header, rows).splitlines()


def plot_compounding(results: dict[str, Compounding], out: str | Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for label, c in results.items():
        t = np.arange(1, len(c.real_return) + 1)
        real = np.where(np.abs(c.real_return) > 1e-9, c.real_return, np.nan)
        (line,) = axes[0].plot(
            t, c.imagined_return["sampled"] / real, "--", label=f"{label}: sampled"
        )
        axes[0].plot(
            t, c.imagined_return["mean"] / real, ":", color=line.get_color(), label=f"{label}: mean"
        )
        axes[1].plot(
            t, c.state_error["sampled"], "--", color=line.get_color(), label=f"{label}: sampled"
        )
        axes[1].plot(t, c.state_error["mean"], ":", color=line.get_color(), label=f"{label}: mean")
    axes[0].axhline(1.0, color="grey", lw=0.5)
    axes[0].set(
        xlabel="prefix length t",
        ylabel="imagined / real return over the first t steps",
        title="closed loop: the policy on the model vs the simulator",
        ylim=(0, 2),
    )
    axes[1].set(
        xlabel="step t",
        ylabel="state RMSE / real spread",
        yscale="log",
        title="open loop: the real actions replayed",
    )
    for ax in axes:
        ax.legend(fontsize=6)
    return save_figure(fig, out, dpi=120)


def log_diagnosis_table(runs, windows_per_run: int = 60) -> list[str]:
    """From the logs alone (``progress.csv`` of MBPGE runs), per task, label and quarter of the
    run, means over seeds: the fictitious share of the update's steps (= of the PPO loss and of
    the value targets: minibatches are drawn uniformly over steps); the eq. 16 ratio; and
    *predicted vs realised improvement*: over a window of iterations (the run's iterations /
    ``windows_per_run``, at least 2), the gain of the imagined mean return (the model's view
    of the policy's progress) against the gain of the real mean return, and the correlation of
    the two across the windows of that quarter. Both gains are of returns over the same start
    states and steps (:func:`compared_return`)."""
    header = ["task", "algo", "seeds", "quarter", "fict share of update steps", "eq. 16 ratio"]
    header += ["imagined gain per window", "real gain per window (same starts, same steps)"]
    header += ["corr(imagined, real gain)"]
    rows = []
    for (task, algo), members in group(runs).items():
        per_seed = np.array([_quarter_stats(run, windows_per_run) for run in members])
        mean = [[finite_mean(per_seed[:, q, j]) for j in range(per_seed.shape[2])]
                for q in range(4)]  # [4 quarters, 5 stats], means over the seeds  # fmt: skip
        for q in range(4):
            share, ratio, gi, gr, corr = mean[q]
            rows.append(
                [
                    markdown_text(task),
                    markdown_text(algo),
                    str(len(members)),
                    str(q + 1),
                    f"{share:.2f}",
                    f"{ratio:.2f}",
                ]
                + [f"{gi:.1f}", f"{gr:.1f}", f"{corr:.2f}"]
            )
    return markdown_table(header, rows).splitlines()


def compared_return(run) -> np.ndarray:
    """The real return eq. 16 compared the imagined one with, in its units: the real H-step
    return from the imagined rollouts' start states (``return_real_compared``) where the run
    logs it (a cut horizon or branched starts), else the real trajectories' whole return
    (Algorithm 2: whole trajectories on both sides)."""
    if "return_real_compared" in run.columns:
        return run.col("return_real_compared")
    return run.col("return_real_mean")


def _quarter_stats(run, windows_per_run: int) -> list[list[float]]:
    fict, real = run.col("fict_steps_iter"), run.col("real_steps_iter")
    r_real, r_fict = compared_return(run), run.col("return_fict_mean")
    n = len(fict)
    window = max(2, n // windows_per_run)
    out = []
    for q in range(4):
        sl = slice(q * n // 4, (q + 1) * n // 4)
        share = np.nansum(fict[sl]) / max(np.nansum(fict[sl] + real[sl]), 1)
        gi, gr = _window_gains(r_fict[sl], window), _window_gains(r_real[sl], window)
        corr = np.corrcoef(gi, gr)[0, 1] if len(gi) > 2 else np.nan
        ratio = finite_mean(run.col("return_ratio")[sl])
        out.append([share, ratio, finite_mean(gi), finite_mean(gr), corr])
    return out


def _window_gains(x: np.ndarray, window: int) -> np.ndarray:
    """Mean of the next ``window`` values minus mean of the previous ``window`` (stride
    ``window``): a gain per window with single-iteration noise averaged out."""
    k = len(x) // window
    means = np.array([finite_mean(x[i * window : (i + 1) * window]) for i in range(k)])
    return np.diff(means)


def update_size_table(runs, at=(25_000, 100_000, 200_000, 400_000), last: int = 20) -> list[str]:
    """Per task, label and real step: the policy's std (mean over action dimensions), and the
    PPO update's approximate KL, clip fraction and the value net's explained variance (means
    over the ``last`` iterations up to that step), with the number of updates so far; means
    over seeds. Shows whether the updates grow as the policy narrows."""
    header = ["task", "algo", "seeds", "real steps", "updates so far", "policy std"]
    header += ["approx KL per update", "clip fraction", "explained variance"]
    rows = []
    for (task, algo), members in group(runs).items():
        for step in at:
            vals = []
            for run in members:
                st = run.col("real_steps")
                if st[-1] < step:
                    continue
                i = int(np.searchsorted(st, step))
                sl = slice(max(0, i - last + 1), i + 1)
                vals.append(
                    [
                        run.updates_so_far()[i],
                        run.col("policy_std")[i],
                        finite_mean(run.col("approx_kl")[sl]),
                        finite_mean(run.col("clip_fraction")[sl]),
                        finite_mean(run.col("explained_variance")[sl]),
                    ]
                )
            if vals:
                it, std, kl, clip, ev = np.mean(vals, axis=0)
                rows.append(
                    [
                        markdown_text(task),
                        markdown_text(algo),
                        str(len(vals)),
                        f"{step:,}",
                        f"{it:.0f}",
                        f"{std:.3f}",
                    ]
                    + [f"{kl:.4f}", f"{clip:.3f}", f"{ev:.2f}"]
                )
    return markdown_table(header, rows).splitlines()


def optimism_table(runs) -> list[str]:
    """Per task, label and quarter of the run (means over seeds), in matching units: the signed
    optimism gap, the imagined mean return minus the real one from the same start states over
    the same steps (:func:`compared_return`), absolute and relative to the quarter's mean |real
    return|, with the share of iterations whose imagined return is above the real one; and the
    policy update beside it: the policy std, the approximate KL and clip fraction of the update, and
    the gradient quality (``grad_cosine``: the cosine of the policy gradients of two halves of
    the update batch; n/a where the run did not log it, ``ppo.log_grad_cosine``)."""
    header = ["task", "algo", "seeds", "quarter", "imagined - real return", "relative gap"]
    header += ["share imagined > real", "policy std", "approx KL", "clip fraction"]
    header += ["grad cosine"]
    rows = []
    for (task, algo), members in group(runs).items():
        per_seed = np.array([_optimism_stats(run) for run in members])  # [seeds, 4, 7]
        for q in range(4):
            gap, rel, share, std, kl, clip, cos = (finite_mean(c) for c in per_seed[:, q].T)
            rows.append(
                [
                    markdown_text(task),
                    markdown_text(algo),
                    str(len(members)),
                    str(q + 1),
                    f"{gap:+.1f}",
                    f"{rel:+.1%}",
                ]
                + [f"{share:.2f}", f"{std:.3f}", f"{kl:.4f}", f"{clip:.3f}"]
                + ["n/a" if np.isnan(cos) else f"{cos:.3f}"]
            )
    return markdown_table(header, rows).splitlines()


def _optimism_stats(run) -> list[list[float]]:
    real, fict = compared_return(run), run.col("return_fict_mean")
    gap = fict - real
    n, out = len(gap), []
    for q in range(4):
        sl = slice(q * n // 4, (q + 1) * n // 4)
        ok = np.isfinite(gap[sl])
        share = float(np.mean(gap[sl][ok] > 0)) if ok.any() else np.nan
        # relative to the quarter's mean |real| (a ratio of means: one iteration's near-zero
        # real return cannot swing it)
        scale = finite_mean(np.abs(real[sl][ok])) if ok.any() else np.nan
        rel = finite_mean(gap[sl]) / scale if scale > 0 else np.nan
        cols = [run.col(c)[sl] for c in ("policy_std", "approx_kl", "clip_fraction")]
        cos = run.col("grad_cosine")[sl]
        out.append([finite_mean(gap[sl]), rel, share, *map(finite_mean, cols), finite_mean(cos)])
    return out
