"""One run, in three modules: what it is (:mod:`~mbpge.experiments.spec`: :class:`RunSpec`,
:func:`plan_run`), how it resumes (:mod:`~mbpge.experiments.recovery`) and how it trains
(:mod:`~mbpge.experiments.training`: :func:`train_run`). This module keeps their names
importable from one place, as before the split."""

from mbpge.algorithms import ALGO_VARIANTS
from mbpge.experiments.recovery import (
    RunLog,
    check_finished,
    check_own_checkpoint,
    differences,
    differences_note,
    extends,
    load_agent,
    logged_rows,
    logged_walls,
    open_run,
    read_record,
    rebuild_logs,
    run_log_of,
)
from mbpge.experiments.spec import (
    RunPlan,
    RunSpec,
    build_task,
    check_label,
    plain,
    plan_run,
    run_config,
    run_dir,
)
from mbpge.experiments.training import (
    RunInterrupted,
    evaluation_due,
    finish,
    periodic_evaluation,
    save_checkpoint,
    stop_on_signals,
    train,
    train_plan,
    train_run,
)

__all__ = [
    "ALGO_VARIANTS", "RunInterrupted", "RunLog", "RunPlan", "RunSpec", "build_task",
    "check_finished", "check_label", "check_own_checkpoint", "differences", "differences_note",
    "evaluation_due", "extends", "finish", "load_agent", "logged_rows", "logged_walls",
    "open_run", "periodic_evaluation", "plain", "plan_run", "read_record", "rebuild_logs",
    "run_config", "run_dir", "run_log_of", "save_checkpoint",
    "stop_on_signals", "train", "train_plan", "train_run",
]  # fmt: skip
