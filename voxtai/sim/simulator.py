"""BatchSim: many heterogeneous robots advanced together on one task's terrain, each in its own copy
of the task's world (the robot and the world's other bodies, scene.py), state on the device.

    sim = BatchSim([biped, worm], arch="cpu", precision="f64", task="Walker-v0")
    sim.step(actions)              # (B, max_actuators) target ratios, one env step (30 substeps)
    sim.pos, sim.done, sim.reward  # torch tensors on the simulator's device

A finished robot (goal, instability) is frozen while the others go on. Walker-v0 runs on the
kernel's analytic ground row (its `fast_ground`); every other task's terrain, from worlds.py,
through the kernel's general terrain path. `pos` and the other point arrays hold an entry's robot
points first, then its other bodies' (`body_points`).
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import torch

from voxtai.sim import kernels
from voxtai.sim.backend import Backend, use_backend
from voxtai.sim.batch import pack
from voxtai.errors import VoxtaiError
from voxtai.sim.mesh import VOXEL_SIZE, build_mesh
from voxtai.sim.resident import ResidentArrays
from voxtai.sim.scene import combine, drawn_start
from voxtai.sim.threads import serial_pays
from voxtai.sim.worlds import check_start, load_world, terrain_arrays

MAX_BATCH = 1 << 17  # robots per simulator batch: about 5 GB of state and controllers at the most
SPILL_ABOVE_POINTS = 128  # off the CPU; see BatchSim.spilled


def local_array_sizes(rows: int, cols: int) -> tuple[int, int, int]:
    """Upper bounds on points, edges and voxels of any body in a rows x cols box.

    Points: every grid corner, plus one duplicate per interior corner where two voxels touch
    only diagonally. Edges: at most 4 sides and 2 diagonals per voxel.
    """
    return (rows + 1) * (cols + 1) + (rows - 1) * (cols - 1), 6 * rows * cols, rows * cols


def _require_real(values, name: str):
    """Real-valued numbers (int or float), as an array or tensor; strings, objects, complex refused."""
    if torch.is_tensor(values):
        ok = values.dtype.is_floating_point or not (values.dtype.is_complex or values.dtype == torch.bool)
        kind = str(values.dtype)
    else:
        values = np.asarray(values)
        ok, kind = values.dtype.kind in "iuf", str(values.dtype)
    if not ok:
        raise VoxtaiError(f"{name}: target ratios must be real numbers, got {kind} values")
    return values


class BatchSim:
    substeps = kernels  # the module whose `advance` step() launches (scripts/ab_kernel.py swaps in a variant)

    def __init__(self, bodies: Sequence, names: Sequence[str] | None = None, arch: str = "cpu",
                 precision: str = "f64", task: str = "Walker-v0", fast_ground: bool = True,
                 spill: bool | None = None):
        if len(bodies) == 0:
            raise VoxtaiError("a batch needs at least one body")
        if len(bodies) > MAX_BATCH:
            raise VoxtaiError(f"a batch of {len(bodies):,} robots is over the limit of {MAX_BATCH:,} per "
                              f"simulator batch")
        self.names = list(names) if names is not None else [f"body {i}" for i in range(len(bodies))]
        if len(self.names) != len(bodies):
            raise VoxtaiError(f"{len(self.names)} names for {len(bodies)} bodies")
        self.world = load_world(task)
        self.backend: Backend = use_backend(arch, precision)
        self.meshes = [build_mesh(b, n, self.world.robot_cell) for b, n in zip(bodies, self.names)]
        for m, n in zip(self.meshes, self.names):
            check_start(self.world, m.body, n)
        dev, dt = self.backend.device, self.backend.dtype
        self.walker_ground = fast_ground and task == "Walker-v0"
        self.terrain = terrain_arrays(self.world, dev, dt)
        self.scenes = [combine(m, self.world) for m in self.meshes]
        self.topology = pack(self.scenes, dev, dt)
        shape_p = self.topology.rest_pos.shape
        b = len(self.meshes)
        self.n_actuators = self.topology.n_actuators.cpu().numpy()
        self.max_actuators = int(self.n_actuators.max())

        def zeros(*shape, dtype=dt):
            return torch.zeros(shape, device=dev, dtype=dtype)

        # One array for the point state, so the kernel takes it as one argument (batch.Topology).
        self.state = zeros(4, *shape_p)
        self.pos, self.vel, self.vel_true, self.pos_last = self.state.unbind(0)
        self.has_bodies = bool(self.world.bodies)
        local_sizes = self._thread_local_sizes()
        self.spilled = self._spills(spill, local_sizes[0])
        # One compiled kernel per size of its thread-local arrays; one for every spilled world.
        self._local_sizes = (1, 1, 1) if self.spilled else local_sizes
        self._scratch = self._scratch_rows(zeros)
        self._resident: ResidentArrays | None = None  # the kernel's arguments on a Vulkan device
        self.status = zeros(b, 4, dtype=torch.int32)
        self.metrics = zeros(b, 4)
        self.draw_offsets = np.zeros((b, 2), np.int64)  # cells the drawn bodies are moved by (worlds.World.drawn)
        self.reset()

    def _thread_local_sizes(self) -> tuple[int, int, int]:
        """Points, edges and voxels of the kernel's thread-local arrays: the bounds of the batch's
        bounding box, and in a world with other bodies their counts added, rounded up to a power
        of two so that worlds of similar size share one compiled kernel (its loops run to each
        entry's own counts); of its springs only the live ones (batch.pack), the only ones the
        kernel reads: for a 5x5 robot the four large worlds then share two kernels, compiled in 24
        and 14 s quick (with all their springs also two, 52 and 19 s)."""
        rows, cols = max(m.body.shape[0] for m in self.meshes), max(m.body.shape[1] for m in self.meshes)
        sizes = local_array_sizes(rows, cols)
        if not self.has_bodies:
            return sizes
        extra = [sum(getattr(b.mesh, k) for b in self.world.bodies) for k in ("n_points", "n_edges", "n_voxels")]
        counts = self.topology.counts[0]
        extra[1] -= int(counts[1] - counts[6])  # the world's inert springs (a robot has none)
        return tuple(1 << (a + e - 1).bit_length() for a, e in zip(sizes, extra))

    def _spills(self, spill: bool | None, local_points: int) -> bool:
        """Whether each entry's working state lives in global scratch rows (kernels.advance's
        `spilled`). Off the CPU a world of hundreds of points does, and so does every world with
        other bodies on Vulkan, whose thread-local arrays lavapipe compiles for minutes (Pusher-v0:
        over 3 min against 30 s; a step then costs 0.13 s against 0.16 s spilled, batch 16); every
        other world runs in thread-local arrays (Walker-v0 on lavapipe: 0.10 s a step against 0.15 s
        spilled). On the CPU, where Taichi keeps vectors whole (backend.use_backend), thread-local
        arrays of the largest world compile in about a minute and step it 3x as fast as the scratch
        rows, with the same bits. `spill` overrides the choice (the tests run the scratch rows on
        the CPU). local_points: the thread-local arrays' points (_thread_local_sizes)."""
        if spill is None:
            spill = self.has_bodies and (self.backend.resident or (
                self.backend.arch != "cpu" and local_points > SPILL_ABOVE_POINTS))
        return bool(spill) and self.has_bodies

    def _scratch_rows(self, zeros) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """advance()'s flat scratch arrays (reals, ints, boxes) for a spilled batch; one element
        each, never read, otherwise."""
        if not self.spilled:
            return zeros(1), zeros(1, dtype=torch.int32), zeros(1)
        b, n_p = self.topology.rest_pos.shape[:2]
        n_e, n_v = self.topology.edges.shape[1], self.topology.voxels.shape[1]
        return (zeros(b * len(kernels.SPILL_REALS) * max(2 * n_p, n_e)),
                zeros(b * len(kernels.SPILL_INTS) * max(4 * n_v, 2 * n_p, n_e), dtype=torch.int32),
                zeros(b * (n_v + n_v // kernels.CHUNK + 1) * 4))

    @property
    def batch_size(self) -> int:
        return len(self.meshes)

    def place_drawn(self, offsets: np.ndarray, mask: np.ndarray | None = None) -> None:
        """Put the drawn bodies of the entries in `mask` (all when None) at `offsets`, (B, 2) cells
        from where the world file has them, as their start positions for the next reset."""
        if not self.world.drawn:
            raise VoxtaiError(f"{self.world.task} has no randomly placed bodies")
        offsets = np.asarray(offsets, dtype=np.int64).reshape(self.batch_size, 2)
        rows = np.arange(self.batch_size) if mask is None else np.flatnonzero(np.asarray(mask))
        t = self.topology
        for r in rows:
            offset = tuple(int(v) for v in offsets[r])
            start = drawn_start(self.world, self.scenes[r], offset)
            t.rest_pos[r, : len(start)] = torch.from_numpy(start).to(t.rest_pos)
            self.draw_offsets[r] = offset

    def body_points(self, name: str) -> torch.Tensor:
        """(B, n) indices of the points of body `name` ("robot" or one of the world's) in each entry
        (the world's bodies follow the robot, whose point count varies; "robot" is padded with its
        last point)."""
        scene = self.scenes[0]
        if name not in scene.names:
            raise VoxtaiError(f"{self.world.task} has no body {name!r}; it has {', '.join(scene.names)}")
        k = scene.names.index(name)
        if k == 0:
            n = self.topology.n_points.long()
            return torch.minimum(torch.arange(int(n.max()), device=n.device)[None, :], n[:, None] - 1)
        lo, hi = scene.point_ranges[k]
        start = self.topology.n_points.long()[:, None] + (lo - scene.robot_points)
        return start + torch.arange(hi - lo, device=start.device)[None, :]

    def gather_points(self, field: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
        """(B, n, 2) rows `index` (B, n) of a point field (B, NP, 2)."""
        return torch.gather(field, 1, index[..., None].expand(-1, -1, field.shape[-1]))

    def reset(self, mask: torch.Tensor | None = None) -> None:
        """EvoGym's reset: rest positions, zero velocities, goals and rest lengths at build length.

        With a (B,) bool `mask`, only those robots restart (a vector env's autoreset)."""
        t = self.topology
        if mask is None:
            self.pos.copy_(t.rest_pos)
            self.pos_last.copy_(t.rest_pos)
            self.vel.zero_()
            self.vel_true.zero_()
            self.status.zero_()
            self.metrics.zero_()
            kernels.measure_start(self.pos, self.topology.counts, self.metrics)
            self._start_metrics = self.metrics.clone()
            return
        m = mask.to(device=self.pos.device, dtype=torch.bool)
        self.pos[m] = t.rest_pos[m]
        self.pos_last[m] = t.rest_pos[m]
        self.vel[m] = 0
        self.vel_true[m] = 0
        self.status[m] = 0
        self.metrics[m] = self._start_metrics[m]

    def check_actions(self, actions) -> torch.Tensor:
        """Actions as a (B, max_actuators) tensor on the device; a list of per-robot arrays is padded."""
        dev, dt = self.backend.device, self.backend.dtype
        if isinstance(actions, (list, tuple)):
            for r, a in enumerate(actions):
                _require_real(a, f"{self.names[r]}: actions" if r < len(self.names) else "actions")
            if len(actions) != self.batch_size:
                raise VoxtaiError(f"got actions for {len(actions)} robots, the batch has {self.batch_size}")
            padded = torch.zeros((self.batch_size, max(self.max_actuators, 1)), dtype=dt, device=dev)
            for r, a in enumerate(actions):
                a = torch.as_tensor(np.asarray(a, dtype=np.float64) if not torch.is_tensor(a) else a)
                if a.ndim != 1 or a.shape[0] != self.n_actuators[r]:
                    raise VoxtaiError(
                        f"{self.names[r]}: action array has shape {tuple(a.shape)}, "
                        f"expected ({self.n_actuators[r]},) - one target ratio per actuator")
                padded[r, : a.shape[0]] = a.to(device=dev, dtype=dt)
            actions = padded
        else:
            actions = torch.as_tensor(_require_real(actions, "actions"))
            if actions.shape != (self.batch_size, self.max_actuators):
                raise VoxtaiError(
                    f"action array has shape {tuple(actions.shape)}, expected "
                    f"({self.batch_size}, {self.max_actuators}) - one row per robot, padded to the most actuators")
            actions = actions.to(device=dev, dtype=dt).contiguous()
        bad = torch.isnan(actions).any(dim=1)
        if bool(bad.any()):
            names = [self.names[i] for i in torch.nonzero(bad).flatten().tolist()]
            raise VoxtaiError(f"NaN action for {', '.join(names[:5])}{' ...' if len(names) > 5 else ''}")
        return actions

    def step(self, actions, n_steps: int = 1) -> None:
        """Hold `actions` for n_steps env steps (each 30 substeps) on every unfinished robot."""
        a = self.check_actions(actions)
        t = self.topology
        work_s = self.batch_size * n_steps * kernels.ROBOT_STEP_CPU_S[self.backend.precision]
        serial = serial_pays(work_s, self.backend.arch)
        spread = 1 if self.backend.gpu or serial else self.substeps.CPU_SPREAD
        if not self.backend.resident:
            g, k = self.terrain, self.substeps
            k.advance(n_steps, 0, 0, 0, k.SUBSTEPS, spread, serial, 0, *self._local_sizes, self.walker_ground,
                      self.has_bodies, self.spilled, a, self.state, self.status, self.metrics, t.counts, t.edges, t.edge_params,
                      t.voxels, t.points, g.geometry, g.flags, g.cells, *self._scratch)
            return
        if self._resident is None:
            self._resident = ResidentArrays(self.substeps, self.substeps.SCENE_PARTS if self.has_bodies else 0,
                                            (*self._local_sizes, self.walker_ground, self.has_bodies, self.spilled), t,
                                            self.terrain, self._scratch, self.state, self.status, self.metrics)
        self._resident.step(a, n_steps)

    def halt(self, mask: torch.Tensor) -> None:
        """End the episodes of the robots in `mask` (e.g. at the time limit): they no longer move."""
        self.status[:, kernels.DONE] |= mask.to(device=self.status.device, dtype=torch.int32)

    # What later stages read, all on the device.
    @property
    def done(self) -> torch.Tensor:
        return self.status[:, kernels.DONE].bool()

    @property
    def steps(self) -> torch.Tensor:
        return self.status[:, kernels.STEPS]

    @property
    def unstable(self) -> torch.Tensor:
        return self.status[:, kernels.UNSTABLE].bool()

    @property
    def reached_goal(self) -> torch.Tensor:
        return self.status[:, kernels.GOAL].bool()

    @property
    def reward(self) -> torch.Tensor:
        """Walker-v0 reward of each robot's last step."""
        return self.metrics[:, kernels.LAST_REWARD]

    @property
    def total_reward(self) -> torch.Tensor:
        return self.metrics[:, kernels.REWARD_SUM]

    @property
    def com_x(self) -> torch.Tensor:
        return self.metrics[:, kernels.COM_X]

    @property
    def com_x0(self) -> torch.Tensor:
        return self.metrics[:, kernels.COM_X0]

    def voxel_corners(self, field: torch.Tensor) -> torch.Tensor:
        """(B, NV, 4, 2) values of `field` at each voxel's corners TL, TR, BR, BL."""
        b, n_v, _ = self.topology.vox_points.shape
        idx = self.topology.vox_points.long().reshape(b, n_v * 4, 1).expand(-1, -1, 2)
        return torch.gather(field, 1, idx).reshape(b, n_v, 4, 2)

    # Sums below are written out term by term: a torch reduction may pick its summation order by
    # the tensor's shape, and a robot's observation must not depend on the batch it is in.
    def voxel_volume(self) -> torch.Tensor:
        """(B, NV) shoelace area of each voxel's corner polygon (rest: 0.01); padding is 0."""
        c = self.voxel_corners(self.pos)
        x, y = c[..., 0], c[..., 1]
        twice = x[..., 0] * y[..., 1] - x[..., 1] * y[..., 0]
        for j in (1, 2, 3):
            k = (j + 1) % 4
            twice = twice + (x[..., j] * y[..., k] - x[..., k] * y[..., j])
        return 0.5 * torch.abs(twice) * self.voxel_mask()

    def voxel_velocity(self) -> torch.Tensor:
        """(B, NV, 2) mean RK4 velocity of each voxel's four corners; padding is 0."""
        c = self.voxel_corners(self.vel)
        total = ((c[:, :, 0] + c[:, :, 1]) + c[:, :, 2]) + c[:, :, 3]
        return total / 4 * self.voxel_mask()[..., None]

    def voxel_mask(self) -> torch.Tensor:
        n_v = self.topology.vox_points.shape[1]
        mask = torch.arange(n_v, device=self.pos.device)[None, :] < self.topology.n_voxels[:, None]
        return mask.to(self.pos.dtype)

    def positions(self, robot: int, grid_units: bool = True) -> np.ndarray:
        """(2, n_points) positions of one robot, EvoGym's point order, like `object_pos_at_time`."""
        n = self.meshes[robot].n_points
        p = self.pos[robot, :n].double().cpu().numpy().T
        return p / VOXEL_SIZE if grid_units else p

    def velocities(self, robot: int, grid_units: bool = True) -> np.ndarray:
        n = self.meshes[robot].n_points
        v = self.vel[robot, :n].double().cpu().numpy().T
        return v / VOXEL_SIZE if grid_units else v
