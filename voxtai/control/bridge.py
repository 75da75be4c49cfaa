"""The torch bridge: simulator state -> observations -> controllers -> actions, once per query.

Everything stays on the simulator's device; the simulator's tensors are read in place. For the
modular controller each robot gets as many observation rows as the smallest bucket (8, 16, or all
25 cells) that holds its actuators, and robots of a bucket share one batched matmul. A robot's
bucket depends only on its own body, so its actions still do not depend on the rest of the batch,
while small bodies (the common case early in evolution) cost a third of a full 25-row pass.
On a task with world inputs, `world()` gives the values appended to every row (observations.py).
"""

from __future__ import annotations

from typing import Callable

import torch

from voxtai.control.controllers import MIN_BLAS_DIM, Architecture, Policy
from voxtai.control.observations import (ROW_WIDTH, CellLayout, block_table, cell_features, gather_rows,
                                 global_observation, time_input, with_world)
from voxtai.sim.simulator import BatchSim

ROW_BUCKETS = (MIN_BLAS_DIM, 2 * MIN_BLAS_DIM)


class Bridge:
    def __init__(self, sim: BatchSim, arch: Architecture, genomes: torch.Tensor, volume_bug: bool = False,
                 world: Callable[[], torch.Tensor] | None = None):
        dev, dt = sim.backend.device, sim.backend.dtype
        self.sim, self.arch, self.volume_bug, self.world = sim, arch, volume_bug, world
        self.layout = CellLayout.of(sim)
        self.policy = Policy.of(arch, genomes.to(device=dev, dtype=dt).contiguous())
        cells = self.layout.actuator_cells.shape[1]
        if arch.kind == "global":
            self.buffer = torch.empty((sim.batch_size, 1, ROW_WIDTH), dtype=dt, device=dev)
            return
        counts = self.layout.actuator_mask.sum(dim=1)
        sizes = sorted({b for b in ROW_BUCKETS if b < cells} | {cells})
        bucket = torch.full_like(counts, cells)
        for size in reversed(sizes):
            bucket = torch.where(counts <= size, size, bucket)
        self.groups = []
        for size in sizes:
            robots = torch.nonzero(bucket == size).flatten()
            if len(robots):
                rows = self.layout.modular_rows[robots, :size]
                self.groups.append((robots, size, self.policy.subset(robots), rows,
                                    torch.empty((len(robots), size, ROW_WIDTH), dtype=dt, device=dev)))

    def __call__(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(actions (B, max_actuators), time input (B, 1)) for the simulator's current state."""
        sim, layout = self.sim, self.layout
        blocks = cell_features(sim, layout, self.volume_bug)
        clock = time_input(sim)
        world = self.world() if self.world is not None else None
        if self.arch.kind == "global":
            obs = global_observation(blocks, clock, layout, self.buffer)
            if world is not None:
                obs = with_world(obs, world)
            return self.policy.actions(obs, layout.actuator_cells, sim.max_actuators), clock
        table = block_table(blocks, clock, layout)
        act = torch.ones((sim.batch_size, sim.max_actuators), dtype=blocks.dtype, device=blocks.device)
        for robots, size, policy, rows, buffer in self.groups:
            width = min(size, sim.max_actuators)
            obs = gather_rows(table, rows, buffer)
            if world is not None:
                obs = with_world(obs, world[robots])
            act[robots, :width] = policy.actions(obs, None, width)
        return act, clock
