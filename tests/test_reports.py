"""The reports of run folders: the standard benchmark's (``plot --evaluations``,
``mbpge.reporting.standard``) and the learning-curve report (plain ``plot``), which pool a
method's seeds only where the runs are comparable (``mbpge.reporting.loading.pooled``,
``horizons_apart``); damaged folders are skipped by name; every committed report regenerates."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
import yaml

from conftest import STANDARD, one_line
from mbpge.cli import main


def copy_run(root: Path, run: str, to: str | None = None, **record) -> Path:
    """A committed run copied under ``root`` (at ``to``), its record's fields set to ``record``."""
    folder = root / (to or run)
    shutil.copytree(STANDARD / run, folder)
    if record:
        meta = yaml.safe_load((folder / "config.yaml").read_text())
        meta.update(record)
        (folder / "config.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))
    return folder


def test_the_standard_report_puts_each_horizon_in_its_own_table(tmp_path):
    """A 200-step ppo beside a 1000-step ppo and sb3-ppo: two tables, each naming its horizon;
    the published (1000-step) rows and the sb3-ppo steps ratio only in the 1000-step one."""
    root = tmp_path / "runs"
    copy_run(root, "Hopper/ppo/seed0")
    copy_run(root, "Hopper/sb3-ppo/seed0")
    copy_run(root, "Hopper/ppo/seed1", "short/Hopper/ppo/seed1", horizon=200)
    assert main(["plot", str(root), "--evaluations", "--out", str(tmp_path / "rep")]) == 0
    long = (tmp_path / "rep" / "Hopper-h1000.md").read_text()
    short = (tmp_path / "rep" / "Hopper-h200.md").read_text()
    assert long.startswith("# Hopper, 1000-step episodes") and "MBPO (published)" in long
    assert short.startswith("# Hopper, 200-step episodes") and "(published)" not in short
    assert "No published rows: they are at 1000-step episodes, these runs at 200" in short
    assert "| ppo | 1 |" in long and "| ppo | 1 |" in short  # one seed each, not pooled
    assert "| sb3-ppo |" not in short and "| ppo | sb3-ppo |" not in short  # no row, no test
    assert "| ppo | sb3-ppo |" in long
    assert not (tmp_path / "rep" / "Hopper.md").exists()


def test_the_standard_report_keeps_other_settings_apart_and_counts_a_seed_once(tmp_path):
    root = tmp_path / "runs"
    copy_run(root, "Hopper/ppo/seed0")
    copy_run(root, "Hopper/ppo/seed0", "other/Hopper/ppo/seed0", eval_episodes=2)
    assert main(["plot", str(root), "--evaluations", "--out", str(tmp_path / "rep")]) == 0
    table = (tmp_path / "rep" / "Hopper.md").read_text()
    assert table.startswith("# Hopper, 1000-step episodes")
    assert "| ppo (10 eval episodes) | 1 |" in table and "| ppo (2 eval episodes) | 1 |" in table
    assert "Note: Hopper ppo: runs of 2 different settings" in table and "(1000-step)" in table
    shutil.rmtree(root / "other")
    copy_run(root, "Hopper/ppo/seed0", "again/Hopper/ppo/seed0")  # the same run twice
    assert main(["plot", str(root), "--evaluations", "--out", str(tmp_path / "rep2")]) == 0
    table = (tmp_path / "rep2" / "Hopper.md").read_text()
    assert "| ppo | 1 |" in table and "seed 0 twice" in table


def test_the_learning_curve_report_splits_horizons_and_counts_a_copied_run_once(tmp_path, capsys):
    """Plain ``plot``: a task's runs of two horizons become two tasks, so no row pools them and
    no P(algo > ppo) compares them; a run copied into a second folder is one seed."""
    root = tmp_path / "runs"
    copy_run(root, "Hopper/ppo/seed0")
    copy_run(root, "Hopper/ppo/seed0", "copy/Hopper/ppo/seed0")
    copy_run(root, "Hopper/sb3-ppo/seed0", horizon=200)
    copy_run(root, "Hopper/sb3-ppo/seed1", horizon=200)
    md = tmp_path / "t.md"
    assert main(["plot", str(root), "--out", str(tmp_path / "c.png"), "--table", str(md)]) == 0
    table = md.read_text()
    assert "Note: Hopper: runs at horizons 200, 1000 are reported as separate tasks." in table
    assert "seed 0 twice" in table and "Note:" in capsys.readouterr().err
    rows = [line for line in table.splitlines() if line.startswith("| Hopper")]
    assert any(r.startswith("| Hopper (horizon 1000) | ppo | 1 |") for r in rows), rows
    assert any(r.startswith("| Hopper (horizon 200) | sb3-ppo | 2 |") for r in rows), rows
    # sb3-ppo is never compared with a ppo of another horizon
    assert not any("sb3-ppo" in r and "(horizon 1000)" in r for r in rows), rows


BEYOND = STANDARD.parents[1]
REPORTS = {
    "standard": ["standard/runs"],
    "standard_exploration": ["standard_exploration/runs"],
    "standard_screen": ["standard_screen/runs"],
    "base": ["base/runs", "model_use/confirm/runs/*/sb3-ppo", "standard/runs/*/sb3-ppo"],
    "base/confirm": ["base/confirm/runs"],
    "model_use/confirm": ["model_use/confirm/runs"],
    "imagined_batch/confirm": [
        "imagined_batch/confirm/runs",
        "model_use/confirm/runs/*/sb3-sac",
        "model_use/confirm/runs/*/sb3-ppo",
        "base/confirm/runs/*/ppo",
    ],
}
"""Every committed ``plot --evaluations`` report under results/beyond/ and the runs it is made
from (its command in results/README.md)."""


@pytest.mark.slow
@pytest.mark.parametrize("report", sorted(REPORTS))
def test_every_committed_report_is_regenerated_from_its_runs_byte_for_byte(
    tmp_path, monkeypatch, report
):
    """A report edited by hand, or one whose code changed without it being made again, fails
    here (issue 51): each of its tables is what the committed runs give today. Made as its
    command is run, in its folder with paths from there (a note names folders as given)."""
    here = BEYOND / report
    monkeypatch.chdir(here)
    runs = [os.path.relpath(p, here) for pattern in REPORTS[report]
            for p in sorted(BEYOND.glob(pattern))]  # fmt: skip
    assert runs, report
    assert main(["plot", *runs, "--evaluations", "--out", str(tmp_path)]) == 0
    committed = sorted(p.name for p in (BEYOND / report).glob("*.md") if p.name != "README.md")
    made = sorted(p.name for p in tmp_path.glob("*.md"))
    assert made and set(made) <= set(committed), (made, committed)  # no report goes unchecked
    for name in made:
        assert (tmp_path / name).read_text() == (BEYOND / report / name).read_text(), name


def copy_runs(tmp_path: Path, *runs: str) -> Path:
    root = tmp_path / "runs"
    for run in runs:
        shutil.copytree(STANDARD / run, root / run)
    return root


TWO = ("Hopper/ppo/seed0", "Hopper/ppo/seed1")


@pytest.mark.parametrize(
    ("damage", "why"),
    [("torn", "another length"), ("text", "could not convert"), ("column", "eval_return_mean"),
     ("config", "ParserError")],
)  # fmt: skip
def test_one_bad_folder_is_skipped_with_a_warning_not_the_whole_report(
    tmp_path, caplog, damage, why
):
    root = copy_runs(tmp_path, *TWO)
    bad = root / TWO[1]
    ev = bad / "evaluations.csv"
    text = ev.read_text()
    if damage == "torn":
        ev.write_text(text + "1,2,3\n")
    elif damage == "text":
        ev.write_text(text.replace(text.splitlines()[2].split(",")[2], "abc", 1))
    elif damage == "column":
        ev.write_text(text.replace("eval_return_mean", "something_else"))
    else:
        (bad / "config.yaml").write_text("a: [b\n")
    assert main(["plot", str(root), "--evaluations", "--out", str(tmp_path / "rep")]) == 0
    table = (tmp_path / "rep" / "Hopper.md").read_text()
    assert "| ppo | 1 |" in table
    assert any(f"skipped {bad}" in r.message and why in r.message for r in caplog.records), [
        r.message for r in caplog.records
    ]


def test_a_run_without_progress_is_reported_and_a_file_out_is_an_input_mistake(tmp_path, capsys):
    root = copy_runs(tmp_path, *TWO)
    (root / TWO[1] / "progress.csv").unlink()
    assert main(["plot", str(root), "--evaluations", "--out", str(tmp_path / "rep")]) == 0
    assert "| ppo | 2 |" in (tmp_path / "rep" / "Hopper.md").read_text()
    capsys.readouterr()
    (tmp_path / "file").write_text("")
    assert main(["plot", str(root), "--evaluations", "--out", str(tmp_path / "file")]) == 2
    line = one_line(capsys)
    assert "is a file" in line and "the run stopped" not in line


@pytest.mark.parametrize(
    ("damage", "why"),
    [("nan", "not a finite number"), ("no return", "no return_real_mean column"),
     ("shuffled", "do not increase"), ("twice", "real_steps twice"), ("torn", "another length"),
     ("empty", "has no rows yet")],
)  # fmt: skip
def test_a_damaged_progress_csv_is_skipped_by_name_in_the_learning_curve_report(
    tmp_path, caplog, damage, why
):
    """QA (issue 52): a NaN return, a missing return column, rows out of order or a header
    naming a column twice gave tables of NaN or wrong steps, exit 0 and no warning."""
    root = copy_runs(tmp_path, *TWO)
    bad = root / TWO[1]
    progress = bad / "progress.csv"
    head, *rows = progress.read_text().splitlines()
    names = head.split(",")
    ret = names.index("return_real_mean")
    if damage == "nan":
        cells = rows[4].split(",")
        rows[4] = ",".join([*cells[:ret], "nan", *cells[ret + 1 :]])
    elif damage == "no return":
        names[ret] = "something_else"
    elif damage == "shuffled":
        rows = [rows[1], rows[0], *rows[2:]]
    elif damage == "twice":
        names[ret] = "real_steps"
    elif damage == "torn":
        rows[3] = rows[3][: len(rows[3]) // 2]
    progress.write_text("\n".join([",".join(names), *rows]) + "\n" if damage != "empty" else "")
    table = tmp_path / "t.md"
    assert main(["plot", str(root), "--out", str(tmp_path / "c.png"), "--table", str(table)]) == 0
    assert "| Hopper | ppo | 1 |" in table.read_text() and "nan" not in table.read_text()
    assert any(f"skipped {bad}" in r.message and why in r.message for r in caplog.records), [
        r.message for r in caplog.records
    ]
