"""The 18 fixed-terrain tasks as EvoGym 2.0.0 defines them (`evogym/envs/*.py` is the spec).

A task is its observation terms and a `judge(before, after, memory)` that returns each robot's
step reward and whether the task ends its episode, both (B,) tensors, from the robot's state
before and after the step. The instability penalty (-3, end) and the time limit are added by
the driver (run.py) for every task alike. Units are sim units (voxel edge 0.1), as EvoGym's env.

Observation terms, in EvoGym's order within each task:
  vel    mean point velocity (2)           ort    orientation (1)
  rel    point positions minus their mean, all x then all y (2 n)
  floor / ceil   terrain heights below / above the COM within the sight distance (2 d + 1)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch

from voxtai.sim.mesh import VOXEL_SIZE

H = VOXEL_SIZE
SIGHT_TERMS = ("floor", "ceil")


@dataclass(frozen=True)
class Task:
    name: str
    terms: tuple[str, ...]
    judge: Callable | None  # None: Walker-v0, whose reward and goal the kernel computes
    sight_objects: tuple[str, ...] = ()  # terrain objects the floor/ceil term sees

    @property
    def sight_terms(self) -> tuple[str, ...]:
        return tuple(t for t in self.terms if t in SIGHT_TERMS)

    def term_widths(self, n_points: int, sight_dist: int | None) -> dict[str, int]:
        """Entries of each observation term for a robot of n_points points."""
        sight = 2 * (sight_dist or 0) + 1
        widths = {"vel": 2, "ort": 1, "rel": 2 * n_points, "floor": sight, "ceil": sight}
        return {t: widths[t] for t in self.terms}


def _none(a):
    return torch.zeros(a.com.shape[0], dtype=torch.bool, device=a.com.device)


def _upright_lost(ort, lo=math.pi / 2, hi=3 * math.pi / 2):
    return (ort > lo) & (ort < hi)


def _traverse(goal_x=None, bonus=2.0, flip=(math.pi / 2, 3 * math.pi / 2), fall_y=None):
    """dx, +bonus and end past goal_x, -3 and end when turned over (flip window) or below fall_y."""

    def judge(b, a, memory):
        reward = a.com[:, 0] - b.com[:, 0]
        done = _none(a)
        if goal_x is not None:
            past = a.com[:, 0] > goal_x
            reward = reward + bonus * past
            done = done | past
        if fall_y is not None:
            fell = a.com[:, 1] < fall_y
            reward = reward - 3.0 * fell
            done = done | fell
        if flip is not None:
            over = _upright_lost(a.ort, *flip)
            reward = reward - 3.0 * over
            done = done | over
        return reward, done

    return judge


def _climb(goal_y=None, dx_weight=0.0):
    def judge(b, a, memory):
        reward = a.com[:, 1] - b.com[:, 1]
        if dx_weight:
            reward = reward + (a.com[:, 0] - b.com[:, 0]) * dx_weight
        done = _none(a)
        if goal_y is not None:
            done = a.com[:, 1] > goal_y
            reward = reward + 1.0 * done
        return reward, done

    return judge


def _jump(b, a, memory):
    reward = (a.com[:, 1] - b.com[:, 1]) * 10 - torch.abs(a.com[:, 0] - b.com[:, 0]) * 5
    return reward, _none(a)


def _flip(b, a, memory):
    """Counter-clockwise turns, counted through the 0 / 2 pi wrap; ends when COM x < 1 voxel."""
    flips = memory.setdefault("flips", torch.zeros_like(a.ort))
    before = flips * 2 * math.pi + b.ort
    flips -= ((b.ort < math.pi / 3) & (a.ort > 5 * math.pi / 3)).to(flips.dtype)
    flips += ((b.ort > 5 * math.pi / 3) & (a.ort < math.pi / 3)).to(flips.dtype)
    return flips * 2 * math.pi + a.ort - before, a.com[:, 0] < 1 * H


def _balance(x, y):
    def judge(b, a, memory):
        reward = torch.abs(x * H - b.com[:, 0]) - torch.abs(x * H - a.com[:, 0])
        reward = reward + (torch.abs(y * H - b.com[:, 1]) - torch.abs(y * H - a.com[:, 1]))
        return reward, _none(a)

    return judge


def _shape(measure, sign=1.0):
    def judge(b, a, memory):
        return sign * (getattr(a, measure) - getattr(b, measure)), _none(a)

    return judge


STAIRS = ("vel", "ort", "rel", "floor")
PLATFORMS_5 = tuple(f"platform_{i}" for i in range(1, 6))
PLATFORMS_7 = tuple(f"platform_{i}" for i in range(1, 8))
UP_STEPPER_FLIP = (math.pi / 2 - math.pi / 12, 3 * math.pi / 2 + math.pi / 12)

TASKS: dict[str, Task] = {t.name: t for t in (
    Task("Walker-v0", ("vel", "rel"), None),
    Task("UpStepper-v0", STAIRS, _traverse(69 * H, flip=UP_STEPPER_FLIP), ("ground",)),
    Task("DownStepper-v0", STAIRS, _traverse(74 * H), ("ground",)),
    Task("ObstacleTraverser-v0", STAIRS, _traverse(79 * H), ("ground",)),
    Task("ObstacleTraverser-v1", STAIRS, _traverse(59 * H, flip=None), ("ground",)),
    Task("Hurdler-v0", STAIRS, _traverse(), ("ground",)),
    Task("GapJumper-v0", STAIRS, _traverse(flip=None, fall_y=4 * H), PLATFORMS_5),
    Task("PlatformJumper-v0", STAIRS, _traverse(fall_y=0.4), PLATFORMS_7),
    Task("Climber-v0", ("vel", "rel"), _climb(86 * H)),
    Task("Climber-v2", ("vel", "ort", "rel", "ceil"), _climb(dx_weight=0.2), ("pipe",)),
    Task("Jumper-v0", ("vel", "rel", "floor"), _jump, ("ground",)),
    Task("Flipper-v0", ("ort", "rel"), _flip),
    Task("Balancer-v0", ("ort", "rel"), _balance(17, 5.0)),
    Task("Balancer-v1", ("ort", "rel"), _balance(17.5, 6)),
    Task("AreaMaximizer-v0", ("rel",), _shape("area", 10.0)),
    Task("AreaMinimizer-v0", ("rel",), _shape("area", -10.0)),
    Task("WingspanMazimizer-v0", ("rel",), _shape("span_x")),
    Task("HeightMaximizer-v0", ("rel",), _shape("span_y")),
)}
