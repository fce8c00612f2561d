"""The compounding-error diagnostic (issue 23): prefix returns by hand, and `mbpge diagnose`
end to end on a tiny run."""

from pathlib import Path

import numpy as np
import pytest

from conftest import TINY_MB
from mbpge.cli import main
from mbpge.reporting.diagnostics import prefix_returns


def test_prefix_returns_by_hand():
    r = np.array([[1.0, 2.0, 3.0], [-1.0, 5.0, 7.0]])
    m = np.array([[True, True, True], [True, True, False]])  # the second ended after 2 steps
    np.testing.assert_array_equal(prefix_returns(r, m), [[1, 3, 6], [-1, 4, 4]])


@pytest.mark.slow
def test_diagnose_cli_end_to_end(tmp_path, capsys):
    args = ["train", "--algo", "mbpge", "--steps", "400", "--out", str(tmp_path), "--no-progress"]
    assert main([*args, "--set", *TINY_MB]) == 0
    run = tmp_path / "Hopper" / "mbpge" / "seed0"
    out = tmp_path / "diag"
    argv = ["diagnose", str(run), "--episodes", "3", "--copies", "2", "--out", str(out)]
    assert main(argv) == 0
    text = Path(f"{out}.md").read_text()
    assert Path(f"{out}.png").stat().st_size > 0
    rows = [line for line in text.splitlines() if line.startswith("| 1 |")]
    assert len(rows) == 1
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    assert float(cells[1]) > 0 and float(cells[5]) > 0  # a real return, a finite state error
    assert main(["diagnose", str(tmp_path), "--out", str(out)]) == 2  # not a run folder
    ppo = ["train", "--algo", "ppo", "--steps", "200", "--out", str(tmp_path), "--no-progress"]
    assert main([*ppo, "--set", "t_min=128", "hidden=[8]"]) == 0
    assert main(["diagnose", str(tmp_path / "Hopper" / "ppo" / "seed0")]) == 2


def test_log_diagnosis_by_hand():
    from mbpge.reporting.diagnostics import log_diagnosis_table
    from mbpge.reporting.loading import Run

    n = 16  # 4 iterations per quarter, window 2: one gain per quarter
    cols = {
        "real_steps": np.arange(1, n + 1) * 100.0,
        "fict_steps_iter": np.full(n, 300.0),
        "real_steps_iter": np.full(n, 100.0),
        "return_ratio": np.full(n, 0.5),
        # real return climbs by 1 per iteration, the imagined one by 2
        "return_real_mean": np.arange(n, dtype=float),
        "return_fict_mean": 2.0 * np.arange(n),
    }
    run = Run(Path("x"), "Hopper", "mbpge", 0, cols)
    rows = log_diagnosis_table([run], windows_per_run=8)[2:]
    assert len(rows) == 4
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    # share 300 / 400; gains over a window of 2 iterations: real 2, imagined 4
    assert cells[4:8] == ["0.75", "0.50", "4.0", "2.0"]


def test_update_size_table_by_hand():
    from mbpge.reporting.diagnostics import update_size_table
    from mbpge.reporting.loading import Run

    n = 10
    cols = {
        "real_steps": np.arange(1, n + 1) * 1000.0,
        "iteration": np.arange(1, n + 1, dtype=float),
        "policy_std": np.linspace(1.0, 0.1, n),
        "approx_kl": np.arange(n, dtype=float),
        "clip_fraction": np.full(n, 0.25),
        "explained_variance": np.full(n, 0.5),
    }
    rows = update_size_table([Run(Path("x"), "Hopper", "mbpge", 0, cols)], at=(5000, 20000), last=2)
    assert len(rows) == 3  # header, separator, 5k (20k is past the run's end)
    cells = [c.strip() for c in rows[2].strip("|").split("|")]
    # at 5k: iteration 5, std 0.6, KL mean of iterations 4-5 = (3 + 4) / 2
    assert cells[3:9] == ["5,000", "5", "0.600", "3.5000", "0.250", "0.50"]


def test_updates_so_far_counts_every_ppo_update_not_the_iterations():
    """A form with several PPO updates per iteration (``ppo_updates`` logged, or a fixed
    ``updates_per_iteration``) shows its updates, not its iterations, in the update table."""
    from mbpge.reporting.diagnostics import update_size_table
    from mbpge.reporting.loading import Run

    n = 4
    cols = {
        "real_steps": np.arange(1, n + 1) * 1000.0,
        "iteration": np.arange(1, n + 1, dtype=float),
        "policy_std": np.full(n, 0.5),
        "approx_kl": np.zeros(n),
        "clip_fraction": np.zeros(n),
        "explained_variance": np.zeros(n),
    }
    logged = Run(Path("x"), "Hopper", "a", 0, {**cols, "ppo_updates": np.array([2.0, 3, 1, 4])})
    fixed = Run(Path("y"), "Hopper", "b", 0, cols, config={"updates_per_iteration": 4})
    plain = Run(Path("z"), "Hopper", "c", 0, cols, config={"updates_per_iteration": None})
    assert logged.updates_so_far().tolist() == [2, 5, 6, 10]
    assert fixed.updates_so_far().tolist() == [4, 8, 12, 16]
    assert plain.updates_so_far().tolist() == [1, 2, 3, 4]
    rows = update_size_table([logged, fixed, plain], at=(3000,), last=1)
    assert [[c.strip() for c in r.strip("|").split("|")][4] for r in rows[2:]] == ["6", "12", "3"]


def test_log_diagnosis_reads_the_real_return_of_the_same_starts_where_logged():
    """A branched run logs the whole-episode real return (10x larger) and the real H-step
    return of the imagined rollouts' starts; the gains compare the imagined return with the
    latter, never with the whole return."""
    from mbpge.reporting.diagnostics import log_diagnosis_table
    from mbpge.reporting.loading import Run

    n = 16
    cols = {
        "real_steps": np.arange(1, n + 1) * 100.0,
        "fict_steps_iter": np.full(n, 300.0),
        "real_steps_iter": np.full(n, 100.0),
        "return_ratio": np.full(n, 0.5),
        "return_real_mean": 10.0 * np.arange(n),  # whole episodes: gains of 20 per window
        "return_real_compared": np.arange(n, dtype=float),  # gains of 2 per window
        "return_fict_mean": 2.0 * np.arange(n),
    }
    rows = log_diagnosis_table([Run(Path("x"), "Hopper", "mbpge", 0, cols)], 8)[2:]
    cells = [c.strip() for c in rows[0].strip("|").split("|")]
    assert cells[6:8] == ["4.0", "2.0"]


def test_optimism_table_by_hand():
    """Quarter by quarter: imagined minus real return of the same starts, relative to the
    quarter's mean |real| (a ratio of means: 2 / 100 here, where a mean of ratios would be
    dominated by the real return 1), the share of iterations above, and the update's own
    columns; the gradient cosine is n/a where the run did not log it."""
    from mbpge.reporting.diagnostics import optimism_table
    from mbpge.reporting.loading import Run

    real = np.array([1.0, 199.0, 100.0, 100.0, 10, 10, 10, 10, 10, 10, 10, 10, 10, 10, 10, 10])
    fict = real + np.array([2.0, 2.0, 2.0, 2.0, -1, -1, -1, 3, 0, 0, 0, 0, 5, 5, 5, 5])
    cols = {
        "real_steps": np.arange(1, 17) * 100.0,
        "return_real_mean": 10 * real,
        "return_real_compared": real,
        "return_fict_mean": fict,
        "policy_std": np.linspace(1.0, 0.25, 16),
        "approx_kl": np.full(16, 0.02),
        "clip_fraction": np.full(16, 0.1),
    }
    rows = optimism_table([Run(Path("x"), "Hopper", "mbpge", 0, cols)])[2:]
    cells = [[c.strip() for c in r.strip("|").split("|")] for r in rows]
    assert cells[0][4:7] == ["+2.0", "+2.0%", "1.00"]
    assert cells[1][4:7] == ["+0.0", "+0.0%", "0.25"]  # (-1 -1 -1 +3) / 4, one of 4 above
    assert cells[2][6] == "0.00" and cells[3][4:7] == ["+5.0", "+50.0%", "1.00"]
    assert cells[0][10] == "n/a"
    logged = Run(Path("y"), "Hopper", "mbpge", 1, {**cols, "grad_cosine": np.full(16, 0.25)})
    assert optimism_table([logged])[2].rstrip("|").split("|")[-1].strip() == "0.250"
