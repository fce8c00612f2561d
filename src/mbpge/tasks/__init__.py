"""Tasks: Gymnasium env factories with observation-based reward and termination (Appendix A.1)."""

from mbpge.tasks.base import (
    DEFAULT_HORIZON,
    Task,
    available_tasks,
    import_mujoco,
    make_task,
    never_terminates,
    register_task,
)

import_mujoco()  # before Gymnasium's MuJoCo envs import it: see import_mujoco
from mbpge.tasks.mujoco import PaperAntEnv, register_paper_tasks  # noqa: E402

register_paper_tasks()

__all__ = [
    "DEFAULT_HORIZON",
    "PaperAntEnv",
    "Task",
    "available_tasks",
    "make_task",
    "never_terminates",
    "register_task",
]
