"""The tables (``mbpge.reporting.tables``) and statistics against curves whose answers are known by
hand."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from mbpge.reporting.loading import Run, find_runs
from mbpge.reporting.statistics import efficiency_ratio, steps_to_reach
from mbpge.reporting.tables import (
    diagnostics_table,
    report,
    sample_efficiency_table,
    upscale_table,
)


def linear_run(algo: str, seed: int, slope: float, upscale: float = 1.0, task: str = "Hopper"):
    """A run with one episode per 1k-step iteration whose return is ``slope * real steps``."""
    steps = np.arange(1_000, 101_000, 1_000, dtype=float)
    cols = {
        "real_steps": steps,
        "total_steps": upscale * steps,
        "return_real_mean": slope * steps,
        "n_real": np.ones_like(steps),
        "wall_s": steps / 1_000,
    }
    return Run(Path(f"{task}/{algo}/seed{seed}"), task, algo, seed, cols)


def test_steps_to_reach_is_the_first_crossing():
    grid = np.array([0.0, 10.0, 20.0, 30.0])
    assert steps_to_reach(grid, np.array([0.0, 5.0, 3.0, 9.0]), 4.0) == 10.0
    assert steps_to_reach(grid, np.array([0.0, 1.0, 2.0, 3.0]), 4.0) == np.inf


def test_efficiency_ratio_of_a_method_twice_as_fast_is_two():
    grid = np.linspace(0.0, 100.0, 101)
    base, fast = grid[None, :] / 100.0, grid[None, :] / 50.0  # reaches 1 at 100 and at 50
    target, n_base, n_fast, ratio = efficiency_ratio(grid, base, fast)
    assert (target, n_base, n_fast, ratio) == (1.0, 100.0, 50.0, 2.0)
    assert efficiency_ratio(grid, base, grid[None, :] / 200.0)[3] == 0.0  # never reaches it


def test_efficiency_ratio_counts_a_curve_at_the_target_from_the_start_at_the_first_grid_step():
    # a resample whose R* is below the other method's start: it reaches R* "at once", counted
    # at the grid's first point after 0 (1.0 here), so the ratio is finite (was a 0 division)
    grid = np.linspace(0.0, 100.0, 101)
    base, high = grid[None, :] / 100.0, np.full((1, 101), 5.0)
    assert efficiency_ratio(grid, base, high) == (1.0, 100.0, 1.0, 100.0)
    assert efficiency_ratio(grid, high, high)[3] == 1.0  # both there from the start: equal


def test_sample_efficiency_table_gives_the_hand_computed_ratio():
    # PPO's 5 seeds have mean slope 1.05e-3 (target 105 at 100k); MBPGE's mean curve (slope
    # 2e-3) reaches 105 at 52.5k; PPO's mean curve at 100k: ratio 100/52.5 = 1.90
    runs = [linear_run("ppo", i, s * 1e-3) for i, s in enumerate((1.0, 1.05, 1.1, 0.95, 1.15))]
    runs += [linear_run("mbpge", i, s * 1e-3) for i, s in enumerate((1.9, 2.0, 2.1, 1.95, 2.05))]
    runs += [linear_run("trpo", 0, 0.5e-3)]
    table = sample_efficiency_table(runs, at=100_000, window=1, n_boot=200)
    row = next(line for line in table.splitlines() if "| mbpge |" in line)
    cells = [c.strip() for c in row.split("|")[1:-1]]
    assert cells[:6] == ["Hopper", "mbpge", "5/5", "105", "100,000", "52,500"]
    assert cells[6].startswith("1.90 [")
    lo, hi = (float(v) for v in cells[6].split("[")[1].rstrip("]").split(","))
    assert 1.6 < lo <= 1.90 <= hi < 2.3
    assert cells[7] == "100%"
    trpo = next(line for line in table.splitlines() if "| trpo |" in line)
    # one seed: the ratio alone, no interval
    assert "not reached by 100,000" in trpo and "(no CI below 5 seeds) | - |" in trpo


def test_a_sample_efficiency_cell_does_not_depend_on_the_other_runs_in_the_table():
    def mbpge_row(table):
        return next(line for line in table.splitlines() if "| Hopper | mbpge |" in line)

    hopper = [linear_run("ppo", s, (1.0 + 0.1 * s) * 1e-3) for s in range(5)]
    hopper += [linear_run("mbpge", s, (1.8 + 0.2 * s) * 1e-3) for s in range(5)]
    others = [linear_run("ppo", s, 1e-3 * (1 + s), task="Ant") for s in range(3)]
    others += [linear_run("trpo", s, 1e-3 * (2 - 0.3 * s), task="Ant") for s in range(3)]
    alone = sample_efficiency_table(hopper, at=100_000, window=1, n_boot=200)
    beside = sample_efficiency_table(others + hopper, at=100_000, window=1, n_boot=200)
    assert "| Ant | trpo |" in beside  # a cell that resamples before Hopper's
    assert mbpge_row(alone) == mbpge_row(beside)


def test_upscale_table_reads_total_over_real_and_the_papers_factor():
    runs = [linear_run("mbpge", s, 1e-3, upscale=u) for s, u in enumerate((3.0, 5.0))]
    runs.append(linear_run("ppo", 0, 1e-3))
    table = upscale_table(runs, at=100_000)
    assert "| Hopper | mbpge | 2 | 4.00 [3.00, 5.00] | 10.62 | min-max of 2 seeds |" in table
    assert "ppo" not in table  # only the model-based enrichment has an upscale


@pytest.mark.slow
def test_report_has_every_table():
    runs = [linear_run("ppo", s, 1e-3) for s in range(2)] + [linear_run("mbpge", 0, 2e-3)]
    text = report(runs, at=(50_000, 100_000), window=1)
    for title in ("Return, upscale and cost", "Sample efficiency", "Upscale", "rliable"):
        assert title in text
    # each table holds the hand-known values: returns are slope x steps, mbpge twice as fast
    assert "| Hopper | ppo | 2 | 50 [50, 50] | 100 [100, 100] | 1.00 | 10.0 |" in text
    assert "| Hopper | mbpge | 1 | 100 [100, 100] | 200 [200, 200] | 1.00 | 10.0 |" in text
    assert "| Hopper | mbpge | 1/2 | 100 | 100,000 | 50,000 | 2.00 (no CI below 5 seeds) |" in text
    assert "| Hopper | mbpge | 1 | 1.00 [1.00, 1.00] | 10.62 |" in text  # upscale vs Fig. 1e
    assert "| Hopper | mbpge | 1 | 100000 | 200.0 | 200.0 [200.0, 200.0] | 1.00 " in text


def test_diagnostics_table_gives_the_first_and_last_quarter_medians():
    run = linear_run("mbpge", 0, 1e-3)
    n = len(run.col("real_steps"))  # 100 iterations: quarters of 25
    ramp = np.repeat([0.2, 0.4, 0.6, 0.8], n // 4)
    run.columns.update(
        return_ratio=ramp,
        n_fict_k=np.repeat([2.0, 4.0, 6.0, 14.0], n // 4),
        n_real_k=np.ones(n),
        model_rmse_normalized=1 - ramp,
        model_coverage_1sigma=np.full(n, 0.68),
        model_coverage_2sigma=np.full(n, np.nan),  # not logged: no value, no crash
    )
    table = diagnostics_table([run, linear_run("ppo", 0, 1e-3)])
    assert (
        "| Hopper | mbpge | 1 | 0.20 / 0.80 | 2.00 / 14.00 | 0.80 / 0.20 | 0.68 / 0.68 "
        "| n/a / n/a |" in table
    )
    assert "| ppo |" not in table  # model-free runs log no eq. 16 ratio


def write_run(folder: Path, algo: str, label: str, config: dict) -> None:
    folder.mkdir(parents=True)
    meta = {"algo": algo, "label": label, "task": "Hopper", "seed": 0, "config": config}
    (folder / "config.yaml").write_text(yaml.safe_dump(meta))
    (folder / "progress.csv").write_text("real_steps,return_real_mean\n100,1.0\n")


def test_label_by_names_runs_by_their_resolved_config_value(tmp_path):
    # a default run (label "mbpge", alpha resolved to 1.0) and a --set alpha=0.6 run, as in Fig. 2
    write_run(tmp_path / "a", "mbpge", "mbpge", {"alpha": 1.0, "model": {"preset": "fast"}})
    write_run(tmp_path / "b", "mbpge", "mbpge-alpha0.6", {"alpha": 0.6})
    write_run(tmp_path / "c", "ppo", "ppo", {"ppo": {"lr": 3e-4}})
    assert [r.algo for r in find_runs([tmp_path])] == ["mbpge", "mbpge-alpha0.6", "ppo"]
    labels = [r.algo for r in find_runs([tmp_path], label_by="alpha")]
    assert labels == ["mbpge-alpha1", "mbpge-alpha0.6", "ppo"]  # ppo has no alpha: unchanged
    nested = [r.algo for r in find_runs([tmp_path], label_by="model.preset")]
    assert nested == ["mbpge-presetfast", "mbpge-alpha0.6", "ppo"]


def test_one_bootstrap_and_one_table_writer():
    from mbpge.reporting.statistics import bootstrap, bootstrap_band
    from mbpge.reporting.tables import markdown_table

    a, b = np.array([[1.0], [2.0], [3.0]]), np.array([[10.0], [20.0]])
    draws = bootstrap(lambda x, y: float(x.sum() + y.sum()), [a, b], 4, np.random.default_rng(7))
    rng = np.random.default_rng(7)  # by hand: group after group, per resample
    want = []
    for _ in range(4):
        i, j = rng.integers(0, 3, 3), rng.integers(0, 2, 2)
        want.append(a[i].sum() + b[j].sum())
    np.testing.assert_array_equal(draws, want)
    mean, lo, hi = bootstrap_band(np.array([[5.0, 1.0]] * 4))  # identical seeds: no spread
    np.testing.assert_array_equal([mean, lo, hi], [[5.0, 1.0]] * 3)
    assert markdown_table(["x", "y"], [["1", "2"]]) == "| x | y |\n|---|---|\n| 1 | 2 |\n"


def test_an_interval_of_fewer_than_5_seeds_is_their_range_and_says_so():
    from mbpge.reporting.statistics import seed_band

    band = seed_band([3.0, 1.0, 2.0, np.nan])  # a seed that has not reached the mark: left out
    assert (band.point, band.lo, band.hi, band.n) == (2.0, 1.0, 3.0, 3)
    assert band.statistic == "min-max of 3 seeds" and band.cell() == "2 [1, 3]"
    five = seed_band([1.0, 2.0, 3.0, 4.0, 10.0])
    assert five.statistic.startswith("95% stratified bootstrap CI of the mean, 5 seeds")
    assert "seed 0" in five.statistic  # the bootstrap's seed is fixed and printed
    assert five.point == 4.0 and 1.0 <= five.lo < 4.0 < five.hi <= 10.0
    assert seed_band([1.0, 2.0, 3.0, 4.0, 10.0]) == five  # the same seed: the same interval
    iqm = seed_band([0.0, 0.0, 1.0, 2.0, 3.0, 10.0, 10.0, 100.0], "IQM")
    # the mean of the middle half, 1, 2, 3, 10: not the median (2.5) nor the mean (15.75)
    assert iqm.point == pytest.approx(4.0)


def test_the_iqm_interval_is_the_iqm_s_not_the_mean_s():
    """12 seeds, one far out: the IQM's bootstrap interval stays near the others (a resample
    needs 4 copies of the outlier, under 2% of them, to move it), the mean's reaches past 100
    (issue 51: an interval of the IQM computed on the mean passed)."""
    from mbpge.reporting.statistics import seed_band

    v = [*map(float, range(1, 12)), 1000.0]
    iqm, mean = seed_band(v, "IQM"), seed_band(v)
    assert iqm.statistic.startswith("95% stratified bootstrap CI of the IQM, 12 seeds")
    assert iqm.point == pytest.approx(6.5)  # the mean of 4..9
    assert iqm.lo < iqm.point < iqm.hi < 20.0
    assert mean.hi > 100.0


def test_every_bootstrap_interval_is_the_same_whatever_the_global_numpy_state():
    """rliable 1.2 draws its resamples from the global ``np.random``; ours come from the seeded
    generator, so a report prints the same interval in any process."""
    from mbpge.reporting.statistics import aggregate_iqm, compare, profile_intervals, seed_band

    five, other = [1.0, 2.0, 3.0, 4.0, 10.0], [2.0, 2.5, 6.0, 7.0, 9.0]
    table = np.random.default_rng(3).random((5, 3))

    def draw():
        return (
            seed_band(five, "IQM"),
            compare(five, other),
            aggregate_iqm(table),
            profile_intervals({"a": table}, np.linspace(0.0, 1.0, 5))["a"].tolist(),
        )

    np.random.seed(1)  # noqa: NPY002 (the global state is what is under test)
    first = draw()
    np.random.seed(2)  # noqa: NPY002
    assert draw() == first
    assert compare(five, other).lo < compare(five, other).p_improve < compare(five, other).hi


def test_probability_of_improvement_and_the_exact_permutation_p_on_hand_cases():
    from mbpge.reporting.statistics import compare, permutation_p

    # 3 against 3, completely apart: 2 of the 20 splits are as extreme (p = 0.10, the least
    # two 3-seed groups can give) and every seed of a beats every seed of b
    c = compare([4.0, 5.0, 6.0], [1.0, 2.0, 3.0])
    assert c.p_value == pytest.approx(0.1) and c.p_improve == 1.0 and np.isnan(c.lo)
    assert c.improve_cell() == "1.00 (no CI below 5 seeds)"
    # the Hopper case (mbpge-plus-nr5-midstd vs SB3 SAC at 100k): p = 0.90; a seed of
    # the first beats one of the second in 5 of the 9 pairs
    a, b = [435.0, 1538.0, 2960.0], [347.0, 697.0, 3061.0]
    assert permutation_p(a, b) == pytest.approx(0.9)
    assert compare(a, b).p_improve == pytest.approx(5 / 9)
    # ties count half; 5 seeds each: an interval that contains the point
    c = compare([1.0, 2.0, 3.0, 4.0, 5.0], [1.0, 2.0, 3.0, 4.0, 5.0])
    assert c.p_improve == 0.5 and c.p_value == 1.0 and c.lo <= 0.5 <= c.hi
    apart = compare([6.0, 7.0, 8.0, 9.0, 10.0], [1.0, 2.0, 3.0, 4.0, 5.0])
    assert apart.p_value == pytest.approx(2 / 252) and apart.lo == apart.hi == 1.0


def test_the_aggregate_iqm_is_over_every_run_of_every_task():
    from mbpge.reporting.statistics import aggregate_iqm

    scores = np.array([[0.0, 1.0], [2.0, 7.0], [4.0, 100.0]])  # 3 seeds x 2 tasks
    band = aggregate_iqm(scores)
    # middle half of 0, 1, 2, 4, 7, 100 (scipy's trim: 1 off each end): 1, 2, 4, 7 -> 3.5, not
    # the median 3
    assert band.point == pytest.approx(3.5)
    assert (band.lo, band.hi) == (0.0, 100.0) and band.statistic.startswith("min-max of 6 runs")


def test_the_aggregate_bootstrap_resamples_within_each_task():
    """Task A scores 0 on every seed, task B 1: a resample stratified by task always holds five
    of each, so the IQM is 0.5 in every one and the interval has no width; resampling the ten
    runs as one pool would move it (issue 51: an unstratified bootstrap passed)."""
    from mbpge.reporting.statistics import aggregate_iqm

    band = aggregate_iqm(np.array([[0.0, 1.0]] * 5))
    assert band.statistic.startswith("95% stratified bootstrap CI")
    assert band.point == band.lo == band.hi == 0.5


def test_the_probability_of_improvement_is_rliable_s_value_for_value():
    """Ours counts the Mann-Whitney U with NumPy (rliable asks SciPy per task, the slow part
    of a report's 2000 resamples): the same float on runs x tasks arrays with ties, equal
    arrays and uneven run counts."""
    from rliable import metrics

    from mbpge.reporting.statistics import probability_of_improvement

    rng = np.random.default_rng(0)
    for n, m, tasks in ((5, 5, 1), (3, 7, 1), (5, 4, 3), (8, 8, 2)):
        for _ in range(20):
            x = rng.integers(0, 6, (n, tasks)).astype(float)  # small integers: many ties
            y = rng.integers(0, 6, (m, tasks)).astype(float)
            assert probability_of_improvement(x, y) == metrics.probability_of_improvement(x, y)
    same = rng.normal(size=(5, 2))
    assert probability_of_improvement(same, same) == 0.5


def test_the_finite_mean_leaves_out_nan_and_inf_without_a_warning():
    """A run with damaged logs made every report print NumPy's "Mean of empty slice" (the QA
    probe of issue 52)."""
    import warnings

    from mbpge.reporting.statistics import finite_mean

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.isnan(finite_mean([np.nan, np.inf])) and np.isnan(finite_mean([]))
        assert finite_mean([1.0, np.nan, 3.0, -np.inf]) == 2.0


def test_a_run_whose_first_point_is_past_the_common_step_is_scored_at_its_own_end():
    """QA (issue 52): a 2-iteration ppo run ends at 2,000 real steps, an mbpge run's first
    iteration ends at 3,000: the final-return table scored mbpge at 2,000 as NaN ("1 seed",
    "min-max of 0 seeds"). It is scored at its own final step and not compared with ppo."""
    from mbpge.reporting.tables import rliable_table

    ppo = linear_run("ppo", 0, 1e-3)
    ppo.columns = {k: v[:2] for k, v in ppo.columns.items()}  # 1,000 and 2,000 real steps
    late = linear_run("mbpge", 0, 1e-3)
    late.columns = {k: v[2:5] for k, v in late.columns.items()}  # 3,000 to 5,000
    table = rliable_table([ppo, late], window=1)
    row = "| Hopper | mbpge | 1 | 5000 | 5.0 | 5.0 [5.0, 5.0] | n/a (scored at another step"
    assert row in table
    assert "| Hopper | ppo | 1 | 2000 | 2.0 |" in table
    assert "nan" not in table


def test_a_mark_before_the_runs_first_points_gives_no_row_rather_than_nan_or_an_extrapolation():
    """QA (issue 52): ``plot --at 1000`` on runs whose first iteration ends at 2,200 and 3,000
    real steps printed a target of nan, steps of inf and an upscale of total / mark."""
    ppo = linear_run("ppo", 0, 1e-3)
    late = linear_run("mbpge", 0, 1e-3, upscale=1.07)
    for run in (ppo, late):
        run.columns = {k: v[2:] for k, v in run.columns.items()}  # first point at 3,000
    assert sample_efficiency_table([ppo, late], at=1_000, window=1).count("\n") == 2  # header only
    assert upscale_table([ppo, late], at=1_000).count("\n") == 2
    assert "| Hopper | mbpge | 1 | 1.07 [1.07, 1.07] |" in upscale_table([ppo, late], at=50_000)


def test_a_bar_in_a_label_is_escaped_so_the_cells_stay_in_their_columns():
    from mbpge.reporting.tables import markdown_table

    table = markdown_table(["task", "algo"], [["Hopper", "x|y"]])
    assert table.splitlines()[-1] == "| Hopper | x\\|y |"


def test_markup_in_a_label_is_escaped_in_every_table_and_plain_names_are_kept():
    """The third QA pass: ``*``, backticks and ``<`` in a label went into the tables raw (bold
    text, code, an HTML tag); only ``|`` was escaped. An underscore inside a word is not markup
    (``mbpge_plus`` must stay as it is: the committed tables hold such labels)."""
    from mbpge.reporting.tables import markdown_text, summary_table

    assert markdown_text("mbpge_plus-n_r3") == "mbpge_plus-n_r3"
    assert markdown_text("_x_ *b* `c` <i>") == "\\_x\\_ \\*b\\* \\`c\\` \\<i\\>"
    assert markdown_text("[l](u) &lt; ~~s~~ a\\b") == "\\[l\\](u) \\&lt; \\~\\~s\\~\\~ a\\\\b"
    run = linear_run("<b>*x*</b>", 0, 1e-3)
    row = summary_table([run], at=(50_000,), window=1).splitlines()[-1]
    assert row.startswith("| Hopper | \\<b\\>\\*x\\*\\</b\\> | 1 |")


def test_a_run_without_total_steps_has_no_upscale_rather_than_nan():
    """The third QA pass: an SB3 peer's run logs no total_steps; its upscale cell said nan."""
    from mbpge.reporting.tables import summary_table

    peer = linear_run("sb3-ppo", 0, 1e-3)
    del peer.columns["total_steps"]
    row = summary_table([peer], at=(50_000,), window=1).splitlines()[-1]
    assert row.startswith("| Hopper | sb3-ppo | 1 | 50 [50, 50] | n/a |") and "nan" not in row


def test_a_dollar_in_a_label_is_a_dollar_in_the_figure_and_the_table(tmp_path):
    """The fourth QA pass: a run labelled ``$^$`` made ``plot`` fail in matplotlib's mathtext
    parser (and ``$x$`` became an italic x); GitHub renders ``$x$`` in a table as math."""
    import matplotlib.image

    from mbpge.reporting.plots import plot_curves
    from mbpge.reporting.tables import markdown_text

    runs = [linear_run("$^$", 0, 1e-3), linear_run("$}$", 0, 2e-3), linear_run("ppo", 0, 1e-3)]
    out = plot_curves(runs, tmp_path / "c.png", window=1)
    assert matplotlib.image.imread(out).shape[2] in (3, 4)  # a PNG, written whole
    assert markdown_text("$x$ :x: @u") == "\\$x\\$ \\:x\\: \\@u"


def test_a_step_count_is_titled_in_thousands_without_an_exponent():
    from mbpge.reporting.tables import in_thousands

    assert [in_thousands(s) for s in (25_000, 12_500, 100, 10**12)] == [
        "25k", "12.5k", "0.1k", "1000000000k"
    ]  # fmt: skip
