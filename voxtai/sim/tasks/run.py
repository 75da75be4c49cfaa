"""TaskRun: one task's episodes for a whole BatchSim, one env step at a time, on the device.

Each step: the kernel advances every unfinished robot, the task judges reward and termination
from the states before and after (catalog.py), the instability penalty and the time limit
(`max_episode_steps`, gymnasium's truncation) are applied, and robots that end are halted.
Positions go through EvoGym's voxel-unit round trip (pos / 0.1, and * 0.1 where EvoGym's env
multiplies back) so that observations match EvoGym's to the last bits where they can.
"""

from __future__ import annotations

from contextlib import contextmanager
from functools import cached_property

import numpy as np
import torch

from voxtai.errors import VoxtaiError
from voxtai.sim.mesh import VOXEL_SIZE
from voxtai.sim.simulator import BatchSim
from voxtai.sim.tasks import measures
from voxtai.sim.tasks.catalog import TASKS, Task
from voxtai.sim.worlds import check_task

UNSTABLE_PENALTY = 3.0


@contextmanager
def one_thread():
    """Run the tasks' many small torch ops on one CPU thread. Above 32768 elements torch wakes its
    OpenMP pool for every op, and on a busy 2-core machine each wake-up costs milliseconds (measured:
    2.3 ms against 30 us for a (1024, 36) multiply-add), far more than the arithmetic."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)


def get_task(name: str) -> Task:
    return TASKS[check_task(name)]


class Frame:
    """The robots' state as a task reads it, measured lazily."""

    def __init__(self, run: "TaskRun", pos: torch.Tensor):
        self.run, self.raw = run, pos
        self.voxels = pos / VOXEL_SIZE  # EvoSim's voxel units

    @cached_property
    def com_voxels(self) -> torch.Tensor:
        return measures.mean_point(self.voxels, self.run.n_points)

    @cached_property
    def com(self) -> torch.Tensor:
        return measures.mean_point(self.voxels * VOXEL_SIZE, self.run.n_points)

    @cached_property
    def ort(self) -> torch.Tensor:
        return measures.orientation(self.raw, self.run.start_pos, self.run.n_points)

    @cached_property
    def area(self) -> torch.Tensor:
        return measures.hull_area(self.voxels * VOXEL_SIZE, self.run.n_points)

    @cached_property
    def span_x(self) -> torch.Tensor:
        return measures.span(self.voxels * VOXEL_SIZE, self.run.mask, 0)

    @cached_property
    def span_y(self) -> torch.Tensor:
        return measures.span(self.voxels * VOXEL_SIZE, self.run.mask, 1)


class TaskRun:
    def __init__(self, sim: BatchSim, task: Task | str, max_episode_steps: float | None = None):
        """`max_episode_steps`: the truncation step, the task's when None; math.inf never truncates,
        for a caller whose own time limit does it (gymnasium's TimeLimit)."""
        self.sim = sim
        self.task = get_task(task) if isinstance(task, str) else task
        if sim.world.task != self.task.name:
            raise VoxtaiError(f"the simulator was built for {sim.world.task}, not {self.task.name}")
        dev, dt = sim.backend.device, sim.backend.dtype
        n_p = sim.pos.shape[1]
        self.n_points = sim.topology.n_points.contiguous()
        self.mask = torch.arange(n_p, device=dev)[None, :] < sim.topology.n_points[:, None]
        self.limit = sim.world.max_episode_steps if max_episode_steps is None else max_episode_steps
        self.sight_dist = sim.world.sight_dist or 0
        self.sight_voxels = None
        if self.task.sight_terms:  # EvoGym reads the terrain back in voxel units: its own values
            seen = [t.evogym_points.T for t in sim.world.terrain if t.name in self.task.sight_objects]
            self.sight_voxels = torch.from_numpy(np.concatenate(seen)).to(device=dev, dtype=dt)
        b = sim.batch_size
        self.steps = torch.zeros(b, dtype=torch.int64, device=dev)
        self.terminated = torch.zeros(b, dtype=torch.bool, device=dev)
        self.truncated = torch.zeros(b, dtype=torch.bool, device=dev)
        self.total_reward = torch.zeros(b, dtype=dt, device=dev)
        self.memory: dict[str, torch.Tensor] = {}
        self.start_pos = sim.pos.clone()
        self._last = Frame(self, sim.pos.clone())
        self._layout()

    @property
    def ended(self) -> torch.Tensor:
        return self.terminated | self.truncated

    def step(self, actions) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """One env step for every robot still running: (reward, terminated, truncated), (B,) each."""
        sim = self.sim
        active = ~self.ended
        unstable_before = sim.unstable.clone()
        sim.step(actions, 1)
        with one_thread():
            after = Frame(self, sim.pos.clone())
            if self.task.judge is None:
                reward, term = sim.reward.clone(), sim.done.clone()
            else:
                reward, term = self.task.judge(self._last, after, self.memory)
                unstable = sim.unstable & ~unstable_before
                reward = reward - UNSTABLE_PENALTY * unstable
                term = term | unstable
        reward = torch.where(active, reward, torch.zeros_like(reward))
        self.steps += active.to(self.steps.dtype)
        term = term & active
        trunc = active & ~term & (self.steps >= self.limit)
        self.terminated |= term
        self.truncated |= trunc
        self.total_reward += reward
        sim.halt(term | trunc)
        self._last = after
        return reward, term, trunc

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """EvoGym's reset of the robots in the (B,) bool `mask`, all when None (a vector env's
        autoreset): their simulator rows, step count, flags, total reward and task memory (which
        the judges start at zero), and the last frame that observe() reads. The orientation's start
        offsets stay: a robot restarts at its rest positions, the ones they were measured at."""
        self.sim.reset(mask)
        if mask is None:
            for t in (self.steps, self.terminated, self.truncated, self.total_reward):
                t.zero_()
            self.memory.clear()
            self._last = Frame(self, self.sim.pos.clone())
            return
        m = mask.to(device=self.steps.device, dtype=torch.bool)
        for t in (self.steps, self.terminated, self.truncated, self.total_reward, *self.memory.values()):
            t[m] = 0
        self._last = Frame(self, torch.where(m[:, None, None], self.sim.pos, self._last.raw))

    def sight(self) -> torch.Tensor:
        """(B, sight inputs) the task's terrain-sight terms (floor, ceil) now: what the paper's
        controllers get appended to their inputs on this task."""
        with one_thread():
            return torch.cat([self._sight_term(t) for t in self.task.sight_terms], dim=1)

    def _sight_term(self, term: str) -> torch.Tensor:
        return measures.terrain_sight(self._last.com_voxels, self.sight_voxels, self.sight_dist,
                                      above=term == "ceil")

    # Observations: every term for the whole batch, then one gather into each robot's layout.
    def _layout(self) -> None:
        sim, dev = self.sim, self.sim.pos.device
        n_p = sim.pos.shape[1]
        widths = self.task.term_widths(n_p, self.sight_dist)
        start, offset = {}, 0
        for term in self.task.terms:
            start[term] = offset
            offset += widths[term]
        self._zero_column = offset
        n = sim.topology.n_points.long()
        rows = []
        for term in self.task.terms:
            if term == "rel":  # x of the robot's n points, then their y
                k = torch.arange(n_p, device=dev)[None, :].expand(sim.batch_size, -1)
                x = torch.where(k < n[:, None], start[term] + k, -1)
                y = torch.where(k < n[:, None], start[term] + n_p + k, -1)
                rows += [x, y]
            else:
                rows.append(torch.arange(widths[term], device=dev)[None, :].expand(sim.batch_size, -1) + start[term])
        index = torch.cat(rows, dim=1)
        valid = index >= 0
        order = torch.sort((~valid).to(torch.int8), dim=1, stable=True).indices  # real entries first
        index = torch.gather(index, 1, order)
        self.obs_size = valid.sum(dim=1)
        width = int(self.obs_size.max())
        self._obs_index = torch.where(index[:, :width] >= 0, index[:, :width], self._zero_column)

    def observe(self) -> torch.Tensor:
        """(B, max obs size) each robot's EvoGym observation vector, zero padded (`obs_size`)."""
        with one_thread():
            return self._observe()

    def _observe(self) -> torch.Tensor:
        sim = self.sim
        frame = self._last  # the state after the last step (or at reset)
        parts = []
        for term in self.task.terms:
            if term == "vel":
                v = measures.mean_point(sim.vel / VOXEL_SIZE, self.n_points)
                parts.append(v * VOXEL_SIZE)
            elif term == "ort":
                parts.append(frame.ort[:, None])
            elif term == "rel":
                rel = (frame.voxels - frame.com_voxels[:, None]) * VOXEL_SIZE * self.mask[..., None]
                parts += [rel[..., 0], rel[..., 1]]
            else:
                parts.append(self._sight_term(term))
        parts.append(torch.zeros_like(parts[0][:, :1]))
        return torch.gather(torch.cat(parts, dim=1), 1, self._obs_index)
