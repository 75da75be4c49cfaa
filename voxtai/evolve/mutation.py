"""Body variation (method spec §5.1-§5.3): the paper code's mutation operator and random bodies.

Random bodies are grown from the empty grid by the same operator, so they are small (mean about
5.6 voxels), connected, and have at least two actuators.
"""

from __future__ import annotations

import numpy as np
import torch

from voxtai.evolve.noise import normal_noise
from voxtai.sim.body import ACTUATORS, EMPTY, N_MATERIALS, is_connected

MUTATION_RATE = 0.1
MIN_FILLED = 5
MIN_ACTUATORS = 2
VARIANTS = ("code", "reject")


def normalise(body: np.ndarray) -> np.ndarray:
    """Move the body to the bottom-left of its box by cyclic shifts (§5.3)."""
    body = body.copy()
    if not body.any():
        return body
    while not body[-1].any():
        body = np.roll(body, 1, axis=0)
    while not body[:, 0].any():
        body = np.roll(body, -1, axis=1)
    return body


def _acceptable(body: np.ndarray, start: np.ndarray) -> bool:
    return (np.count_nonzero(body) >= MIN_FILLED and not np.array_equal(body, start)
            and np.isin(body, ACTUATORS).sum() >= MIN_ACTUATORS)


def mutate_body(body: np.ndarray, rng: np.random.Generator, variant: str = "code") -> np.ndarray:
    """One body mutation. Each sweep visits cells in reading order and, with probability 0.1,
    sets the cell to one of the 4 other materials when the result stays connected. Sweeps repeat
    until the constraints hold; `code` keeps a failed sweep's changes, `reject` restarts."""
    if variant not in VARIANTS:
        raise ValueError(f"unknown body-mutation variant {variant!r}")
    start = np.asarray(body, dtype=np.int64)
    current = start.copy()
    rows, cols = current.shape
    while True:
        if variant == "reject":
            current = start.copy()
        for r in range(rows):
            for c in range(cols):
                if rng.random() < MUTATION_RATE:
                    others = [m for m in range(N_MATERIALS) if m != current[r, c]]
                    candidate = current.copy()
                    candidate[r, c] = others[int(rng.integers(len(others)))]
                    if is_connected(candidate):
                        current = candidate
        if _acceptable(current, start):
            return normalise(current)


def random_body(rng: np.random.Generator, shape: tuple[int, int] = (5, 5)) -> np.ndarray:
    """A new random body: the mutation operator applied to the empty grid (§5.2)."""
    return mutate_body(np.full(shape, EMPTY, dtype=np.int64), rng)


CONTROLLER_SIGMA = 0.1


def mutate_controllers(genomes: torch.Tensor, generator: torch.Generator, sigma: float = CONTROLLER_SIGMA,
                       legacy_noise: bool = False) -> torch.Tensor:
    """theta + N(0, sigma^2) on every parameter (§5.4); one row per child (noise.py: `legacy_noise`
    draws as arithmetic-1 runs did)."""
    noise = normal_noise(tuple(genomes.shape), generator, legacy_noise)
    return genomes + (noise * sigma).to(genomes.dtype)
