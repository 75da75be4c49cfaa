"""Standard normal deviates with the same bits on every machine, for the controllers' mutations.

torch.randn goes through the C library's log, sin and cos, which glibc builds differently for CPUs
with and without FMA: 1,274 of 2e6 float64 draws differed between QEMU's Nehalem and an AMD EPYC
(2026-12-22), so nearly every 6,497-parameter mutation did. Here: Marsaglia's polar method on
torch's uniform doubles (bit operations on the generator's integers), with a logarithm written in
numpy's elementwise +, -, *, /, sqrt and frexp, which IEEE 754 rounds the same everywhere. (Not
torch's: its float64 sqrt goes to MKL's vector library, which rounds it by CPU type, within an ulp.)

The runs made before (arithmetic 1, runs/machine.py) drew torch.randn; `legacy=True` still does,
so that their logs replay (rebuild.py).
"""

from __future__ import annotations

import math

import numpy as np
import torch

from voxtai.sim.fmath import LN2_HI, LN2_LO

POLAR_ACCEPTANCE = math.pi / 4  # the share of uniform pairs inside the unit disc
# log(1 + f) = 2 atanh(s), s = f / (2 + f): 2 (s + s^3/3 + s^5/5 + ...); |s| <= 0.172 on the reduced
# range, where the first term left out (s^25 / 25) is below 2^-67.
ATANH_COEFFS = tuple(2.0 / (2 * n + 1) for n in range(12))
SQRT_HALF = math.sqrt(0.5)


def log(x: np.ndarray) -> np.ndarray:
    """Natural logarithm of positive finite float64 values, within a few ulp."""
    mantissa, exponent = np.frexp(x)  # x = m 2^e, m in [1/2, 1)
    low = mantissa < SQRT_HALF
    mantissa = np.where(low, mantissa * 2.0, mantissa)  # now in [sqrt(1/2), sqrt(2))
    e = (exponent - low).astype(np.float64)
    f = mantissa - 1.0  # exact
    s = f / (f + 2.0)
    z = s * s
    series = np.full_like(z, ATANH_COEFFS[-1])
    for c in reversed(ATANH_COEFFS[:-1]):
        series = series * z + c
    return e * LN2_HI + (s * series + e * LN2_LO)


def standard_normal(count: int, generator: torch.Generator) -> torch.Tensor:
    """(count,) float64 N(0, 1) deviates drawn from `generator`: pairs of uniforms on (-1, 1)^2
    inside the unit disc (others are drawn again), each pair giving two deviates."""
    parts, have = [], 0
    while have < count:
        pairs = math.ceil((count - have) / 2 / POLAR_ACCEPTANCE * 1.05) + 8
        u = torch.rand((pairs, 2), generator=generator, dtype=torch.float64).numpy() * 2.0 - 1.0
        s = u[:, 0] * u[:, 0] + u[:, 1] * u[:, 1]
        inside = (s < 1.0) & (s > 0.0)
        u, s = u[inside], s[inside]
        parts.append((u * np.sqrt(-2.0 * log(s) / s)[:, None]).reshape(-1))
        have += parts[-1].size
    return torch.from_numpy(np.concatenate(parts)[:count])


def normal_noise(shape: tuple[int, ...], generator: torch.Generator, legacy: bool = False) -> torch.Tensor:
    """float64 N(0, 1) noise of `shape`; `legacy`: torch.randn, as arithmetic-1 runs drew it."""
    if legacy:
        return torch.randn(shape, generator=generator, dtype=torch.float64)
    return standard_normal(math.prod(shape), generator).view(shape)
