"""EvoGym's fixed-terrain tasks: definitions (catalog), batched measures, the episode driver (run)."""

from voxtai.sim.tasks.catalog import TASKS, Task
from voxtai.sim.tasks.run import Frame, TaskRun, get_task
from voxtai.sim.worlds import load_world

DEFAULT_TASK = "Walker-v0"


def sight_inputs(name: str) -> int:
    """How many terrain-sight values a task appends to the controllers' inputs (0 on Walker-v0)."""
    task = get_task(name)
    widths = task.term_widths(0, load_world(name).sight_dist)
    return sum(widths[t] for t in task.sight_terms)


__all__ = ["TASKS", "Task", "TaskRun", "Frame", "get_task", "sight_inputs", "DEFAULT_TASK"]
