"""What a task draws at reset: Catcher-v0 its package's offsets, BidirectionalWalker-v0 its goals.

EvoGym draws both from Python's `random` module, which its `reset(seed)` does not seed, so an
EvoGym run of these tasks cannot be repeated. voxtai draws them from the task's own generator,
seeded by `reset(seed)`, with the same distributions; and takes them given (a recorded episode's
`draws`), so that an EvoGym recording replays exactly. A draw is a row of numbers, as recorded:
Catcher-v0 (x, y) offsets in voxels, BidirectionalWalker-v0 the goal x positions in voxels, in
order (a variable count, padded with NaN in a batch).
"""

from __future__ import annotations

import numpy as np

from voxtai.errors import VoxtaiError

CATCHER_X, CATCHER_Y = (-6, 4), (0, 5)  # random.randint bounds, inclusive
GOAL_START, GOAL_LOW, GOAL_HIGH, GOAL_DISTANCE = 35, 20, 50, 100  # set_random_goals(20, 50, 100) from x = 35
DRAWING_TASKS = ("Catcher-v0", "BidirectionalWalker-v0")


def draw(task: str, rng: np.random.Generator) -> np.ndarray:
    """One episode's draw for `task` (empty for a task that draws nothing)."""
    if task == "Catcher-v0":
        return np.array([rng.integers(CATCHER_X[0], CATCHER_X[1] + 1), rng.integers(CATCHER_Y[0], CATCHER_Y[1] + 1)],
                        dtype=np.float64)
    if task == "BidirectionalWalker-v0":
        goals, at, walked = [], GOAL_START, 0
        while walked < GOAL_DISTANCE:
            goal = int(rng.integers(GOAL_LOW, GOAL_HIGH))
            walked += abs(at - goal)
            at = goal
            goals.append(goal)
        return np.array(goals, dtype=np.float64)
    return np.zeros(0)


def as_rows(values, name: str = "draws") -> np.ndarray:
    """Given draws as a float64 array of one row, or of one row per robot; one line if they are
    not numbers (strings, a dict, nested lists of unequal length)."""
    if isinstance(values, (str, bytes, dict)):
        raise VoxtaiError(f"{name}: a draw is a row of numbers, got {type(values).__name__} {values!r:.60}")
    try:
        a = np.asarray(values)
        if a.dtype.kind not in "iuf" and a.size:
            raise TypeError(a.dtype)
        a = a.astype(np.float64)
    except (TypeError, ValueError):
        raise VoxtaiError(f"{name}: a draw is a row of numbers, got {values!r:.60}") from None
    if a.ndim not in (1, 2):
        raise VoxtaiError(f"{name}: a draw is a row of numbers (or one row per robot), got shape {a.shape}")
    return a


def check_draw(task: str, values, name: str = "draws", padded: bool = False) -> np.ndarray:
    """A given draw, checked against what the task can draw; one line naming the problem if not.
    NaN is padding only where `padded` (a batch's rows of unequal length) and only at a row's end;
    anywhere else it is refused, not dropped."""
    a = as_rows(values, name)
    if a.ndim != 1:
        raise VoxtaiError(f"{name}: one draw is one row of numbers, got shape {a.shape}")
    if padded:
        a = a[:len(a) - int(np.argmax(~np.isnan(a[::-1]))) if (~np.isnan(a)).any() else 0]
    if np.isnan(a).any():
        raise VoxtaiError(f"{name}: NaN at position {int(np.argmax(np.isnan(a)))} of {a.tolist()}; a draw is "
                          f"whole numbers of voxels")
    if task not in DRAWING_TASKS:
        if len(a):
            raise VoxtaiError(f"{name}: {task} draws nothing at reset, got {len(a)} values")
        return a
    if (a != np.round(a)).any():
        raise VoxtaiError(f"{name}: {task}'s draws are whole numbers of voxels, got {a.tolist()}")
    if task == "Catcher-v0":
        if len(a) != 2 or not (CATCHER_X[0] <= a[0] <= CATCHER_X[1] and CATCHER_Y[0] <= a[1] <= CATCHER_Y[1]):
            raise VoxtaiError(f"{name}: Catcher-v0 draws its package's offsets (x in {CATCHER_X[0]}..{CATCHER_X[1]}, "
                              f"y in {CATCHER_Y[0]}..{CATCHER_Y[1]}), got {a.tolist()}")
    elif len(a) == 0 or ((a < GOAL_LOW) | (a >= GOAL_HIGH)).any():
        raise VoxtaiError(f"{name}: BidirectionalWalker-v0 draws one or more goal x positions in "
                          f"{GOAL_LOW}..{GOAL_HIGH - 1}, got {a.tolist()}")
    return a


def padded(rows: list[np.ndarray]) -> np.ndarray:
    """(B, longest) draws padded with NaN."""
    width = max([len(r) for r in rows] + [0])
    out = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        out[i, : len(r)] = r
    return out
