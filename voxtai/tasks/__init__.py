"""EvoGym's fixed-terrain tasks: definitions (catalog), batched measures, the episode driver (run)."""

from voxtai.tasks.catalog import TASKS, Task
from voxtai.tasks.run import Frame, TaskRun, get_task

__all__ = ["TASKS", "Task", "TaskRun", "Frame", "get_task"]
