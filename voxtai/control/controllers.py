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

import torch

from voxtai.control import forward
from voxtai.control.observations import CELL_FEATURES, INPUTS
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
    """A population's weights, laid out once per episode for the forward kernel (forward.py)."""

    arch: Architecture
    w1t: torch.Tensor  # (B, inputs, hidden): W1 transposed, so that a thread reads one input's weights at once
    b1: torch.Tensor  # (B, hidden)
    w2t: torch.Tensor  # (B, hidden, outputs)
    b2: torch.Tensor  # (B, outputs)

    @classmethod
    def of(cls, arch: Architecture, genomes: torch.Tensor) -> "Policy":
        w1, b1, w2, b2 = arch.layers(genomes)
        return cls(arch, w1.transpose(1, 2).contiguous(), b1.contiguous(), w2.transpose(1, 2).contiguous(),
                   b2.contiguous())

    def actions(self, table: torch.Tensor, rows: torch.Tensor, counts: torch.Tensor, cells: torch.Tensor,
                world: torch.Tensor, n_actions: int, offset: float = ACTION_OFFSET) -> torch.Tensor:
        """(B, n_actions) offset + sigmoid(output) for each robot's actuators in reading order (past
        a robot's `counts`, 1.0): the inputs of row r are the table blocks rows[:, r] and then
        world[:, r or 0] (forward.forward says how), cells (B, >= n_actions) the global
        controller's output of each actuator."""
        b = rows.shape[0]
        out = torch.ones((b, n_actions), dtype=table.dtype, device=table.device)
        backend = _backend_for(table.dtype)
        rows_run = counts.sum() if self.arch.kind == "modular" else b
        serial = serial_pays(float(rows_run) * FORWARD_ROW_CPU_S[table.dtype], backend.arch)
        forward.forward(self.arch.kind == "modular", self.arch.hidden, serial, offset, table, rows, counts, cells,
                        world, self.w1t, self.b1, self.w2t, self.b2, out)
        return out

    def __call__(self, inputs: torch.Tensor) -> torch.Tensor:
        """sigmoid(MLP(inputs)) per robot on dense rows (an observation as observations.py writes it):
        (B, rows, width >= inputs) -> (B, rows, outputs)."""
        b, n_rows, width = inputs.shape
        blocks = forward.FIRST_WORLD_INPUT - 1 + CELL_FEATURES  # the 25 cell blocks and the time block
        padded = torch.nn.functional.pad(inputs, (0, max(0, blocks - width)))
        table = padded[..., :blocks].reshape(-1, CELL_FEATURES).contiguous()
        rows = torch.arange(table.shape[0], dtype=torch.int32, device=inputs.device).view(b, n_rows, -1)
        world = inputs[..., forward.FIRST_WORLD_INPUT:self.arch.inputs]
        world = world.contiguous() if world.shape[-1] else torch.zeros((b, 1, 1), dtype=inputs.dtype)
        if self.arch.kind == "modular":
            counts = torch.full((b,), n_rows, dtype=torch.int32)
            return self.actions(table, rows, counts, counts[:, None], world, n_rows, 0.0).unsqueeze(-1)
        outputs = self.arch.outputs
        cells = torch.arange(outputs, dtype=torch.int32).expand(b, -1).contiguous()
        return torch.stack([self.actions(table, rows[:, r:r + 1].contiguous(), torch.full((b,), outputs, dtype=torch.int32),
                                         cells, world[:, r:r + 1].contiguous() if world.shape[1] > 1 else world,
                                         outputs, 0.0) for r in range(n_rows)], dim=1)
