"""Neural controllers as flat genomes, evaluated for a whole population in one torch call.

Both are Linear(201 -> 32) -> ReLU -> Linear(32 -> k) -> sigmoid (method spec §4):
  modular: k = 1, one network shared by every actuator voxel, applied to each actuator's window row;
  global:  k = cells (25), one network for the body; outputs at non-actuator cells are dropped.
Target length ratio = 0.6 + sigmoid(z), in (0.6, 1.6).

Genomes are flat vectors in PyTorch's `parameters_to_vector` order: W1 (32 x 201, [out, in]), b1,
W2 (k x 32), b2. A population is a (B, n_params) tensor, one genome per robot, and `Policy` runs
all of it in one batched matmul per layer; modular rows are padded to the box's cell count and
degenerate matrix dimensions to 8, so a robot's actions do not depend on the batch it is in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from voxtai.errors import VoxtaiError
from voxtai.control.observations import INPUTS, row_width

HIDDEN = 32
KINDS = ("modular", "global")
ACTION_OFFSET = 0.6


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


# Below this many rows or outputs, BLAS takes matrix-vector paths whose rounding depends on the
# batch size (measured with MKL); padding both to at least 8 makes every robot's result the same
# whatever else is in the batch.
MIN_BLAS_DIM = 8


@dataclass
class Policy:
    """A population's weights, laid out once per episode for the batched forward pass."""

    arch: Architecture
    w1t: torch.Tensor  # (B, 208, 32): rows past the inputs are zero (observations.row_width)
    b1: torch.Tensor  # (B, 1, 32)
    w2t: torch.Tensor  # (B, 32, max(outputs, 8)), zero columns past the outputs
    b2: torch.Tensor  # (B, 1, max(outputs, 8))

    @classmethod
    def of(cls, arch: Architecture, genomes: torch.Tensor) -> "Policy":
        w1, b1, w2, b2 = arch.layers(genomes)
        w1t = torch.nn.functional.pad(w1.transpose(1, 2), (0, 0, 0, row_width(arch.inputs) - arch.inputs))
        w1t = w1t.contiguous()
        pad = max(arch.outputs, MIN_BLAS_DIM) - arch.outputs
        w2t = torch.nn.functional.pad(w2.transpose(1, 2), (0, pad)).contiguous()
        b2 = torch.nn.functional.pad(b2, (0, pad)).unsqueeze(1)
        return cls(arch, w1t, b1.unsqueeze(1).contiguous(), w2t, b2)

    def subset(self, robots: torch.Tensor) -> "Policy":
        """The weights of some robots only (a copy, made once per episode)."""
        return Policy(self.arch, self.w1t[robots], self.b1[robots], self.w2t[robots], self.b2[robots])

    def __call__(self, inputs: torch.Tensor) -> torch.Tensor:
        """sigmoid(MLP(inputs)) per robot: (B, rows, 208) -> (B, rows, outputs)."""
        rows = inputs.shape[1]
        if rows < MIN_BLAS_DIM:
            inputs = torch.nn.functional.pad(inputs, (0, 0, 0, MIN_BLAS_DIM - rows))
        hidden = torch.baddbmm(self.b1, inputs, self.w1t).relu_()
        out = torch.baddbmm(self.b2, hidden, self.w2t).sigmoid_()
        return out[:, :rows, : self.arch.outputs]

    def actions(self, observation: torch.Tensor, actuator_cells: torch.Tensor | None, n_actions: int) -> torch.Tensor:
        """(B, n_actions) target ratios, each robot's actuators in reading order (padding ignored).

        observation: modular (B, rows, 208), one row per actuator; global (B, 208), whose outputs
        are picked at `actuator_cells` (the modular controller does not need them).
        """
        if self.arch.kind == "modular":
            ratio = self(observation)[:, :n_actions, 0]  # row j = actuator j
        else:
            out = self(observation.unsqueeze(1))[:, 0, :]  # one output per cell
            ratio = torch.gather(out, 1, actuator_cells[:, :n_actions])
        return ACTION_OFFSET + ratio
