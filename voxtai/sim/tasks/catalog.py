"""EvoGym 2.0.0's tasks as it defines them (`evogym/envs/*.py` is the spec).

A task is its observation terms and a `judge(before, after, memory)` that returns each robot's
step reward and whether the task ends its episode, both (B,) tensors, from the world's state
before and after the step (`before.body("package").com` for another body's). The instability
penalty (-3, end) and the time limit are added by the driver (run.py) for every task alike.
Units are sim units (voxel edge 0.1), as EvoGym's env. `memory` holds per-entry tensors that live
through an episode: the judges' own (zero at reset) and the task's draws (draws.py).

Observation terms, in EvoGym's order within each task:
  vel    mean point velocity (2)           ort    orientation (1)
  rel    point positions minus their mean, all x then all y (2 n)
  floor / ceil   terrain heights below / above the COM within the sight distance (2 d + 1)
  vel:B, ort:B   the same of another body B (2, 1)
  delta:B        B's COM minus the robot's (2)
  goal           BidirectionalWalker-v0's goal: its index, its x, its x minus the robot's COM x (3)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch

from voxtai.sim.mesh import VOXEL_SIZE

H = VOXEL_SIZE
SIGHT_TERMS = ("floor", "ceil")
ROBOT_TERMS = ("vel", "ort", "rel")  # the robot's own; the paper's controllers see the others too
TERM_WIDTHS = {"vel": 2, "ort": 1, "delta": 2, "goal": 3}


@dataclass(frozen=True)
class Task:
    name: str
    terms: tuple[str, ...]
    judge: Callable | None  # None: Walker-v0, whose reward and goal the kernel computes
    sight_objects: tuple[str, ...] = ()  # terrain objects and bodies the floor/ceil terms see

    @property
    def sight_terms(self) -> tuple[str, ...]:
        return tuple(t for t in self.terms if t in SIGHT_TERMS)

    @property
    def world_terms(self) -> tuple[str, ...]:
        """The terms about the world rather than the robot's own state: terrain sight, other bodies,
        goals (what the paper's controllers get appended to their inputs on this task)."""
        return tuple(t for t in self.terms if t not in ROBOT_TERMS)

    @property
    def bodies(self) -> tuple[str, ...]:
        """The other bodies the terms read."""
        return tuple(dict.fromkeys(t.split(":")[1] for t in self.terms if ":" in t))

    def term_widths(self, n_points: int, sight_dist: int | None) -> dict[str, int]:
        """Entries of each observation term for a robot of n_points points."""
        sight = 2 * (sight_dist or 0) + 1
        widths = dict(TERM_WIDTHS, rel=2 * n_points, floor=sight, ceil=sight)
        return {t: widths[t.split(":")[0]] for t in self.terms}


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


def _ends_past(reward, passed, bonus=1.0):
    """The bonus and the end of the episode where `passed` holds."""
    return reward + bonus * passed, passed


def _climb(goal_y=None, dx_weight=0.0):
    def judge(b, a, memory):
        reward = a.com[:, 1] - b.com[:, 1]
        if dx_weight:
            reward = reward + (a.com[:, 0] - b.com[:, 0]) * dx_weight
        if goal_y is not None:
            return _ends_past(reward, a.com[:, 1] > goal_y)
        return reward, _none(a)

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


def _package(weights=(0.75, 0.5), approach=True, low=0.0, goal_x=None):
    """PackageBase's reward (Pusher, Carrier-v0): the package's and the robot's dx, weighted; how
    much closer the robot got to the package (`approach`); 10 x the package's dy while it is below
    `low`. Past `goal_x` (robot COM) +1 and the end."""
    def judge(b, a, memory):
        bp, ap = b.body("package").com, a.body("package").com
        reward = (ap[:, 0] - bp[:, 0]) * weights[0] + (a.com[:, 0] - b.com[:, 0]) * weights[1]
        if approach:
            reward = reward + (torch.abs(b.com[:, 0] - bp[:, 0]) - torch.abs(a.com[:, 0] - ap[:, 0]))
        reward = reward + torch.where(ap[:, 1] < low, 10 * (ap[:, 1] - bp[:, 1]), 0.0)
        if goal_x is not None:
            return _ends_past(reward, a.com[:, 0] > goal_x)
        return reward, _none(a)

    return judge


def _carry_to_table(b, a, memory):
    """Carrier-v1. EvoGym computes the package's pull towards the table (48.5) and then overwrites
    it with the robot's pull towards x = 40, so only the latter counts; the package-height term
    uses 4 voxels past x = 20 and 6 before."""
    bp, ap = b.body("package").com, a.body("package").com
    reward = torch.abs(40 * H - b.com[:, 0]) - torch.abs(40 * H - a.com[:, 0])
    low = torch.where(ap[:, 0] > 20 * H, 4.0 * H, 6.0 * H)
    reward = reward + torch.where(ap[:, 1] < low, 10 * (ap[:, 1] - bp[:, 1]), 0.0)
    return reward, _none(a)


def _throw(b, a, memory):
    """The package's dx, plus a quarter of the robot's backward motion (sign flipped at x < 0)."""
    penalty = (b.com[:, 0] - a.com[:, 0]) * 0.25
    penalty = torch.where(a.com[:, 0] < 0, -penalty, penalty)
    return a.body("package").com[:, 0] - b.body("package").com[:, 0] + penalty, _none(a)


def _catch(b, a, memory):
    bp, ap = b.body("package").com, a.body("package").com
    reward = torch.abs(b.com[:, 0] - bp[:, 0]) - torch.abs(a.com[:, 0] - ap[:, 0])
    reward = reward + torch.where(ap[:, 1] < 5.0 * H, 10 * (ap[:, 1] - bp[:, 1]), 0.0)
    return reward, _none(a)


def _beam(topple: bool):
    """Approach the beam, move it (BeamToppler: |dx| + 3 |dy| + 10 x its fall; BeamSlider: its
    dx); +1 and the end once its COM x is below 2 voxels."""
    def judge(b, a, memory):
        bb, ab = b.body("beam").com, a.body("beam").com
        reward = torch.abs(bb[:, 0] - b.com[:, 0]) - torch.abs(ab[:, 0] - a.com[:, 0])
        if topple:
            reward = reward + torch.abs(ab[:, 0] - bb[:, 0]) * 1.0
            reward = reward + torch.abs(ab[:, 1] - bb[:, 1]) * 3.0
            reward = reward + (bb[:, 1] - ab[:, 1]) * 10
        else:
            reward = reward + (ab[:, 0] - bb[:, 0]) * 1.0
        return _ends_past(reward, ab[:, 0] < 2 * H)

    return judge


def _lift(b, a, memory):
    bp, ap = b.body("package").com, a.body("package").com
    reward = (ap[:, 1] - bp[:, 1]) * 10
    goal = 5.5 * H
    reward = reward + (torch.abs(goal - bp[:, 0]) - torch.abs(goal - ap[:, 0])) * 10
    reward = reward + torch.where(a.com[:, 1] < 3 * H, 20 * (a.com[:, 1] - b.com[:, 1]), 0.0)
    return reward, _none(a)


def _walk_to_goals(b, a, memory):
    """BidirectionalWalker-v0: walk to each drawn goal x in turn. The reward is how much closer the
    robot got to the current goal; a goal within 2 voxels is done, and the next one is judged on
    the same step (EvoGym's loop), its reward replacing the last. All done: +1 and the end."""
    goals, count, current = memory["goals"], memory["goal_count"], memory["goal"]
    memory["goal_shown"].copy_(current)  # EvoGym observes the goal before this step's update
    reward = torch.zeros_like(a.com[:, 0])
    reached = torch.ones_like(current, dtype=torch.bool)
    for _ in range(goals.shape[1]):  # at most one pass per goal
        judged = reached & (current < count)
        if not bool(judged.any()):
            break
        x = torch.gather(goals, 1, current.clamp(max=goals.shape[1] - 1)[:, None])[:, 0] * H
        dist = torch.abs(x - a.com[:, 0])
        reward = torch.where(judged, torch.abs(x - b.com[:, 0]) - dist, reward)
        reached = judged & (dist < 2 * H)
        current += reached.to(current.dtype)
    return _ends_past(reward, current >= count)


STAIRS = ("vel", "ort", "rel", "floor")
PACKAGE = ("vel", "delta:package", "vel:package", "rel")
PLATFORMS_5 = tuple(f"platform_{i}" for i in range(1, 6))
PLATFORMS_7 = tuple(f"platform_{i}" for i in range(1, 8))
BLOCKS = tuple(f"block_{i}" for i in range(27))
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
    Task("BidirectionalWalker-v0", ("vel", "rel", "goal"), _walk_to_goals),
    Task("Carrier-v0", PACKAGE, _package((0.5, 0.5), approach=False, low=3.0 * H, goal_x=99 * H)),
    Task("Carrier-v1", PACKAGE, _carry_to_table),
    Task("Pusher-v0", PACKAGE, _package(goal_x=99 * 0.1)),
    Task("Pusher-v1", PACKAGE, _package(goal_x=69 * H)),
    Task("Thrower-v0", PACKAGE, _throw),
    Task("Catcher-v0", ("delta:package", "vel", "vel:package", "ort:package", "rel"), _catch),
    Task("BeamToppler-v0", ("delta:beam", "vel", "vel:beam", "ort:beam", "rel"), _beam(topple=True)),
    Task("BeamSlider-v0", ("delta:beam", "vel", "vel:beam", "ort:beam", "rel"), _beam(topple=False)),
    Task("Lifter-v0", ("vel", "delta:package", "vel:package", "ort:package", "rel"), _lift),
    Task("BridgeWalker-v0", ("vel", "ort", "rel"), _traverse(60 * H, bonus=1.0, flip=None)),
    Task("CaveCrawler-v0", ("vel", "rel", "floor", "ceil"), _traverse(69 * H, bonus=1.0, flip=None), ("terrain",)),
    Task("Climber-v1", ("vel", "rel"), _climb(65 * H)),
    Task("Traverser-v0", STAIRS, _traverse(59 * H, flip=None), ("ground",) + BLOCKS),
)}
