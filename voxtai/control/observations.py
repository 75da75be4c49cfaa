"""Controller inputs for the whole batch, computed on the simulator's device (method spec §3).

Per grid cell, 8 numbers: material one-hot (5), volume (shoelace area, rest 0.01), mean corner
velocity (2). Empty and out-of-box cells read as one-hot `1,0,0,0,0` and zeros. The time input is
the step counter mod 25 as a raw integer. Nothing is normalised.

  global:  (B, 8 * cells + 1)       the box's cells in reading order, then time
  modular: (B, cells, 8 * 25 + 1)   one row per actuator (reading order, padded to `cells` rows):
                                    its radius-2 Moore window, top row first, then time
Rows are stored 8 * 26 = 208 wide: the 201 inputs, then 7 zeros, so that each row is built by one
gather from a per-robot table of 8-number blocks (padded grid cells, then [time, 0, ..., 0]) and
rows stay 64-byte aligned for the matmul. Column 200 is time; columns 201-207 are always 0.

On a task with world inputs (terrain sight, other bodies, goals: tasks.world_inputs) every row,
global and modular alike, continues after the 201 inputs with those values (the same for all of a
robot's rows: they describe the world around it), zero padded to a multiple of 8.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from voxtai.sim.body import ACTUATORS, EMPTY, N_MATERIALS
from voxtai.sim.simulator import BatchSim

CELL_FEATURES = N_MATERIALS + 3
WINDOW_RADIUS = 2
WINDOW = 2 * WINDOW_RADIUS + 1
TIME_PERIOD = 25
ROW_BLOCKS = WINDOW * WINDOW + 1  # 25 cell blocks and the time block
ROW_WIDTH = ROW_BLOCKS * CELL_FEATURES  # 208
INPUTS = WINDOW * WINDOW * CELL_FEATURES + 1  # 201
# A cell's 8 features in the compact form the forward kernel reads: the material's index (where the
# one-hot has its 1), volume, mean velocity x and y. EMPTY is 0, so an empty cell is all zeros.
CELL_VALUES = 4
assert EMPTY == 0


@dataclass
class CellLayout:
    """Which voxel sits in which grid cell, for every robot; constant through an episode."""

    shape: tuple[int, int]
    cell_voxel: torch.Tensor  # (B, cells) long: voxel index, or -1 for an empty cell
    cell_material: torch.Tensor  # (B, cells) real: the material index (EMPTY for an empty cell)
    cell_onehot: torch.Tensor  # (B, cells, 5) real
    actuator_cells: torch.Tensor  # (B, cells) long: grid cell of the j-th actuator, padded with 0
    actuator_mask: torch.Tensor  # (B, cells) bool
    global_rows: torch.Tensor  # (B, 1, 26) long: table rows of the global observation
    modular_rows: torch.Tensor  # (B, cells, 26) long: table rows of each actuator's observation

    @classmethod
    def of(cls, sim: BatchSim) -> "CellLayout":
        shapes = {m.body.shape for m in sim.meshes}
        if len(shapes) != 1:
            raise ValueError(f"controllers need one bounding box for the whole batch, got {sorted(shapes)}")
        rows, cols = shapes.pop()
        cells = rows * cols
        dev, dt = sim.backend.device, sim.backend.dtype
        t = sim.topology
        info = t.vox_info.long()  # (B, NV, 3): row, col, material
        real = torch.arange(info.shape[1], device=dev)[None, :] < t.n_voxels.long()[:, None]
        cell = torch.where(real, info[..., 0] * cols + info[..., 1], cells)  # padding -> spare slot
        voxel_ids = torch.arange(info.shape[1], device=dev).expand_as(cell)
        cell_voxel = torch.full((sim.batch_size, cells + 1), -1, dtype=torch.long, device=dev)
        cell_voxel.scatter_(1, cell, voxel_ids)
        materials = torch.zeros((sim.batch_size, cells + 1), dtype=torch.long, device=dev)
        materials.scatter_(1, cell, info[..., 2])
        onehot = torch.nn.functional.one_hot(materials[:, :cells], N_MATERIALS).to(dt)
        # Voxels are in reading order, so sorting actuator cells first keeps EvoGym's actuator order.
        is_act = real & torch.isin(info[..., 2], torch.tensor(ACTUATORS, device=dev))
        key = torch.where(is_act, cell, cells + 1)
        order = torch.sort(key, dim=1, stable=True).values[:, :cells]
        actuator_mask = order <= cells - 1
        actuator_cells = torch.where(actuator_mask, order, 0)
        if actuator_cells.shape[1] < cells:  # fewer voxel slots than cells: pad the rows
            extra = cells - actuator_cells.shape[1]
            actuator_cells = torch.nn.functional.pad(actuator_cells, (0, extra))
            actuator_mask = torch.nn.functional.pad(actuator_mask, (0, extra))
        # Table per robot: the box padded by the window radius (out of box = empty), then time.
        wide, tall = cols + 2 * WINDOW_RADIUS, rows + 2 * WINDOW_RADIUS
        time_row = wide * tall
        r, c = torch.meshgrid(torch.arange(rows), torch.arange(cols), indexing="ij")
        dr, dc = torch.meshgrid(torch.arange(WINDOW), torch.arange(WINDOW), indexing="ij")
        window = (r.reshape(-1, 1) + dr.reshape(1, -1)) * wide + (c.reshape(-1, 1) + dc.reshape(1, -1))
        window = torch.cat([window, torch.full((cells, 1), time_row)], dim=1).to(dev)  # (cells, 26)
        box = ((r + WINDOW_RADIUS) * wide + (c + WINDOW_RADIUS)).reshape(-1)
        if cells != WINDOW * WINDOW:
            raise ValueError(f"the 201-input controllers need a 5x5 box, got {rows}x{cols}")
        base = (torch.arange(sim.batch_size, device=dev) * (time_row + 1)).view(-1, 1, 1)
        global_rows = torch.cat([box, torch.tensor([time_row])]).to(dev).view(1, 1, -1) + base
        modular_rows = window[actuator_cells] + base
        return cls((rows, cols), cell_voxel[:, :cells], materials[:, :cells].to(dt), onehot, actuator_cells,
                   actuator_mask, global_rows, modular_rows)


def cell_values(sim: BatchSim, layout: CellLayout, volume_bug: bool = False) -> torch.Tensor:
    """(B, cells, 4) per cell: material index, volume, mean velocity (CELL_VALUES), from the
    simulator's current state."""
    volume = sim.voxel_volume()
    if volume_bug:  # the paper code's integer volume array on fixed bodies (method spec §3.3)
        volume = torch.trunc(volume)
    velocity = sim.voxel_velocity()
    idx = layout.cell_voxel.clamp(min=0)
    present = (layout.cell_voxel >= 0).to(volume.dtype)
    vol = torch.gather(volume, 1, idx) * present
    vel = torch.gather(velocity, 1, idx.unsqueeze(-1).expand(-1, -1, 2)) * present.unsqueeze(-1)
    return torch.cat([layout.cell_material.unsqueeze(-1), vol.unsqueeze(-1), vel], dim=-1)


def cell_features(sim: BatchSim, layout: CellLayout, volume_bug: bool = False) -> torch.Tensor:
    """(B, cells, 8) per-cell blocks: the material one-hot, volume, mean velocity."""
    return torch.cat([layout.cell_onehot, cell_values(sim, layout, volume_bug)[..., 1:]], dim=-1)


def time_input(sim: BatchSim) -> torch.Tensor:
    """(B, 1) step counter mod 25, raw, in the simulator's precision."""
    return (sim.steps % TIME_PERIOD).to(sim.backend.dtype).unsqueeze(-1)


def block_table(blocks: torch.Tensor, time: torch.Tensor, layout: CellLayout) -> torch.Tensor:
    """(B * (padded cells + 1), width): every robot's padded grid of cell blocks (8 features or
    the 4 CELL_VALUES), then its time block [time, 0, ...]. Out of the box reads like an empty cell."""
    b, _, width = blocks.shape
    rows, cols = layout.shape
    grid = torch.zeros((b, rows + 2 * WINDOW_RADIUS, cols + 2 * WINDOW_RADIUS, width),
                       dtype=blocks.dtype, device=blocks.device)
    if width == CELL_FEATURES:
        grid[..., EMPTY] = 1.0  # the one-hot of an empty cell; its CELL_VALUES are all 0
    grid[:, WINDOW_RADIUS:WINDOW_RADIUS + rows, WINDOW_RADIUS:WINDOW_RADIUS + cols] = blocks.view(b, rows, cols, -1)
    clock = torch.zeros((b, 1, width), dtype=blocks.dtype, device=blocks.device)
    clock[:, 0, 0] = time[:, 0]
    return torch.cat([grid.view(b, -1, width), clock], dim=1).view(-1, width)


def gather_rows(table: torch.Tensor, index: torch.Tensor, out: torch.Tensor | None) -> torch.Tensor:
    """One gather of 8-number blocks; `out` (reused across queries) spares a large allocation."""
    flat = index.reshape(-1)
    if out is None:
        out = torch.empty((flat.numel(), CELL_FEATURES), dtype=table.dtype, device=table.device)
    torch.index_select(table, 0, flat, out=out.view(-1, CELL_FEATURES))
    return out.view(*index.shape[:2], ROW_WIDTH)


def row_width(inputs: int) -> int:
    """Stored width of an observation row with `inputs` inputs."""
    return max(ROW_WIDTH, -(-inputs // CELL_FEATURES) * CELL_FEATURES)


def with_world(rows: torch.Tensor, world: torch.Tensor) -> torch.Tensor:
    """(B, ..., width) the paper's 201 inputs of each row, then the robot's world inputs, zero padded."""
    view = world.view(world.shape[0], *([1] * (rows.dim() - 2)), world.shape[1]).expand(*rows.shape[:-1], -1)
    inputs = INPUTS + world.shape[1]
    return torch.nn.functional.pad(torch.cat([rows[..., :INPUTS], view], dim=-1), (0, row_width(inputs) - inputs))


def global_observation(blocks: torch.Tensor, time: torch.Tensor, layout: CellLayout,
                       out: torch.Tensor | None = None) -> torch.Tensor:
    """(B, 208): the 201 global inputs, then zeros."""
    return gather_rows(block_table(blocks, time, layout), layout.global_rows, out)[:, 0]


def modular_observation(blocks: torch.Tensor, time: torch.Tensor, layout: CellLayout,
                        out: torch.Tensor | None = None) -> torch.Tensor:
    """(B, cells, 208): every actuator's 201 inputs, then zeros; rows past a robot's actuators are padding."""
    return gather_rows(block_table(blocks, time, layout), layout.modular_rows, out)
