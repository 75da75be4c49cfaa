"""TaskRun: one task's episodes for a whole BatchSim, one env step at a time, on the device.

Each step: the kernel advances every unfinished robot, the task judges reward and termination
from the states before and after (catalog.py), the instability penalty and the time limit
(`max_episode_steps`, gymnasium's truncation) are applied, and robots that end are halted.
Positions go through EvoGym's voxel-unit round trip (pos / 0.1, and * 0.1 where EvoGym's env
multiplies back) so that observations match EvoGym's to the last bits where they can. A task that
draws at reset (draws.py) draws from the run's generator, which `reset(seed=...)` seeds, or takes
the draws it is given.
"""

from __future__ import annotations

from contextlib import contextmanager
from functools import cached_property

import numpy as np
import torch

from voxtai.errors import VoxtaiError
from voxtai.sim.mesh import VOXEL_SIZE
from voxtai.sim.simulator import BatchSim
from voxtai.sim.tasks import draws as task_draws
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
    """The robots' state as a task reads it, measured lazily; `body(name)` the same of one of the
    world's other bodies."""

    def __init__(self, run: "TaskRun", pos: torch.Tensor, n_points: torch.Tensor | None = None,
                 start: torch.Tensor | None = None, mask: torch.Tensor | None = None):
        self.run, self.raw = run, pos
        self.n_points = run.n_points if n_points is None else n_points
        self.start = run.start_pos if start is None else start
        self.mask = run.mask if mask is None else mask
        self.voxels = pos / VOXEL_SIZE  # EvoSim's voxel units
        self._bodies: dict[str, Frame] = {}

    def body(self, name: str) -> "Frame":
        if name not in self._bodies:
            sim = self.run.sim
            index = self.run.body_index(name)
            count = torch.full_like(self.run.n_points, index.shape[1])
            self._bodies[name] = Frame(self.run, sim.gather_points(self.raw, index), count,
                                       sim.gather_points(self.run.start_pos, index), torch.ones_like(index, dtype=torch.bool))
        return self._bodies[name]

    @cached_property
    def com_voxels(self) -> torch.Tensor:
        return measures.mean_point(self.voxels, self.n_points)

    @cached_property
    def com(self) -> torch.Tensor:
        return measures.mean_point(self.voxels * VOXEL_SIZE, self.n_points)

    @cached_property
    def ort(self) -> torch.Tensor:
        return measures.orientation(self.raw, self.start, self.n_points)

    @cached_property
    def area(self) -> torch.Tensor:
        return measures.hull_area(self.voxels * VOXEL_SIZE, self.n_points)

    @cached_property
    def span_x(self) -> torch.Tensor:
        return measures.span(self.voxels * VOXEL_SIZE, self.mask, 0)

    @cached_property
    def span_y(self) -> torch.Tensor:
        return measures.span(self.voxels * VOXEL_SIZE, self.mask, 1)


class TaskRun:
    def __init__(self, sim: BatchSim, task: Task | str, max_episode_steps: float | None = None,
                 seed: int | None = None, draws=None):
        """`max_episode_steps`: the truncation step, the task's when None; math.inf never truncates,
        for a caller whose own time limit does it (gymnasium's TimeLimit). `seed` seeds the task's
        draws, `draws` gives them instead ((B, m), NaN padded; see reset)."""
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
        # What the floor/ceil terms see: fixed terrain, read back in voxel units as EvoGym does (its
        # own values), and the world's bodies that the task counts as terrain, where they are now.
        terrain = {t.name: t for t in sim.world.terrain}
        seen = [terrain[name].evogym_points.T for name in self.task.sight_objects if name in terrain]
        self.sight_voxels = torch.from_numpy(np.concatenate(seen or [np.zeros((0, 2))])).to(device=dev, dtype=dt)
        self.sight_bodies = tuple(name for name in self.task.sight_objects if name not in terrain)
        b = sim.batch_size
        self.steps = torch.zeros(b, dtype=torch.int64, device=dev)
        self.terminated = torch.zeros(b, dtype=torch.bool, device=dev)
        self.truncated = torch.zeros(b, dtype=torch.bool, device=dev)
        self.total_reward = torch.zeros(b, dtype=dt, device=dev)
        self.memory: dict[str, torch.Tensor] = {}
        self._body_index: dict[str, torch.Tensor] = {}
        self.rng = np.random.default_rng(seed)
        self.draws = task_draws.padded([np.zeros(0)] * b)  # (B, m) this episode's draws, NaN padded
        self.start_pos = sim.pos.clone()
        self._layout()
        self.reset(draws=draws)

    def body_index(self, name: str) -> torch.Tensor:
        if name not in self._body_index:
            self._body_index[name] = self.sim.body_points(name)
        return self._body_index[name]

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

    def reset(self, mask: torch.Tensor | None = None, seed: int | None = None, draws=None) -> None:
        """EvoGym's reset of the robots in the (B,) bool `mask`, all when None (a vector env's
        autoreset): their simulator rows, step count, flags, total reward and task memory (which
        the judges start at zero), and the last frame that observe() reads. The orientation's start
        offsets stay: a robot restarts at its rest positions, the ones they were measured at.

        A task that draws at reset (draws.py) draws anew for those robots, from a generator seeded
        by `seed` when given, or takes `draws`: one row per robot reset (NaN padded), or one row
        for all of them."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        rows = np.arange(self.sim.batch_size) if mask is None else np.flatnonzero(mask.cpu().numpy())
        self._draw(rows, draws)
        self.sim.reset(mask)
        if mask is None:
            for t in (self.steps, self.terminated, self.truncated, self.total_reward):
                t.zero_()
            self.memory.clear()
            self._last = Frame(self, self.sim.pos.clone())
        else:
            m = mask.to(device=self.steps.device, dtype=torch.bool)
            for t in (self.steps, self.terminated, self.truncated, self.total_reward, *self.memory.values()):
                t[m] = 0
            self._last = Frame(self, torch.where(m[:, None, None], self.sim.pos, self._last.raw))
        if self.sim.world.drawn:  # orientations are measured against this episode's start
            self.start_pos = self.sim.pos.clone() if mask is None else torch.where(
                mask.to(self.sim.pos.device)[:, None, None], self.sim.pos, self.start_pos)
        if self.task.name == "BidirectionalWalker-v0":
            self._set_goals(rows)

    def _draw(self, rows: np.ndarray, given) -> None:
        task = self.task.name
        if given is None and task not in task_draws.DRAWING_TASKS:
            return
        if given is None:
            new = [task_draws.draw(task, self.rng) for _ in rows]
        else:
            given = task_draws.as_rows(given)
            batch = given.ndim == 2  # one row per robot, NaN padded at their ends
            given = np.atleast_2d(given)
            if len(given) not in (1, len(rows)):
                raise VoxtaiError(f"draws: {len(given)} rows for {len(rows)} robots reset")
            new = [task_draws.check_draw(task, given[min(i, len(given) - 1)], padded=batch) for i in range(len(rows))]
        table = [row[~np.isnan(row)] for row in self.draws]
        for r, d in zip(rows, new):
            table[r] = d
        self.draws = task_draws.padded(table)
        if task == "Catcher-v0":
            offsets = np.zeros((self.sim.batch_size, 2), np.int64)
            offsets[rows] = np.array(new, dtype=np.int64).reshape(len(rows), 2)
            mask = np.zeros(self.sim.batch_size, bool)
            mask[rows] = True
            self.sim.place_drawn(offsets, mask)

    def _set_goals(self, rows: np.ndarray) -> None:
        """The goal sequence of BidirectionalWalker-v0 in the judge's memory (catalog.py)."""
        dev, dt = self.steps.device, self.sim.backend.dtype
        goals = torch.from_numpy(np.nan_to_num(self.draws, nan=0.0)).to(device=dev, dtype=dt)
        count = torch.from_numpy((~np.isnan(self.draws)).sum(axis=1)).to(device=dev)
        old = self.memory.get("goals")
        if old is not None and old.shape[1] < goals.shape[1]:
            old = torch.nn.functional.pad(old, (0, goals.shape[1] - old.shape[1]))
        fresh = torch.zeros(self.sim.batch_size, dtype=torch.bool, device=dev)
        fresh[torch.from_numpy(rows).to(dev)] = True
        self.memory["goals"] = goals if old is None else torch.where(fresh[:, None], goals, old[:, : goals.shape[1]])
        self.memory["goal_count"] = count
        for key in ("goal", "goal_shown"):
            if key not in self.memory:
                self.memory[key] = torch.zeros(self.sim.batch_size, dtype=torch.int64, device=dev)
            self.memory[key][fresh] = 0

    def world_inputs(self) -> torch.Tensor:
        """(B, world inputs) the task's terms about the world now (terrain sight, other bodies,
        goals): what the paper's controllers get appended to their inputs on this task."""
        with one_thread():
            return torch.cat([self._term(t) for t in self.task.world_terms], dim=1)

    def _term(self, term: str) -> torch.Tensor:
        """One observation term of the last frame, (B, width); "rel" as (B, NP) x, then y."""
        sim, frame = self.sim, self._last
        kind, _, body = term.partition(":")
        if kind in ("floor", "ceil"):
            seen = self.sight_voxels
            if self.sight_bodies:
                moving = [frame.body(name).voxels for name in self.sight_bodies]
                seen = torch.cat([seen.expand(sim.batch_size, -1, -1)] + moving, dim=1)
            return measures.terrain_sight(frame.com_voxels, seen, self.sight_dist, above=kind == "ceil")
        if kind == "vel":
            vel = sim.gather_points(sim.vel, self.body_index(body)) if body else sim.vel
            return measures.mean_point(vel / VOXEL_SIZE, (frame.body(body) if body else frame).n_points) * VOXEL_SIZE
        if kind == "ort":
            return (frame.body(body) if body else frame).ort[:, None]
        if kind == "delta":
            return frame.body(body).com - frame.com
        if kind == "goal":
            shown = self.memory["goal_shown"]
            x = torch.gather(self.memory["goals"], 1, shown[:, None])[:, 0] * VOXEL_SIZE
            return torch.stack([shown.to(x.dtype), x, x - frame.com[:, 0]], dim=1)
        raise ValueError(f"unknown observation term {term!r}")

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
        frame = self._last  # the state after the last step (or at reset)
        parts = []
        for term in self.task.terms:
            if term == "rel":
                n_p = self.mask.shape[1]
                rel = (frame.voxels[:, :n_p] - frame.com_voxels[:, None]) * VOXEL_SIZE * self.mask[..., None]
                parts += [rel[..., 0], rel[..., 1]]
            else:
                parts.append(self._term(term))
        parts.append(torch.zeros_like(parts[0][:, :1]))
        return torch.gather(torch.cat(parts, dim=1), 1, self._obs_index)
