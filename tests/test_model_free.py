from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

import mbpge
from conftest import faulty_folder, faulty_run, random_transitions
from mbpge.algorithms.functional import conjugate_gradient, gaussian_kl, line_search
from mbpge.checkpoint import load_checkpoint
from mbpge.cli import main
from mbpge.collect import collect_real
from mbpge.config import ConfigError
from mbpge.data import Trajectory, TrajectoryBatch, gae
from mbpge.errors import NonFiniteError
from mbpge.nets import GaussianPolicy

GAMMA, LAM = 0.99, 0.95


def reference_gae(rewards, values, last_value, terminated):
    """Textbook GAE for one trajectory, written with plain Python loops."""
    T = len(rewards)
    v_next = [values[t + 1] for t in range(T - 1)] + [0.0 if terminated else last_value]
    deltas = [rewards[t] + GAMMA * v_next[t] - values[t] for t in range(T)]
    adv = [0.0] * T
    acc = 0.0
    for t in reversed(range(T)):
        acc = deltas[t] + GAMMA * LAM * acc
        adv[t] = acc
    return adv


def test_gae_terminated_and_truncated_by_hand():
    # hand-checked values: trajectory 1 terminates after 3 steps, trajectory 2 is truncated at 2
    r1, v1 = [1.0, 2.0, 3.0], [0.5, 0.4, 0.3, 9.0]  # V(s_3) = 9 must be ignored (terminal)
    r2, v2 = [1.0, -1.0], [0.2, 0.1, 2.0]  # V(s_2) = 2 must be bootstrapped (truncated)
    rewards = torch.tensor([r1, r2 + [0.0]])
    values = torch.tensor([v1, v2 + [0.0]])
    lengths = torch.tensor([3, 2])
    mask = torch.arange(3)[None] < lengths[:, None]
    adv, ret = gae(rewards, values, mask, lengths, torch.tensor([False, True]), GAMMA, LAM)
    # trajectory 1 by hand: delta_2 = 3 - 0.3, delta_1 = 2 + .99*.3 - .4, delta_0 = 1 + .99*.4 - .5
    d2, d1, d0 = 3 - 0.3, 2 + 0.99 * 0.3 - 0.4, 1 + 0.99 * 0.4 - 0.5
    a2 = d2
    a1 = d1 + 0.99 * 0.95 * a2
    a0 = d0 + 0.99 * 0.95 * a1
    np.testing.assert_allclose(adv[0].numpy(), [a0, a1, a2], rtol=1e-6)
    # trajectory 2 by hand: delta_1 = -1 + .99*2 - .1, delta_0 = 1 + .99*.1 - .2
    e1, e0 = -1 + 0.99 * 2.0 - 0.1, 1 + 0.99 * 0.1 - 0.2
    np.testing.assert_allclose(adv[1, :2].numpy(), [e0 + 0.99 * 0.95 * e1, e1], rtol=1e-6)
    assert adv[1, 2] == 0 and ret[1, 2] == 0
    np.testing.assert_allclose(ret[0].numpy(), adv[0].numpy() + np.array(v1[:3]), rtol=1e-6)
    np.testing.assert_allclose(adv[0].numpy(), reference_gae(r1, v1[:3], v1[3], True), rtol=1e-6)
    np.testing.assert_allclose(
        adv[1, :2].numpy(), reference_gae(r2, v2[:2], v2[2], False), rtol=1e-6
    )


def test_gae_random_batch_matches_reference():
    rng = np.random.default_rng(0)
    lengths = [5, 1, 7, 3]
    term = [True, False, False, True]
    T = max(lengths)
    rewards, values = np.zeros((4, T)), np.zeros((4, T + 1))
    refs = []
    for i, n in enumerate(lengths):
        r, v = rng.normal(size=n), rng.normal(size=n + 1)
        rewards[i, :n], values[i, : n + 1] = r, v
        values[i, n + 1 :] = rng.normal(size=T - n)  # garbage past the end must not leak
        refs.append(reference_gae(r, v[:n], v[n], term[i]))
    L = torch.tensor(lengths)
    mask = torch.arange(T)[None] < L[:, None]
    adv, _ = gae(
        torch.tensor(rewards), torch.tensor(values), mask, L, ~torch.tensor(term), GAMMA, LAM
    )
    for i, n in enumerate(lengths):
        np.testing.assert_allclose(adv[i, :n].numpy(), refs[i], rtol=1e-10)
        assert (adv[i, n:] == 0).all()


def test_line_search_takes_first_fraction_inside_the_trust_region():
    tried = []

    def try_fraction(f):  # KL grows as f^2, improvement positive only below f = 0.7
        tried.append(f)
        return 0.02 * f * f, 0.7 - f

    accepted, frac, kl, improve = line_search(try_fraction, 0.01, 10, 0.8)
    assert accepted and frac == pytest.approx(0.8**2) and tried == pytest.approx([1, 0.8, 0.64])
    assert kl == pytest.approx(0.02 * 0.64**2) and improve == pytest.approx(0.7 - 0.64)
    assert line_search(lambda f: (1.0, 1.0), 0.01, 3, 0.5) == (False, 0.0, 0.0, 0.0)


def test_conjugate_gradient_solves_spd():
    g = torch.Generator().manual_seed(0)
    a = torch.randn(20, 20, generator=g, dtype=torch.float64)
    A = a @ a.T + 0.5 * torch.eye(20, dtype=torch.float64)
    b = torch.randn(20, generator=g, dtype=torch.float64)
    x = conjugate_gradient(lambda v: A @ v, b, iters=100, tol=1e-24)
    torch.testing.assert_close(x, torch.linalg.solve(A, b), rtol=1e-7, atol=1e-8)


def test_gaussian_kl_matches_torch_distributions():
    g = torch.Generator().manual_seed(1)
    m0, m1 = torch.randn(8, 3, generator=g), torch.randn(8, 3, generator=g)
    s0, s1 = torch.randn(3, generator=g) * 0.3, torch.randn(3, generator=g) * 0.3
    ref = torch.distributions.kl_divergence(
        torch.distributions.Normal(m0, s0.exp()), torch.distributions.Normal(m1, s1.exp())
    ).sum(-1)
    torch.testing.assert_close(gaussian_kl(m0, s0, m1, s1), ref)


def test_policy_init_and_log_prob():
    pol = GaussianPolicy(12, 3, generator=torch.Generator().manual_seed(0))
    assert torch.all(pol.log_std == 0)  # sigma initialised to 1
    obs, act = torch.randn(5, 12), torch.randn(5, 3)
    mean, _ = pol(obs)
    ref = torch.distributions.Normal(mean, torch.ones(3)).log_prob(act).sum(-1)
    torch.testing.assert_close(pol.log_prob(obs, act), ref)
    snap = pol.numpy_snapshot()
    np.testing.assert_allclose(
        snap.mean(obs.numpy().astype(np.float64)), mean.detach().numpy(), rtol=1e-5, atol=1e-6
    )


def test_collect_real_whole_episodes_and_log_probs():
    task = mbpge.make_task("Hopper")
    env = task.make_env(seed=0)
    pol = GaussianPolicy(task.obs_dim, task.act_dim, generator=torch.Generator().manual_seed(0))
    trajs = collect_real(env, pol, np.random.default_rng(0), min_steps=500)
    assert sum(len(t) for t in trajs) >= 500
    assert sum(len(t) for t in trajs[:-1]) < 500  # stopped after the first episode crossing it
    for t in trajs:
        assert t.terminated != t.truncated and len(t) <= task.horizon
        assert t.truncated == (len(t) == task.horizon and not t.terminated)
        # stored log-probs are those of the sampling policy
        lp = pol.log_prob(
            torch.tensor(t.observations[:-1]).float(), torch.tensor(t.actions).float()
        )
        np.testing.assert_allclose(lp.detach().numpy(), t.log_probs, rtol=1e-4, atol=1e-4)
        # rewards are the simulator's; the task's reward_fn reproduces them from the stored data
        a = np.clip(t.actions, task.action_low, task.action_high)
        np.testing.assert_allclose(
            task.reward_fn(t.observations[:-1], a, t.observations[1:]), t.rewards, rtol=1e-6
        )
    assert len(collect_real(env, pol, np.random.default_rng(0), n_trajectories=3)) == 3
    # both: at least 2 episodes and at least 500 steps (Hopper's random episodes are short)
    both = collect_real(env, pol, np.random.default_rng(0), n_trajectories=2, min_steps=500)
    assert len(both) >= 2 and sum(map(len, both)) >= 500 > sum(map(len, both[:-1]))
    few = collect_real(env, pol, np.random.default_rng(0), n_trajectories=40, min_steps=1)
    assert len(few) == 40
    with pytest.raises(ValueError, match="n_trajectories, min_steps or both"):
        collect_real(env, pol, np.random.default_rng(0))


def test_ppo_zero_advantages_leave_policy_mean_unchanged():
    agent = mbpge.PPO("Hopper", mbpge.PPOConfig(t_min=300), seed=0)
    trajs = collect_real(agent.env, agent.policy, agent.np_rng, min_steps=300)
    batch = TrajectoryBatch.from_trajectories(trajs)
    m = batch.mask
    obs, act, logp = batch.obs[:, :-1][m], batch.actions[m], batch.log_probs[m]
    ret = torch.randn(obs.shape[0], generator=torch.Generator().manual_seed(0))
    before = [p.detach().clone() for p in agent.policy.parameters()]
    v_before = [p.detach().clone() for p in agent.value.parameters()]
    agent.learner.update_flat(obs, act, logp, torch.zeros(obs.shape[0]), ret)
    for b, p in zip(before, agent.policy.parameters(), strict=True):
        torch.testing.assert_close(p, b, atol=0, rtol=0)
    # the value net did learn from the same update (the test is not vacuous)
    assert any(
        not torch.equal(b, p) for b, p in zip(v_before, agent.value.parameters(), strict=False)
    )


def test_trpo_step_respects_kl_limit():
    agent = mbpge.TRPO("Hopper", mbpge.TRPOConfig(t_min=600), seed=0)
    trajs = collect_real(agent.env, agent.policy, agent.np_rng, min_steps=600)
    batch = TrajectoryBatch.from_trajectories(trajs)
    obs = batch.obs[:, :-1][batch.mask]
    with torch.no_grad():  # clone: forward returns the log-std Parameter itself, not a copy
        mean_old, log_std_old = (t.clone() for t in agent.policy(obs))
    stats = agent.update(trajs)
    with torch.no_grad():
        mean, log_std = agent.policy(obs)
        kl = gaussian_kl(mean_old, log_std_old, mean, log_std).mean().item()
    assert stats["line_search_accepted"] == 1.0
    assert 0 < kl <= agent.config.max_kl * (1 + 1e-5)
    assert kl == pytest.approx(stats["kl"], rel=1e-4)
    assert stats["improvement"] > 0
    assert not torch.equal(log_std, log_std_old)  # the step moved the std too, inside the limit


@pytest.mark.parametrize("algo", ["PPO", "TRPO"])
def test_same_seed_same_parameters(algo):
    cls, cfg_cls = getattr(mbpge, algo), getattr(mbpge, algo + "Config")

    def run(seed):
        agent = cls("Hopper", cfg_cls(t_min=256, hidden=(32, 32)), seed=seed).learn(600)
        return torch.cat([p.detach().flatten() for p in agent.policy.parameters()])

    a, b, c = run(0), run(0), run(1)
    torch.testing.assert_close(a, b, rtol=0, atol=0)
    assert not torch.equal(a, c)


@pytest.mark.parametrize("algo", ["PPO", "TRPO"])
def test_save_load_round_trip(tmp_path, algo):
    cls, cfg_cls = getattr(mbpge, algo), getattr(mbpge, algo + "Config")
    agent = cls("Hopper", cfg_cls(t_min=256, hidden=(32, 32)), seed=3).learn(300)
    path = tmp_path / "agent.pt"
    agent.save(path)
    loaded = cls.load(path)
    obs = np.random.default_rng(0).normal(size=(10, 12))
    np.testing.assert_array_equal(agent.predict(obs), loaded.predict(obs))
    assert loaded.real_steps == agent.real_steps and loaded.config == agent.config
    assert -1 <= agent.predict(obs).min() and agent.predict(obs).max() <= 1
    # both continue identically: optimiser and every RNG state came back
    agent.learn(600)
    loaded.learn(600)
    for p, q in zip(agent.policy.parameters(), loaded.policy.parameters(), strict=True):
        torch.testing.assert_close(p, q, rtol=0, atol=0)


@pytest.mark.slow
def test_compiled_loss_matches_eager_loss():
    """``ppo.compile_loss``: the compiled minibatch loss and its gradients equal the eager ones to
    float32 rounding, on minibatches of two sizes (one compile with dynamic shapes), and a
    compiled agent trains (its update moves the policy)."""
    eager = mbpge.PPO("Hopper", mbpge.PPOConfig(t_min=300), seed=0)
    compiled = mbpge.PPO("Hopper", mbpge.PPOConfig(t_min=300, compile_loss=True), seed=0)
    trajs = collect_real(eager.env, eager.policy, eager.np_rng, min_steps=300)
    batch = TrajectoryBatch.from_trajectories(trajs)
    m = batch.mask
    gen = torch.Generator().manual_seed(0)
    flat = [batch.obs[:, :-1][m], batch.actions[m], batch.log_probs[m]]
    flat += [torch.randn(len(flat[0]), generator=gen) for _ in range(2)]  # advantages, returns
    for size in (64, 37):
        mb = [x[:size] for x in flat]
        out = []
        for agent in (eager, compiled):
            loss = agent.learner.loss_fn(*mb)
            agent.learner.optimizer.zero_grad()
            loss[0].backward()
            out.append((loss, [p.grad.clone() for p in agent.learner.params]))
        (le, ge), (lc, gc) = out
        for a, b in zip(le, lc, strict=True):
            torch.testing.assert_close(b, a, rtol=1e-5, atol=1e-6)
        for a, b in zip(ge, gc, strict=True):
            torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-6)
    # (bound methods compare equal when they are the same function of the same object)
    assert eager.learner.loss_fn == eager.learner.minibatch_loss
    assert compiled.learner.loss_fn != compiled.learner.minibatch_loss
    before = [p.detach().clone() for p in compiled.policy.parameters()]
    compiled.learn(600)
    after = compiled.policy.parameters()
    assert any(not torch.equal(b, p) for b, p in zip(before, after, strict=True))


@pytest.mark.slow
def test_ppo_learns_inverted_pendulum_quickly(inverted_pendulum):
    """A short PPO run (12k steps, seconds) lifts the return from ~26 to near the horizon."""
    task = inverted_pendulum
    obs, act, next_obs, rew, term = random_transitions(task, 500, seed=0)
    np.testing.assert_array_equal(task.reward_fn(obs, act, next_obs), rew)
    np.testing.assert_array_equal(task.termination_fn(next_obs), term)
    agent = mbpge.PPO(task, mbpge.PPOConfig(t_min=1000), seed=0)
    before = agent.evaluate(n_episodes=10, seed=5)["return_mean"]
    agent.learn(12_000)
    after = agent.evaluate(n_episodes=10, seed=5)["return_mean"]
    assert before < 40 and after > 90, (before, after)


def test_evaluate_and_bad_inputs():
    agent = mbpge.PPO("Hopper", mbpge.PPOConfig(t_min=64, hidden=(16,)), seed=0)
    ev = agent.evaluate(n_episodes=2)
    assert set(ev) == {"return_mean", "return_std", "length_mean"}
    with pytest.raises(ValueError, match="total_steps"):
        agent.learn(-5)
    with pytest.raises(ValueError, match="t_min"):
        mbpge.PPO("Hopper", mbpge.PPOConfig(t_min=0))
    with pytest.raises(ValueError, match="max_kl"):
        mbpge.TRPO("Hopper", mbpge.TRPOConfig(max_kl=-1.0))
    with pytest.raises(ValueError, match="obs must have shape"):
        agent.predict(np.zeros(5))


def test_trajectory_validation():
    with pytest.raises(ValueError, match="T \\+ 1"):
        Trajectory(np.zeros((3, 2)), np.zeros((3, 1)), np.zeros(3), np.zeros(3), True, False)
    with pytest.raises(ValueError, match="source"):
        Trajectory(np.zeros((4, 2)), np.zeros((3, 1)), np.zeros(3), np.zeros(3), True, False, "x")


@pytest.mark.parametrize("algo", ["TRPO", "MBMPO"])
@pytest.mark.parametrize(
    "field, value", [("cg_damping", -0.1), ("line_search_shrink", 1.0), ("max_kl", 0)]
)
def test_trust_region_settings_are_checked(algo, field, value):
    """TRPO and MB-MPO's outer step share one trust-region config and its checks."""
    cfg = getattr(mbpge, algo + "Config")(**{field: value})
    with pytest.raises(ConfigError, match=field):
        getattr(mbpge, algo)("Hopper", cfg)


def test_numpy_integers_are_integers_for_evaluate():
    """NumPy integers are accepted where ints are (issue 52 item 17), and give the same as the
    ints they hold."""
    agent = mbpge.PPO("Hopper", mbpge.PPOConfig(hidden=(8,)), seed=0)
    assert agent.evaluate(n_episodes=np.int64(2), seed=np.int64(3)) == agent.evaluate(2, seed=3)
    with pytest.raises(ValueError, match="seed"):
        agent.evaluate(1, seed=-1)


def test_numpy_values_in_a_config_are_the_python_values_they_hold():
    """``PPOConfig(t_min=np.int64(128))`` was refused as "np.int64(128) is invalid; allowed: an
    integer >= 1" (the QA probe of issue 52); the config now keeps plain Python values, so its
    record is plain YAML."""
    import dataclasses

    cfg = mbpge.PPOConfig(t_min=np.int64(128), lr=np.float64(1e-3), obs_norm=np.bool_(True),
                          hidden=np.array([16, 16]))  # fmt: skip
    agent = mbpge.PPO("Hopper", cfg, seed=0)
    c = agent.config
    assert (c.t_min, c.lr, c.obs_norm, c.hidden) == (128, 1e-3, True, (16, 16))
    assert type(c.t_min) is int and type(c.obs_norm) is bool
    yaml.safe_dump(dataclasses.asdict(c))  # plain values only: safe_dump refuses NumPy's
    assert type(mbpge.MBPGE("Hopper", mbpge.MBPGE.config_cls(n_r=np.int64(3))).config.n_r) is int


def test_a_std_that_overflows_stops_the_run():
    agent = mbpge.PPO("InvertedPendulum-v5", seed=0)
    with torch.no_grad():
        agent.policy.log_std.fill_(5.9e8)  # finite, its exp is not
    with pytest.raises(NonFiniteError, match="std"):
        agent.check_finite({})


def test_numpy_integers_are_accepted_where_ints_are():
    task = mbpge.make_task("InvertedPendulum-v5", horizon=np.int64(7))
    assert task.horizon == 7 and type(task.horizon) is int
    agent = mbpge.PPO(task, mbpge.PPO.config_cls(t_min=8, hidden=(8,)), seed=np.int64(3))
    agent.learn(total_steps=np.int64(10))
    assert agent.real_steps >= 10 and type(agent.seed) is int


def test_a_loss_that_overflows_stops_the_run_before_it_is_saved(tmp_path, capsys):
    assert main(faulty_run(tmp_path, 3000, "--set", "lr=1e30")) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and ("non-finite" in err[0] or "_loss = " in err[0]), err
    for ckpt in (faulty_folder(tmp_path) / "checkpoints").glob("*.pt"):
        state = load_checkpoint(ckpt)
        assert all(torch.isfinite(p).all() for p in state["policy"].values())


def test_saving_to_a_folder_is_one_error_and_writes_nothing(tmp_path):
    agent = mbpge.PPO("InvertedPendulum-v5", seed=0)
    with pytest.raises(ValueError, match="is a folder; save writes one file"):
        agent.save(tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_predict_takes_a_boolean_deterministic_only():
    agent = mbpge.PPO("InvertedPendulum-v5", seed=0)
    obs = np.zeros(agent.task.obs_dim)
    with pytest.raises(TypeError, match="deterministic must be True or False"):
        agent.predict(obs, deterministic="no")
    assert agent.predict(obs, deterministic=np.bool_(True)).shape == (agent.task.act_dim,)


def test_predict_refuses_non_finite_and_non_numeric_observations():
    """The third QA pass: text or a dict gave a bare NumPy conversion error, and a complex
    observation silently lost its imaginary part."""
    agent = mbpge.PPO("Hopper", mbpge.PPOConfig(t_min=64, hidden=(8,)), seed=0)
    obs = np.zeros((2, agent.task.obs_dim))
    obs[1, 3], obs[0, 0] = np.nan, np.inf
    with pytest.raises(ValueError, match=r"2 non-finite entries .*\(0, 0\), \(1, 3\)"):
        agent.predict(obs)
    d = agent.task.obs_dim
    for bad in ("obs", {"x": 1.0}, None, np.zeros(d, complex), [[0.0] * d, [0.0]]):
        with pytest.raises(TypeError, match="obs must be a torch tensor, a NumPy array or a nes"):
            agent.predict(bad)
    rows = [[0] * d, [1] * d]  # integers and a CPU tensor are numbers
    np.testing.assert_array_equal(agent.predict(rows), agent.predict(np.array(rows, float)))
    np.testing.assert_array_equal(agent.predict(torch.ones(d)), agent.predict(np.ones(d)))
    # a tensor that requires grad (the fourth QA pass: "must be a torch tensor, ... got Tensor")
    grad = torch.ones(d, requires_grad=True)
    np.testing.assert_array_equal(agent.predict(grad), agent.predict(np.ones(d)))


def test_an_exception_of_the_env_is_an_env_error_and_one_of_the_policy_is_not():
    """run_episode names the env and where it raised; a failure outside the env's calls (here
    the policy's) keeps its own type and traceback."""
    from mbpge.collect import run_episode
    from mbpge.errors import EnvError

    class Broken(gym.Wrapper):
        def step(self, action):
            raise KeyError("no such joint")

    class BrokenReset(gym.Wrapper):
        def reset(self, **kwargs):
            raise OSError("asset file missing")

    policy = GaussianPolicy(4, 1, generator=torch.Generator().manual_seed(0)).numpy_snapshot()
    for env, says in (
        (Broken(gym.make("InvertedPendulum-v5")), "KeyError: 'no such joint'"),
        (BrokenReset(gym.make("InvertedPendulum-v5")), "OSError: asset file"),
    ):
        with pytest.raises(EnvError, match=rf"raised {says}.* \(.*test_model_free"):
            run_episode(env, policy, np.random.default_rng(0))
    frames = []
    with pytest.raises(EnvError, match="raised .*render"):  # render without a render mode
        run_episode(RenderFails(gym.make("InvertedPendulum-v5")), policy, None, True, frames)

    class Failing:
        log_std, std = policy.log_std, policy.std

        def sample(self, obs, rng):
            raise ZeroDivisionError("policy bug")

    with pytest.raises(ZeroDivisionError):
        run_episode(gym.make("InvertedPendulum-v5"), Failing(), np.random.default_rng(0))


def test_evaluate_takes_a_boolean_deterministic_only():
    agent = mbpge.PPO("InvertedPendulum-v5", seed=0)
    for bad in ("no", "", 0, None):
        with pytest.raises(TypeError, match="deterministic must be True or False"):
            agent.evaluate(1, deterministic=bad)


class RenderFails(gym.Wrapper):
    def render(self):
        raise RuntimeError("no render mode: render failed")
