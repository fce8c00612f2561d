"""The forms beyond the paper that let MBPGE use its model more (issue 39): each on a hand case,
each off by default (Algorithm 2 unchanged; the bit-for-bit guard replays the named variants)."""

import math

import numpy as np
import pytest
import torch

import mbpge
from conftest import DriftModel, policy_for
from mbpge.algorithms.mbpge import MBPGEConfig
from mbpge.config import ConfigError
from mbpge.imagine import Imagination
from mbpge.models import DynamicsConfig


def tiny_config(**kw):
    ppo = mbpge.PPOConfig(hidden=(16, 16), n_epochs=1)
    model = DynamicsConfig(hidden=(16,), first_hidden=(8,), max_epochs=2, max_steps=3)
    return MBPGEConfig(n_r=3, ppo=ppo, model=model, **kw)


def test_the_forms_are_off_by_default_and_checked():
    c = MBPGEConfig()
    assert (c.imagined_steps, c.updates_per_iteration, c.model_refit_every) == (None, 1, None)
    for bad in ({"imagined_steps": 0}, {"updates_per_iteration": 0}, {"model_refit_every": -5}):
        with pytest.raises(ConfigError, match="allowed"):
            mbpge.MBPGE("Hopper", tiny_config(**bad), seed=0)
    with pytest.raises(ConfigError, match="bootstrap_at_horizon"):
        cfg = tiny_config(imagine_cut_quantile=0.9)
        cfg.ppo.bootstrap_at_horizon = False
        mbpge.MBPGE("Hopper", cfg, seed=0)
    with pytest.raises(ConfigError, match="imagined_steps sizes the imagined batch itself"):
        mbpge.MBPGE("Hopper", tiny_config(imagined_steps=1000, fict_multiplier=4), seed=0)


class TrustedModel(DriftModel):
    """A stand-in whose members always agree: a disagreement cut never fires by itself."""

    def disagreement(self, s, a, s_prev=None, a_prev=None):
        return torch.zeros(len(s))


def test_with_a_cut_a_diverging_trajectory_is_cut_at_its_last_state_inside_the_bound():
    # s_t = 5 t in every dimension; the bound is 12: s_3 = 15 leaves it at step t = 2. Without
    # a disagreement cut it is dropped (Algorithm 2); with one it is truncated there.
    task = mbpge.make_task("HalfCheetah")
    gen = torch.Generator().manual_seed(0)
    starts = np.zeros((1, task.obs_dim), dtype=np.float32)
    model = TrustedModel(torch.full((task.obs_dim,), 5.0))
    drop = Imagination(model, task, gen, "mean", 12.0)
    batch, info = drop.rollout(policy_for(task), starts, 3, 20)
    assert batch.n_trajectories == 0 and info.n_diverged == 3
    assert info.diverged_step == 2.0 and info.diverged_dim == 0  # every dimension at once: 0
    cut = Imagination(model, task, gen, "mean", 12.0, cut=1.0)
    batch, info = cut.rollout(policy_for(task), starts, 3, 20)
    assert info.n_diverged == 3 and info.steps == 6
    assert batch.lengths.tolist() == [2, 2, 2] and batch.bootstrap.all()  # V(s_2) bootstraps
    # the states kept are s_0, s_1 and the last one inside the bound, s_2 = 10
    np.testing.assert_array_equal(batch.obs[0, :3, 0].numpy(), [0.0, 5.0, 10.0])
    # one that leaves the bound at its first step keeps nothing and is dropped
    batch, _ = Imagination(model, task, gen, "mean", 4.0, cut=1.0).rollout(
        policy_for(task), starts, 2, 20
    )
    assert batch.n_trajectories == 0


def test_the_first_dimension_to_leave_the_bound_is_named():
    task = mbpge.make_task("HalfCheetah")
    drift = torch.zeros(task.obs_dim)
    drift[7] = 3.0  # only dimension 7 moves: it leaves |s| <= 10 at step 3 (s = 12)
    engine = Imagination(DriftModel(drift), task, torch.Generator(), "mean", 10.0)
    _, info = engine.rollout(policy_for(task), np.zeros((1, task.obs_dim), np.float32), 4, 10)
    assert (info.n_diverged, info.diverged_step, info.diverged_dim) == (4, 3.0, 7)


@pytest.mark.parametrize(
    "n_fict_k, n_r, steps, H, expected",
    [(3, 5, 10_000, 1000, 6), (1, 5, 10_000, 1000, 2), (5, 5, 999, 1000, 1), (1, 15, 200, 1000, 1)],
)
def test_imagined_steps_sizes_the_batch_by_the_models_share(n_fict_k, n_r, steps, H, expected):
    cfg = tiny_config(imagined_steps=steps)
    cfg.n_r = n_r
    agent = mbpge.MBPGE(mbpge.make_task("Hopper", horizon=H), cfg, seed=0)
    assert (
        agent.enrichment.count(1, n_fict_k)
        == expected
        == max(1, math.ceil(n_fict_k / n_r * steps / H))
    )
    paper = mbpge.MBPGE("Hopper", tiny_config(), seed=0)
    assert paper.enrichment.count(2, 3) == 3  # Algorithm 2: ñ_k


def test_several_updates_per_collection_each_on_a_fresh_imagined_batch():
    agent = mbpge.MBPGE("Hopper", tiny_config(updates_per_iteration=3), seed=0)
    still = DriftModel(torch.zeros(agent.task.obs_dim))  # a model that never diverges
    agent.imagination = lambda: Imagination(still, agent.task, agent.device_gen, "mean", None)
    seen = []
    update = agent.learner.update

    def counting(batch):
        seen.append((int(batch.is_real.sum()), batch.n_trajectories))
        return update(batch)

    agent.learner.update = counting
    row = agent.iterate()
    assert len(seen) == 3
    assert seen[0][0] == row["n_real_k"] > 0  # the first update holds the real trajectories
    assert all(real == 0 and n > 0 for real, n in seen[1:])  # the others imagined ones alone
    assert agent.total_steps > row["real_steps_iter"] + row["fict_steps_iter"]


def test_refit_every_n_real_steps_and_resume_keeps_the_count(tmp_path):
    agent = mbpge.MBPGE("Hopper", tiny_config(model_refit_every=60), seed=0)
    fits = []
    fit = agent.model.fit
    agent.model.fit = lambda d: fits.append(d.n_trajectories) or fit(d)
    rows = [agent.iterate() for _ in range(6)]
    steps = np.cumsum([r["real_steps_iter"] for r in rows])
    # refit at the first iteration, then once 60 real steps have come since the last refit
    want, since = [], 0
    for i, n in enumerate(r["real_steps_iter"] for r in rows):
        since += n
        if i == 0 or since >= 60:
            want.append(1)
            since = 0
        else:
            want.append(0)
    assert [r["model_refit"] for r in rows] == want and len(fits) == sum(want)
    assert steps[-1] > 60 and 0 in want  # the hand case skips some refits
    agent.save(tmp_path / "a.pt")
    again = mbpge.MBPGE.load(tmp_path / "a.pt")
    assert again.steps_since_fit == agent.steps_since_fit


def test_algorithm_2_logs_no_column_of_the_forms():
    row = mbpge.MBPGE("Hopper", tiny_config(), seed=0).iterate()
    assert not {"model_refit", "fict_diverged_step", "fict_diverged_dim"} & set(row)
    on = mbpge.MBPGE("Hopper", tiny_config(imagine_cut_quantile=0.9, model_refit_every=10),
                     seed=0)  # fmt: skip
    assert {"model_refit", "fict_diverged_step", "fict_diverged_dim"} <= set(on.iterate())


class SpreadModel(DriftModel):
    """A stand-in whose members disagree by ``spread * t`` at the t-th second-order step."""

    def __init__(self, drift, spread):
        super().__init__(drift)
        self.spread, self.seen = spread, 0

    def disagreement(self, s, a, s_prev=None, a_prev=None):
        self.seen += 1
        return torch.full((len(s),), self.spread * self.seen)


def test_a_rollout_is_cut_where_the_ensembles_disagreement_passes_the_threshold():
    # disagreement 1, 2, 3, ... at second-order steps 1, 2, 3 (step 0 uses the first-step
    # model and is never cut); threshold 2.5: step 3 is past it, so 3 steps are kept
    task = mbpge.make_task("HalfCheetah")
    model = SpreadModel(torch.zeros(task.obs_dim), 1.0)
    engine = Imagination(model, task, torch.Generator(), "mean", None, cut=2.5)
    batch, info = engine.rollout(policy_for(task), np.zeros((1, task.obs_dim), np.float32), 2, 20)
    assert batch.lengths.tolist() == [3, 3] and batch.bootstrap.all()
    assert (info.n_diverged, info.diverged_step, info.diverged_dim) == (2, 3.0, -1)
    # no cut: the whole horizon
    full, _ = Imagination(model, task, torch.Generator(), "mean", None).rollout(
        policy_for(task), np.zeros((1, task.obs_dim), np.float32), 2, 20
    )
    assert full.lengths.tolist() == [20, 20]


def test_the_cut_is_a_quantile_of_the_disagreement_on_real_transitions():
    agent = mbpge.MBPGE("Hopper", tiny_config(imagine_cut_quantile=0.9), seed=0)
    assert agent.cut_threshold() is None  # D holds nothing yet
    row = agent.iterate()
    real = agent.model.real_disagreement(agent.dataset)
    assert agent.cut_threshold() == pytest.approx(float(torch.quantile(real, 0.9)))
    assert real.numel() > 0 and {"fict_diverged_step", "fict_diverged_dim"} <= set(row)
    assert mbpge.MBPGE("Hopper", tiny_config(), seed=0).cut_threshold() is None
    with pytest.raises(ConfigError, match="allowed"):
        mbpge.MBPGE("Hopper", tiny_config(imagine_cut_quantile=1.5), seed=0)


@pytest.mark.parametrize(
    "u, real_steps, expected", [(2.0, 5000, 10), (2.0, 150, 1), (1.0, 1500, 2), (0.5, 1000, 1)]
)
def test_updates_per_1k_real_steps(u, real_steps, expected):
    agent = mbpge.MBPGE("Hopper", tiny_config(updates_per_1k_real=u), seed=0)
    assert agent.n_updates(real_steps) == expected  # max(1, round(u x steps / 1000)), halves up
    assert mbpge.MBPGE("Hopper", tiny_config(updates_per_iteration=3)).n_updates(5000) == 3
    with pytest.raises(ConfigError, match="updates_per_1k_real sets the updates"):
        mbpge.MBPGE("Hopper", tiny_config(updates_per_1k_real=1.0, updates_per_iteration=2))


def test_updates_per_1k_real_counts_its_updates_in_the_log():
    agent = mbpge.MBPGE("Hopper", tiny_config(updates_per_1k_real=30.0), seed=0)
    still = DriftModel(torch.zeros(agent.task.obs_dim))
    agent.imagination = lambda: Imagination(still, agent.task, agent.device_gen, "mean", None)
    calls = []
    update = agent.learner.update
    agent.learner.update = lambda batch: calls.append(1) or update(batch)
    row = agent.iterate()
    want = max(1, math.floor(30 * row["real_steps_iter"] / 1000 + 0.5))  # halves up
    assert row["ppo_updates"] == len(calls) == want


def test_the_branched_variant_is_mbpge_plus_nr5_with_the_screened_keys():
    """``mbpge-plus-branched`` is the screened form (results/beyond/model_use, screen8's
    nr5-v100-u2k): mbpge-plus-nr5's values with three keys laid over them, nothing else."""
    from mbpge.algorithms import ALGO_VARIANTS

    algo, values = ALGO_VARIANTS["mbpge-plus-branched"]
    _, nr5 = ALGO_VARIANTS["mbpge-plus-nr5"]
    assert algo == "mbpge"
    extra = {k: v for k, v in values.items() if nr5.get(k, object()) != v}
    assert extra == {"imagine_start": "visited", "imagine_horizon": 100, "updates_per_1k_real": 2}
