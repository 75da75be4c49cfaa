"""The machine a run computes on, recorded in its config.toml, and what of it can change its bits.

ARITHMETIC numbers the way voxtai computes what a run's bits depend on beyond IEEE 754's basic
operations:
  1  every run before 2026-12-22: the controllers' forward pass in torch (BLAS, torch's sigmoid),
     the C library's tanh and acos in the simulator, torch.randn for mutations. Its bits depend
     on the CPU type (the repro study's champions born on an Intel VM score otherwise on AMD).
  2  the forward kernel (control/forward.py), fmath's tanh, acos and sigmoid, noise.py's
     normals: the same bits on every x86-64 CPU type (tests/test_same_bits.py runs it under
     QEMU's Nehalem, SandyBridge, Haswell and EPYC-Rome).
Under arithmetic 2 a run's bits still depend on the versions of torch (its generator's uniform
draws), Taichi (its code generation) and numpy (the body generator), and on the CPU architecture
(only x86-64 is tested), so a run that continues where any of these differ says so. The record
also names voxtai's own code (its git commit), so that a run's config.toml says on which commits
it was computed; commits keep a run's bits unless a change says otherwise, so a new one is
recorded, not noted.
"""

from __future__ import annotations

import dataclasses
import functools
import platform
import subprocess
from importlib import metadata
from pathlib import Path

from voxtai.evolve.config import MachineRecord

ARITHMETIC = 2
ARITHMETICS = {1: "torch's BLAS forward pass, the C library's tanh and acos, torch.randn: bits depend on the CPU type",
               2: "voxtai's fixed-order forward kernel and functions: the same bits on every x86-64 CPU type"}
# The instruction sets that libraries pick their code by (numpy's names), for the record.
ISA_FEATURES = ("SSE42", "AVX", "FMA3", "AVX2", "AVX512F", "AVX512_SKX", "ASIMD", "SVE")
BIT_FIELDS = ("arithmetic", "architecture", "torch", "taichi", "numpy")


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


@functools.lru_cache(maxsize=1)
def voxtai_code() -> str:
    """The git commit voxtai runs from (12 hex digits, "-dirty" with uncommitted changes), or
    "voxtai <version>" where it is not a git checkout (an installed wheel)."""
    try:
        described = subprocess.run(["git", "describe", "--always", "--dirty", "--abbrev=12", "--exclude", "*"],
                                   cwd=Path(__file__).resolve().parent, capture_output=True, text=True, timeout=10)
        if described.returncode == 0 and described.stdout.strip():
            return described.stdout.strip()
    except (OSError, subprocess.SubprocessError):
        pass
    try:
        return f"voxtai {metadata.version('voxtai')}"
    except metadata.PackageNotFoundError:
        return "unknown"


def this_machine(from_generation: int) -> MachineRecord:
    import numpy
    import taichi
    import torch

    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # numpy 1.x
        from numpy.core._multiarray_umath import __cpu_features__ as features
    isa = " ".join(f for f in ISA_FEATURES if features.get(f))
    return MachineRecord(from_generation=from_generation, arithmetic=ARITHMETIC, cpu=_cpu_model(),
                         architecture=platform.machine(), isa=isa, python=platform.python_version(),
                         torch=torch.__version__, taichi=".".join(map(str, taichi.__version__)), numpy=numpy.__version__,
                         code=voxtai_code())


def same_machine(before: MachineRecord, now: MachineRecord) -> bool:
    """Everything recorded alike but where each began (so a run resumed on its machine records nothing)."""
    return dataclasses.replace(before, from_generation=now.from_generation) == now


def bit_changes(before: MachineRecord, now: MachineRecord) -> list[str]:
    """What differs between two machines that can change a run's bits, as 'field a -> b'."""
    return [f"{name} {getattr(before, name)} -> {getattr(now, name)}" for name in BIT_FIELDS
            if getattr(before, name) != getattr(now, name)]


def note_changes(out: Path, before: MachineRecord | None, now: MachineRecord) -> str | None:
    """One line saying that a run continues where its bits can change, or None."""
    if before is None:
        return None
    changes = bit_changes(before, now)
    if not changes:
        return None
    return (f"note: {out} continues from generation {now.from_generation} where its bits can change "
            f"({'; '.join(changes)}): the rest of the run is not the run an unbroken one would be")
