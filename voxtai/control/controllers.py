"""Neural controllers as flat genomes, evaluated for a whole population in one torch call.

Both are Linear(201 -> 32) -> ReLU -> Linear(32 -> k) -> sigmoid (method spec §4):
  modular: k = 1, one network shared by every actuator voxel, applied to each actuator's window row;
  global:  k = cells (25), one network for the body; outputs at non-actuator cells are dropped.
Target length ratio = 0.6 + sigmoid(z), in (0.6, 1.6).

Genomes are flat vectors in PyTorch's `parameters_to_vector` order: W1 (32 x 201, [out, in]), b1,
W2 (k x 32), b2. A population is a (B, n_params) tensor, one genome per robot, and `Policy` runs
all of it in one launch of the forward kernel (forward.py), whose fixed order of operations gives
the same bits on every machine and whatever else is in the batch.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import taichi as ti
import torch

from voxtai.control import forward
from voxtai.control.observations import CELL_FEATURES, CELL_VALUES, INPUTS
from voxtai.errors import VoxtaiError
from voxtai.sim.backend import PRECISIONS, current_backend, use_backend
from voxtai.sim.threads import serial_pays

HIDDEN = 32
KINDS = ("modular", "global")
ACTION_OFFSET = 0.6
# One input row's forward pass on one CPU core, at the least (about 100 non-zero inputs times 32
# hidden units); it decides which launches are too small for the thread pool (threads.py).
FORWARD_ROW_CPU_S = {torch.float64: 1.5e-6, torch.float32: 1.0e-6}


@dataclass(frozen=True)
class Architecture:
    kind: str
    cells: int = 25
    inputs: int = INPUTS
    hidden: int = HIDDEN

    def __post_init__(self):
        if self.kind not in KINDS:
            raise VoxtaiError(f"unknown controller {self.kind!r}; choose modular or global")

    def takes(self, shapes) -> bool:
        """Whether bodies of these (rows, cols) shapes share one box of this network's cells."""
        shapes = set(shapes)
        return len(shapes) == 1 and math.prod(next(iter(shapes))) == self.cells

    @property
    def outputs(self) -> int:
        return 1 if self.kind == "modular" else self.cells

    @property
    def shapes(self) -> list[tuple[int, ...]]:
        return [(self.hidden, self.inputs), (self.hidden,), (self.outputs, self.hidden), (self.outputs,)]

    @property
    def n_params(self) -> int:
        return sum(math.prod(s) for s in self.shapes)

    def layers(self, genomes: torch.Tensor) -> list[torch.Tensor]:
        """Views (B, *shape) of W1, b1, W2, b2 into a (B, n_params) population."""
        out, start = [], 0
        for shape in self.shapes:
            size = math.prod(shape)
            out.append(genomes[:, start:start + size].view(genomes.shape[0], *shape))
            start += size
        return out

    def check(self, genomes: torch.Tensor, name: str = "genome") -> torch.Tensor:
        if genomes.ndim == 1:
            genomes = genomes.unsqueeze(0)
        if genomes.ndim != 2 or genomes.shape[1] != self.n_params:
            raise VoxtaiError(f"{name}: a {self.kind} genome has {self.n_params} parameters, "
                              f"got shape {tuple(genomes.shape)}")
        if not torch.isfinite(genomes).all():
            raise VoxtaiError(f"{name}: genome contains NaN or infinite values")
        return genomes


def init_genomes(arch: Architecture, count: int, generator: torch.Generator,
                 dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """PyTorch's default nn.Linear initialisation, U(-1/sqrt(fan_in), 1/sqrt(fan_in)) for every
    weight and bias (kaiming_uniform with a = sqrt(5) reduces to this), from a seeded generator."""
    parts = []
    for shape, fan_in in zip(arch.shapes, (arch.inputs, arch.inputs, arch.hidden, arch.hidden)):
        bound = 1.0 / math.sqrt(fan_in)
        u = torch.rand((count, math.prod(shape)), generator=generator, dtype=torch.float64)
        parts.append((u * 2 - 1) * bound)
    return torch.cat(parts, dim=1).to(dtype)


def to_module(arch: Architecture, genome: torch.Tensor) -> torch.nn.Sequential:
    """One genome as the equivalent torch module (for inspection and round-trip tests)."""
    net = torch.nn.Sequential(
        torch.nn.Linear(arch.inputs, arch.hidden), torch.nn.ReLU(),
        torch.nn.Linear(arch.hidden, arch.outputs), torch.nn.Sigmoid(),
    ).to(genome.dtype)
    torch.nn.utils.vector_to_parameters(genome.detach().clone(), net.parameters())
    return net


def _backend_for(dtype: torch.dtype):
    """The running Taichi backend, in the precision of `dtype` (the CPU's if none runs yet)."""
    current = current_backend()
    precision = next(name for name, d in PRECISIONS.items() if d == dtype)
    return use_backend(current.arch if current else "cpu", precision)


@dataclass
class Policy:
    """A population's weights, laid out once per episode for the forward kernel (forward.py): one
    table per layer, each input's (or hidden unit's) weights contiguous, the biases last."""

    arch: Architecture
    hidden_weights: torch.Tensor  # (B, inputs + 1, hidden): W1 transposed, then b1
    output_weights: torch.Tensor  # (B, hidden + 1, outputs): W2 transposed, then b2

    @classmethod
    def of(cls, arch: Architecture, genomes: torch.Tensor) -> "Policy":
        w1, b1, w2, b2 = arch.layers(genomes)
        return cls(arch, torch.cat([w1.transpose(1, 2), b1[:, None]], dim=1).contiguous(),
                   torch.cat([w2.transpose(1, 2), b2[:, None]], dim=1).contiguous())

    def work_s(self, rows: int) -> float:
        """One core's time for the forward pass of `rows` input rows (threads.serial_pays)."""
        return rows * FORWARD_ROW_CPU_S[self.hidden_weights.dtype]

    def actions(self, table: torch.Tensor, rows: torch.Tensor, counts: torch.Tensor, cells: torch.Tensor,
                world: torch.Tensor, out: torch.Tensor, serial: bool, offset: float = ACTION_OFFSET) -> torch.Tensor:
        """`out` (B, n_actions): offset + sigmoid(output) for each robot's actuators in reading order
        (columns past a robot's `counts` are left as they are). The inputs of row r are the table
        blocks rows[:, r] and then world[:, r or 0] (forward.py says how); cells (B, >= n_actions)
        is the global controller's output of each actuator. `serial`: on the calling thread."""
        backend = _backend_for(table.dtype)
        run = forward.kernel(self.arch.hidden, {"f64": ti.f64, "f32": ti.f32}[backend.precision])
        run(self.arch.kind == "modular", serial, offset, table, rows, counts, cells, world, self.hidden_weights,
            self.output_weights, out)
        return out

    def __call__(self, inputs: torch.Tensor) -> torch.Tensor:
        """sigmoid(MLP(inputs)) per robot on dense observation rows (as observations.py writes them:
        each window cell's material a one-hot): (B, rows, width >= inputs) -> (B, rows, outputs)."""
        b, n_rows, width = inputs.shape
        if width < INPUTS:
            raise VoxtaiError(f"observation rows of {width} numbers; the controller reads {INPUTS} or more")
        cells = inputs[..., :forward.TIME_INPUT].reshape(b, n_rows, forward.CELL_BLOCKS, CELL_FEATURES)
        onehot = cells[..., :forward.ONE_HOT]
        if not (((onehot == 0) | (onehot == 1)).all() and (onehot.sum(dim=-1) == 1).all()):
            raise VoxtaiError("observation rows: each window cell's first 5 numbers must be a one-hot material")
        clock = torch.nn.functional.pad(inputs[..., forward.TIME_INPUT:forward.TIME_INPUT + 1, None], (0, CELL_VALUES - 1))
        blocks = torch.cat([onehot.argmax(dim=-1, keepdim=True).to(inputs.dtype), cells[..., forward.ONE_HOT:]], dim=-1)
        table = torch.cat([blocks, clock], dim=2).reshape(-1, CELL_VALUES).contiguous()
        rows = torch.arange(table.shape[0], dtype=torch.int32, device=inputs.device).view(b, n_rows, -1)
        world = inputs[..., forward.FIRST_WORLD_INPUT:self.arch.inputs]
        world = world.contiguous() if world.shape[-1] else torch.zeros((b, 1, 1), dtype=inputs.dtype)
        serial = serial_pays(self.work_s(b * n_rows), _backend_for(inputs.dtype).arch)
        if self.arch.kind == "modular":
            counts = torch.full((b,), n_rows, dtype=torch.int32)
            out = torch.empty((b, n_rows), dtype=inputs.dtype)
            return self.actions(table, rows, counts, counts[:, None], world, out, serial, 0.0).unsqueeze(-1)
        outputs = self.arch.outputs
        cells = torch.arange(outputs, dtype=torch.int32).expand(b, -1).contiguous()
        counts = torch.full((b,), outputs, dtype=torch.int32)
        return torch.stack([self.actions(table, rows[:, r:r + 1].contiguous(), counts, cells,
                                         world[:, r:r + 1].contiguous() if world.shape[1] > 1 else world,
                                         torch.empty((b, outputs), dtype=inputs.dtype), serial, 0.0)
                            for r in range(n_rows)], dim=1)
