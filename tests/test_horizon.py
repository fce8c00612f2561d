"""Horizons and environments the way users have them (issue 31, section 1): the episode length
of a bare Gymnasium id is its own, ``--horizon`` goes through train, config and resume,
``module:id`` imports the user's module, imagination follows the task horizon, and the
periodic evaluation leaves training untouched."""

import csv
import dataclasses
import json
import logging
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml

import mbpge
from conftest import STANDARD, TINY_MB, TINY_PPO, DriftModel, policy_for
from mbpge.cli import main
from mbpge.imagine import imagine
from mbpge.running.spec import RunSpec, run_config
from mbpge.running.training import train_run


def rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_a_bare_id_runs_its_own_episode_length_and_a_paper_task_200():
    assert mbpge.make_task("Reacher-v5").horizon == 50
    assert mbpge.make_task("Pusher-v5").horizon == 100
    assert mbpge.make_task("Hopper-v5").horizon == 1000
    assert mbpge.make_task("Hopper").horizon == 200  # the paper's tasks (Appendix A.1)
    assert mbpge.make_task("Hopper", horizon=1000).horizon == 1000
    env = mbpge.make_task("Reacher-v5").make_env(seed=0)
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        *_, term, trunc, _ = env.step(env.action_space.sample())
        steps, done = steps + 1, term or trunc
    assert steps == 50


def test_an_id_without_a_step_limit_asks_for_a_horizon(capsys):
    if "MbpgeTest/NoLimit-v0" not in gym.registry:
        gym.register(
            "MbpgeTest/NoLimit-v0",
            entry_point="gymnasium.envs.mujoco.inverted_pendulum_v5:InvertedPendulumEnv",
        )
    with pytest.raises(ValueError, match="horizon"):
        mbpge.make_task("MbpgeTest/NoLimit-v0")
    assert mbpge.make_task("MbpgeTest/NoLimit-v0", horizon=30).horizon == 30
    assert main(["config", "--algo", "ppo", "--task", "MbpgeTest/NoLimit-v0"]) == 2
    err = capsys.readouterr().err
    assert "--horizon" in err and len(err.strip().splitlines()) == 1


def test_config_shows_the_horizon(capsys):
    assert main(["config", "--algo", "mbpge", "--task", "Hopper", "--horizon", "1000"]) == 0
    assert yaml.safe_load(capsys.readouterr().out)["horizon"] == 1000
    assert main(["config", "--algo", "ppo", "--task", "Reacher-v5"]) == 0
    assert yaml.safe_load(capsys.readouterr().out)["horizon"] == 50
    assert main(["config", "--algo", "ppo", "--task", "Hopper", "--horizon", "0"]) == 2
    assert "horizon" in capsys.readouterr().err


def test_the_horizon_goes_through_train_and_is_checked_on_resume(tmp_path, capsys):
    base = ["train", "--algo", "ppo", "--task", "InvertedPendulum-v5", "--seed", "0"]
    base += ["--out", str(tmp_path), "--no-progress", "--set", *TINY_PPO]
    assert main([*base, "--steps", "300", "--horizon", "30"]) == 0
    folder = tmp_path / "InvertedPendulum-v5" / "ppo" / "seed0"
    assert yaml.safe_load((folder / "config.yaml").read_text())["horizon"] == 30
    agent = mbpge.PPO.load(folder / "checkpoints" / "latest.pt")
    assert agent.task.horizon == 30 and agent.env.spec.max_episode_steps == 30
    # another horizon is another run: refused, and nothing is overwritten
    before = (folder / "progress.csv").read_text()
    assert main([*base, "--steps", "600", "--horizon", "40", "--resume"]) == 2
    assert (folder / "progress.csv").read_text() == before
    # the same horizon extends it (the default, the env's own 1000, is a different run too)
    assert main([*base, "--steps", "600", "--resume"]) == 2
    assert main([*base, "--steps", "600", "--horizon", "30", "--resume"]) == 0
    assert float(rows(folder / "progress.csv")[-1]["real_steps"]) >= 600


def test_our_hopper_at_1000_steps_is_plain_hopper_v5_plus_x(tmp_path):
    """The standard benchmark's tasks: ours with --horizon 1000 against the peers' plain env,
    same seed and actions: the same rewards, terminations and step limit, observations equal
    but for x (obs[0])."""
    for name in ("Hopper", "Walker2d", "HalfCheetah"):
        task = mbpge.make_task(name, horizon=1000)
        ours, plain = task.make_env(), gym.make(task.env_id)
        assert plain.spec.max_episode_steps == 1000
        o1, _ = ours.reset(seed=3)
        o2, _ = plain.reset(seed=3)
        np.testing.assert_array_equal(o1[1:], o2)
        rng = np.random.default_rng(0)
        for _ in range(300):
            a = rng.uniform(-1, 1, task.act_dim)
            s1, r1, t1, u1, _ = ours.step(a)
            s2, r2, t2, u2, _ = plain.step(a)
            assert (r1, t1, u1) == (r2, t2, u2)
            np.testing.assert_array_equal(s1[1:], s2)
            if t1 or u1:
                o1, _ = ours.reset(seed=4)
                o2, _ = plain.reset(seed=4)


def test_an_imagined_rollout_reaches_1000_steps():
    task = mbpge.make_task("HalfCheetah", horizon=1000)  # never terminates
    starts = np.zeros((4, task.obs_dim))
    batch, info = imagine(
        DriftModel(0.0), task, policy_for(task), starts, 3, task.horizon, torch.Generator()
    )
    assert batch.lengths.tolist() == [1000, 1000, 1000] and info.steps == 3000
    assert bool(batch.bootstrap.all())  # truncated at the horizon, bootstrapped
    agent = mbpge.MBPGE(task, seed=0)
    assert agent.enrichment.horizon == 1000 and agent.enrichment.whole


def write_user_module(path):
    (path / "mbpge_user_envs.py").write_text(
        textwrap.dedent(
            """
            import gymnasium as gym
            gym.register(
                "MbpgeUser/Pendulum-v0",
                entry_point="gymnasium.envs.mujoco.inverted_pendulum_v5:InvertedPendulumEnv",
                max_episode_steps=25,
            )
            """
        )
    )


@pytest.mark.slow
def test_module_id_from_the_command_line(tmp_path):
    """``--task module:id`` imports the user's module in the training process (and in a fresh
    one for ``evaluate``); a failing import is one line and exit 2."""
    write_user_module(tmp_path)
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    cmd = [sys.executable, "-m", "mbpge.cli"]
    task = "mbpge_user_envs:MbpgeUser/Pendulum-v0"
    train = [*cmd, "train", "--algo", "mbpge", "--task", task, "--steps", "60"]
    train += ["--out", str(tmp_path / "runs"), "--no-progress", "--set", *TINY_MB]
    done = subprocess.run(train, env=env, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    folder = tmp_path / "runs" / task / "mbpge" / "seed0"
    record = yaml.safe_load((folder / "config.yaml").read_text())
    assert record["task"] == task and record["horizon"] == 25
    assert record["config"]["model"]["learn_reward"]  # a bare id: reward learned
    ev = subprocess.run(
        [*cmd, "evaluate", str(folder), "--episodes", "1"],
        env=env,
        capture_output=True,
        text=True,
        cwd=tmp_path,
    )
    assert ev.returncode == 0, ev.stderr
    bad = [*cmd, "config", "--task", "mbpge_no_such_module:X-v0"]
    done = subprocess.run(bad, env=env, capture_output=True, text=True, cwd=tmp_path)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "error: task 'mbpge_no_such_module:X-v0': importing module 'mbpge_no_such_module' "
        "failed (ModuleNotFoundError: No module named 'mbpge_no_such_module')"
    ]


def untimed(path):
    return [{k: v for k, v in r.items() if "time" not in k and k != "wall_s"} for r in rows(path)]


def test_the_periodic_evaluation_leaves_training_untouched_and_resumes(tmp_path):
    common = dict(algo="ppo", task="InvertedPendulum-v5", steps=1200, seed=0, horizon=50,
                  overrides={"t_min": 128, "hidden": [16]})  # fmt: skip

    def train(resume=False, **fields):
        spec = RunSpec(**{**common, **fields, "out": str(fields["out"])})
        return train_run(spec, resume=resume, progress=False, tensorboard=False)

    plain = train(out=tmp_path / "plain")
    evald = train(out=tmp_path / "eval", eval_every=300, eval_episodes=2)
    assert untimed(plain / "progress.csv") == untimed(evald / "progress.csv")
    evals = rows(evald / "evaluations.csv")
    steps = [int(float(r["real_steps"])) for r in evals]
    assert [s // 300 for s in steps] == [1, 2, 3, 4]  # one evaluation past each mark
    assert all(float(r["eval_length_mean"]) <= 50 for r in evals)
    assert not (plain / "evaluations.csv").exists()
    # stopped after its second checkpoint (resumed from it), the run rebuilds the same rows
    cut = train(out=tmp_path / "cut", eval_every=300, eval_episodes=2, checkpoint_every=3,
                    steps=700)  # fmt: skip
    (cut / "summary.json").unlink()  # as if it had been killed after its last checkpoint
    with open(cut / "evaluations.csv", "a") as f:
        f.write("99,9999,0,0,0,0\n")  # a row the checkpoint never saw
    train(out=tmp_path / "cut", eval_every=300, eval_episodes=2, resume=True)
    assert untimed(cut / "evaluations.csv") == untimed(evald / "evaluations.csv")
    assert untimed(cut / "progress.csv") == untimed(evald / "progress.csv")


def test_the_standard_plan_runs_ours_and_the_peers_at_1000_steps(tmp_path):
    from mbpge.running.launch import study_runs

    specs, notes = study_runs("standard", 2, 100_000, tmp_path)
    ours = [s for s in specs if not s.algo.startswith("sb3-")]
    peers = [s for s in specs if s.algo.startswith("sb3-")]
    tasks = ("Hopper", "Walker2d", "HalfCheetah")
    assert {(s.algo, s.task) for s in ours if s.label == s.algo} == {
        (a, t) for a in ("ppo", "mbpge", "mbpge-plus", "mbpge-plus-nr5") for t in tasks
    }
    tuned = {(s.task, s.label): s for s in ours if s.label != s.algo}
    assert set(tuned) == {
        ("HalfCheetah", "ppo-lowstd"),
        ("HalfCheetah", "mbpge-plus-nr5-lowstd"),
        *((t, "mbpge-plus-nr5-midstd") for t in tasks),
    }
    for t in tasks:  # one setting for every task
        s = tuned[t, "mbpge-plus-nr5-midstd"]
        _, mb = run_config(s.algo, s.overrides, t, horizon=1000)
        assert (mb.ppo.obs_norm, mb.ppo.init_std, mb.ppo.target_kl, mb.n_r) == (True, 0.6, 0.05, 5)
    _, ppo = run_config("ppo", tuned["HalfCheetah", "ppo-lowstd"].overrides, "HalfCheetah")
    assert ppo.obs_norm and ppo.init_std == 0.135 and ppo.target_kl is None
    s = tuned["HalfCheetah", "mbpge-plus-nr5-lowstd"]
    _, mb = run_config(s.algo, s.overrides, "HalfCheetah", horizon=1000)
    assert (mb.ppo.obs_norm, mb.ppo.init_std, mb.ppo.target_kl, mb.n_r) == (True, 0.135, 0.05, 5)
    assert {s.seed for s in specs} == {0, 1}
    assert all(s.horizon == 1000 and s.eval_every == 5000 for s in specs)
    pytest.importorskip("stable_baselines3")
    assert not notes and {s.algo for s in peers} == {"sb3-ppo", "sb3-sac"} and len(peers) == 12
    fig1, _ = study_runs("figure1", 1, 1000, tmp_path, ("Hopper",))
    assert all(s.horizon is None and s.eval_every is None for s in fig1)


def write_evals(folder, task, label, seed, points, wall_per_10k):
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(
        yaml.safe_dump({"algo": label, "label": label, "task": task, "seed": seed})
    )
    with open(folder / "evaluations.csv", "w") as f:
        f.write("iteration,real_steps,eval_return_mean\n")
        f.writelines(f"{i},{s},{r}\n" for i, (s, r) in enumerate(points))
    last = points[-1][0]
    (folder / "progress.csv").write_text(f"real_steps,wall_s\n{last},{wall_per_10k * last / 1e4}\n")


def test_the_standard_report_scores_every_run_by_its_evaluations(tmp_path):
    """Hand-made evaluations: returns at the marks interpolate between evaluations, the SB3
    PPO steps ratio is where the method's mean first reaches SB3 PPO's 100k mean."""
    from mbpge.reporting.standard import (
        comparison_table,
        load_eval_curves,
        on_marks,
        standard_table,
    )

    marks = [0, 25_000, 50_000, 75_000, 100_000]
    for seed, scale in ((0, 1.0), (1, 3.0)):  # sb3-ppo: a straight line to 100 (or 300)
        write_evals(
            tmp_path / f"p{seed}",
            "Hopper",
            "sb3-ppo",
            seed,
            [(m, scale * m / 1000) for m in marks],
            20.0,
        )
        # ours evaluate past the marks (at 25.5k etc.) and reach 200 at 50.5k
        write_evals(
            tmp_path / f"m{seed}",
            "Hopper",
            "mbpge-plus",
            seed,
            [(m + 500, min(4 * m / 1000, 200)) for m in marks],
            300.0,
        )
    curves = load_eval_curves([tmp_path])
    m0 = next(c for c in curves if c.label == "mbpge-plus" and c.seed == 0)
    v = on_marks(m0, np.array([25_000.0, 100_000.0, 101_000.0]))
    # between (500, 0) and (25.5k, 100); past the last evaluation (100.5k): no value
    np.testing.assert_allclose(v[:2], [100 * 24_500 / 25_000, 200.0])
    assert np.isnan(v[2])
    table = standard_table(curves, "Hopper")
    row = next(line for line in table.splitlines() if line.startswith("| sb3-ppo"))
    assert "| 2 | 50 [25, 75] | 100 [50, 150] | 150 [75, 225] | 200 [100, 300] |" in row
    # two seeds: their range, named; no IQM below 5 seeds
    assert row.rstrip().endswith("| - | - | 20 | min-max of 2 seeds |")
    mine = next(line for line in table.splitlines() if line.startswith("| mbpge-plus"))
    # sb3-ppo's 100k mean is 200; ours (mean 4 s / 1000 from 500 steps on) reaches it at 50.5k
    assert mine.rstrip().endswith("| - | 1.98 | 300 | min-max of 2 seeds |")  # 100k / 50.5k
    # against the peer: both of ours are 200 at 100k, sb3-ppo's 100 and 300: each of ours wins
    # one of its two pairs (P = 0.5) and every split of the four has the same means (p = 1)
    versus = comparison_table(curves, "Hopper")
    want = "| mbpge-plus | sb3-ppo | 2/2 | 200 / 200 | 0.50 (no CI below 5 seeds) | 1.00 |"
    assert want in versus
    assert "MBPO (published)" in table and "3315" in table


@pytest.mark.slow
def test_a_peer_run_writes_what_ours_write(tmp_path, caplog):
    pytest.importorskip("stable_baselines3")
    import tempfile

    from mbpge.config import ConfigError
    from mbpge.running.peers import train_peer

    sb3_tmp = set(Path(tempfile.gettempdir()).glob("SB3-*"))
    with caplog.at_level(logging.WARNING, logger="mbpge"):
        folder = train_peer("sb3-ppo", "Hopper", 1000, 0, tmp_path, eval_every=500, eval_episodes=2)
    assert "note: sb3-ppo trains whole rollouts of 512 steps: --steps 1000 trains 1024" in [
        r.getMessage() for r in caplog.records
    ]
    # SB3's logger made an empty /tmp/SB3-<time> folder per run (the QA probe of issue 52)
    assert set(Path(tempfile.gettempdir()).glob("SB3-*")) == sb3_tmp
    record = yaml.safe_load((folder / "config.yaml").read_text())
    assert record["env_id"] == "Hopper-v5" and record["horizon"] == 1000
    assert record["hyperparameters"]["learning_rate"] == 9.80828e-05
    assert "rl-baselines3-zoo" in record["hyperparameters_source"]
    assert set(record["versions"]) >= {"stable-baselines3", "gymnasium", "mujoco", "torch"}
    evals = rows(folder / "evaluations.csv")
    assert [int(r["real_steps"]) for r in evals] == [500, 1000]
    assert all(float(r["eval_length_mean"]) <= 1000 for r in evals)
    episodes = rows(folder / "progress.csv")
    assert sum(int(float(r["length_real_mean"])) for r in episodes) <= 1024
    # SB3 PPO trains whole rollouts: 1000 steps end at 1024, past the last evaluation (the
    # third QA pass: the summary gave that evaluation as the run's score); the summary scores
    # the final policy, as ours does
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["real_steps"] == 1024
    assert summary["eval_return_mean"] != float(evals[-1]["eval_return_mean"])
    before = (folder / "evaluations.csv").read_text()
    assert train_peer("sb3-ppo", "Hopper", 1000, 0, tmp_path, 500, 2) == folder  # skipped
    assert (folder / "evaluations.csv").read_text() == before
    with pytest.raises(ConfigError, match="other settings"):
        train_peer("sb3-ppo", "Hopper", 2048, 0, tmp_path, 500, 2)
    with pytest.raises(ConfigError, match="no tuned hyperparameters"):
        train_peer("sb3-sac", "Swimmer", 1024, 0, tmp_path)


def test_the_compounding_table_reaches_the_horizon():
    from mbpge.reporting.diagnostics import PREFIXES, prefixes_for

    assert prefixes_for(200) == PREFIXES  # the paper's tasks: the table as it was
    assert prefixes_for(1000)[-4:] == (300, 500, 750, 1000)
    assert prefixes_for(50)[-1] == 50


def test_the_committed_exploration_runs_are_the_plans():
    """The committed runs of the standard study's forms with ``set`` ran the config that ``mbpge
    reproduce standard`` gives them, so the one command remakes them."""

    from mbpge.config import config_from_dict
    from mbpge.running.launch import study_runs
    from mbpge.running.spec import plain

    runs = STANDARD
    specs, _ = study_runs("standard", 1, 100_000, "/tmp/x")
    # the forms with settings of their own: the tuned ones and plain ppo (pinned to PPO's
    # settings before its long-episode base); the peers have no overrides
    tuned = [s for s in specs if s.overrides]
    assert len(tuned) == 5 + 3  # ppo on each of the 3 tasks
    for spec in tuned:
        _, config = run_config(spec.algo, spec.overrides, spec.task, "cpu", horizon=1000)
        records = sorted((runs / spec.task / spec.label).glob("seed*/config.yaml"))
        assert records, (spec.task, spec.label)  # each is committed
        for path in records:
            recorded = yaml.safe_load(path.read_text())
            assert recorded["algo"] == spec.algo and recorded["horizon"] == 1000
            # read as resume reads a record: keys added since (off by default) take defaults
            stored = config_from_dict(type(config), recorded["config"])
            assert plain(dataclasses.asdict(stored)) == plain(dataclasses.asdict(config)), path
