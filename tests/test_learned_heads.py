"""Learned reward and termination heads: tasks without hand-written functions (any Gymnasium
id), the heads' hold-out quality against baselines, and imagination that uses them."""

import numpy as np
import pytest
import torch

import mbpge
from conftest import DriftModel, policy_for, tiny_mbpge_config
from mbpge.imagine import imagine
from mbpge.models import DynamicsConfig, DynamicsModel


@pytest.mark.slow
def test_learned_heads_on_hopper_beat_their_baselines(hopper_wide_dataset):
    task, D = hopper_wide_dataset
    cfg = DynamicsConfig(
        hidden=(32,),
        first_hidden=(8,),
        head_hidden=(64, 64),
        max_epochs=60,
        learn_reward=True,
        learn_termination=True,
    )
    model = DynamicsModel(
        task.obs_dim, task.act_dim, cfg, task.position_dims, torch.Generator().manual_seed(0)
    )
    stats = model.fit(D)
    # reward: far better than predicting the training mean on held-out transitions
    assert stats["model_reward_rmse"] < 0.2 * stats["model_reward_rmse_constant"]
    # termination: the falls of held-out trajectories are found, and few non-falls flagged
    assert stats["model_termination_positives"] >= 10
    assert stats["model_termination_recall"] >= 0.8
    assert stats["model_termination_precision"] >= 0.8
    # the heads agree with the simulator's own functions on held-out transitions
    val = D.split(model.config.holdout_every)[1]
    s, a, s1, r, done = (torch.as_tensor(x) for x in val.transitions())
    exact = task.reward_fn(s, a, s1)
    assert torch.allclose(exact, r, atol=1e-4)  # D's rewards are the simulator's
    assert (model.terminated(s1) == done).float().mean() > 0.98


class LearnedHeadsDrift(DriftModel):
    """A drift model with learned-head stand-ins: reward = next x, terminal once x > 0.05."""

    learns_reward = learns_termination = True

    def reward(self, s, a, s_next):
        return s_next[..., 0]

    def terminated(self, s_next):
        return s_next[..., 0] > 0.05


def test_imagine_uses_the_learned_heads_and_masks_after_their_termination():
    task = mbpge.make_task("HalfCheetah")  # its own function never terminates
    drift = torch.zeros(task.obs_dim)
    drift[0] = 0.01
    batch, _ = imagine(
        LearnedHeadsDrift(drift),
        task,
        policy_for(task),
        np.zeros((3, task.obs_dim)),
        8,
        50,
        torch.Generator().manual_seed(0),
    )
    assert batch.lengths.tolist() == [6] * 8  # x = 0.06 > 0.05 after the 6th step
    assert bool(batch.terminated.all())
    torch.testing.assert_close(batch.rewards[0, :6], 0.01 * torch.arange(1, 7.0))
    assert float(batch.rewards[:, 6:].abs().sum()) == 0.0  # masked after the termination


def test_make_task_from_any_gymnasium_id():
    task = mbpge.make_task("InvertedDoublePendulum-v5", horizon=100)
    assert not task.has_reward and not task.has_termination and task.obs_dim == 9
    with pytest.raises(ValueError, match="no reward function"):
        task.reward_fn(np.zeros((1, 9)), np.zeros((1, 1)), np.zeros((1, 9)))
    own = mbpge.make_task("Pusher-v5", termination_fn=mbpge.tasks.never_terminates)
    assert own.has_termination and not own.has_reward
    with pytest.raises(TypeError, match="only Box observation and action spaces"):
        mbpge.make_task("CartPole-v1")
    with pytest.raises(TypeError, match="reward_fn must be callable"):
        mbpge.make_task("Pusher-v5", reward_fn=3)
    with pytest.raises(ValueError, match="unknown task"):
        mbpge.make_task("NoSuchEnv-v0")
    with pytest.raises(ValueError, match="registered with its own functions"):
        mbpge.make_task("Hopper", reward_fn=lambda o, a, n: o[..., 0])


@pytest.mark.slow
def test_tiny_learn_on_inverted_double_pendulum_logs_the_heads(tmp_path):
    agent = mbpge.MBPGE(
        "InvertedDoublePendulum-v5", tiny_mbpge_config(model={"head_hidden": [16]}), seed=0
    ).learn(300)
    assert agent.config.model.learn_reward and agent.config.model.learn_termination
    last = agent.history[-1]
    for key in (
        "model_reward_rmse",
        "model_reward_rmse_constant",
        "model_termination_f1",
        "model_termination_precision",
        "model_termination_recall",
    ):
        assert np.isfinite(last[key]), key
    agent.save(tmp_path / "idp.pt")
    back = mbpge.MBPGE.load(tmp_path / "idp.pt")
    s = torch.zeros(4, 9)
    torch.testing.assert_close(
        back.model.reward(s, torch.zeros(4, 1), s), agent.model.reward(s, torch.zeros(4, 1), s)
    )
    # resumed training continues exactly as the uninterrupted run
    agent.learn(600)
    back.learn(600)
    timeless = [k for k in agent.history[-1] if not k.startswith("time")]
    np.testing.assert_equal(  # NaN-aware
        {k: back.history[-1][k] for k in timeless}, {k: agent.history[-1][k] for k in timeless}
    )


def test_forced_learning_on_a_task_with_exact_functions():
    agent = mbpge.MBPGE(
        "Hopper", tiny_mbpge_config(model={"head_hidden": [16], "learn_reward": True}), seed=0
    ).learn(300)
    assert agent.model.learns_reward and not agent.model.learns_termination
    assert "model_reward_rmse" in agent.history[-1]
    assert "model_termination_f1" not in agent.history[-1]


def test_load_with_your_own_functions_takes_the_task(tmp_path):
    from mbpge.checkpoint import CheckpointError

    def own():
        return mbpge.make_task(
            "InvertedDoublePendulum-v5", termination_fn=mbpge.tasks.never_terminates
        )

    agent = mbpge.MBPGE(own(), tiny_mbpge_config(model={"head_hidden": [16]}), seed=1).learn(200)
    assert agent.model.learns_reward and not agent.model.learns_termination
    agent.save(tmp_path / "a.pt")
    back = mbpge.MBPGE.load(tmp_path / "a.pt", task=own())
    assert not back.model.learns_termination
    s = torch.zeros(2, 9)
    a = torch.zeros(2, 1)
    torch.testing.assert_close(back.model.reward(s, a, s), agent.model.reward(s, a, s))
    with pytest.raises(CheckpointError, match="holds an agent for task"):
        mbpge.MBPGE.load(tmp_path / "a.pt", task=mbpge.make_task("Hopper"))
