"""EvoGym's tasks: definitions (catalog), their draws, batched measures, the episode driver (run)."""

from voxtai.sim.tasks.catalog import TASKS, Task
from voxtai.sim.tasks.run import Frame, TaskRun, get_task
from voxtai.sim.worlds import load_world

DEFAULT_TASK = "Walker-v0"


def world_inputs(name: str) -> int:
    """How many world inputs (terrain sight, other bodies, goals) a task appends to the controllers'
    inputs (0 on Walker-v0)."""
    task = get_task(name)
    widths = task.term_widths(0, load_world(name).sight_dist)
    return sum(widths[t] for t in task.world_terms)


__all__ = ["TASKS", "Task", "TaskRun", "Frame", "get_task", "world_inputs", "DEFAULT_TASK"]
