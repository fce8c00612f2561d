"""mbpge: Model-Based Policy Gradient Enrichment and its comparison systems."""

from mbpge import tasks
from mbpge.tasks import make_task, register_task

__version__ = "0.1.0"

__all__ = ["make_task", "register_task", "tasks"]
