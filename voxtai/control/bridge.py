"""The torch bridge: simulator state -> observations -> controllers -> actions, once per query.

Everything stays on the simulator's device; the simulator's tensors are read in place. Per query
the torch side builds each robot's table of cell blocks (observations.block_table) and
the forward kernel (forward.py) reads every input row straight from it through the row's block
indices, fixed per episode: the modular controller's rows are the robot's actuators (no padding
rows are computed), the global controller's its one row. On a task with world inputs, `world()`
gives the values that follow the paper's inputs in every row (observations.py).
"""

from __future__ import annotations

from typing import Callable

import torch

from voxtai.control.controllers import Architecture, Policy
from voxtai.control.observations import CellLayout, block_table, cell_values, time_input
from voxtai.sim.simulator import BatchSim
from voxtai.sim.threads import serial_pays


class Bridge:
    def __init__(self, sim: BatchSim, arch: Architecture, genomes: torch.Tensor, volume_bug: bool = False,
                 world: Callable[[], torch.Tensor] | None = None):
        dev, dt = sim.backend.device, sim.backend.dtype
        self.sim, self.arch, self.volume_bug, self.world = sim, arch, volume_bug, world
        self.layout = layout = CellLayout.of(sim)
        self.policy = Policy.of(arch, genomes.to(device=dev, dtype=dt).contiguous())
        rows = layout.modular_rows if arch.kind == "modular" else layout.global_rows
        self.rows = rows.to(torch.int32).contiguous()
        self.counts = layout.actuator_mask.sum(dim=1).to(torch.int32)
        self.cells = layout.actuator_cells.to(torch.int32).contiguous()
        self.no_world = torch.zeros((sim.batch_size, 1, 1), dtype=dt, device=dev)
        self.out = torch.ones((sim.batch_size, sim.max_actuators), dtype=dt, device=dev)  # padding stays 1.0
        rows_run = int(self.counts.sum()) if arch.kind == "modular" else sim.batch_size
        self.serial = serial_pays(self.policy.work_s(rows_run), sim.backend.arch)

    def __call__(self) -> tuple[torch.Tensor, torch.Tensor]:
        """(actions (B, max_actuators), time input (B, 1)) for the simulator's current state."""
        sim, layout = self.sim, self.layout
        clock = time_input(sim)
        table = block_table(cell_values(sim, layout, self.volume_bug), clock, layout)
        world = self.world()[:, None, :].contiguous() if self.world is not None else self.no_world
        act = self.policy.actions(table, self.rows, self.counts, self.cells, world, self.out, self.serial)
        return act.clone(), clock
