"""tanh and acos that compile everywhere the kernels run.

SPIR-V (Taichi's Vulkan backend) has no 64-bit transcendental functions: GLSL.std.450's Tanh,
Exp, Acos, Atan ... take 16- and 32-bit floats only, on every Vulkan driver. So in float64 on
such a backend these are written here in the arithmetic SPIR-V does have (+, *, /, sqrt, exact
powers of two): range reduction, then a Taylor polynomial whose truncation error is below
float64's round-off on the reduced range. They agree with the C library to a few units in the
last place (tests/test_fmath.py). Everywhere else (the CPU and CUDA, and float32 on Vulkan) the
backend's own functions are used, chosen when the kernel compiles, so the CPU path keeps the bits
that replay EvoGym exactly.
"""


import math
import struct
from decimal import Decimal, getcontext
from fractions import Fraction

import taichi as ti

SPIRV_ARCHES = ("vulkan", "metal", "opengl", "gles")


def _own_math() -> bool:
    """At compile time: does this kernel need the functions below (float64 on a SPIR-V backend)?"""
    cfg = ti.lang.impl.current_cfg()
    return cfg.arch.name in SPIRV_ARCHES and cfg.default_fp == ti.f64


def _bernoulli(n: int):
    b = [Fraction(0)] * (n + 1)
    b[0] = Fraction(1)
    for m in range(1, n + 1):
        b[m] = -sum(math.comb(m + 1, k) * b[k] for k in range(m)) / (m + 1)
    return b


def _tanh_series(terms: int):
    """tanh x = sum_n c_n x^(2n+1): c_n = 2^(2n+2) (2^(2n+2) - 1) B_(2n+2) / (2n+2)!."""
    b = _bernoulli(2 * terms + 2)
    return tuple(float(Fraction(4 ** (n + 1) * (4 ** (n + 1) - 1)) * b[2 * n + 2] / math.factorial(2 * n + 2))
                 for n in range(terms))


def _split_ln2():
    """ln 2 as hi + lo, hi with its low 32 mantissa bits zero: k * hi is exact for |k| < 2^20."""
    getcontext().prec = 50
    ln2 = Decimal(2).ln()
    bits = struct.unpack("<Q", struct.pack("<d", float(ln2)))[0] & ~0xFFFFFFFF
    hi = struct.unpack("<d", struct.pack("<Q", bits))[0]
    return hi, float(ln2 - Decimal(hi))


TANH_SMALL = 0.5  # below: the odd series (ratio (2x / pi)^2 <= 0.1 per term), above: through exp
TANH_ONE = 20.0  # tanh is 1 to float64 beyond 19.06
TANH_COEFFS = _tanh_series(18)
EXP_COEFFS = tuple(1.0 / math.factorial(k) for k in range(18))  # |r| <= ln2 / 2: error < 1e-22
LN2_HI, LN2_LO = _split_ln2()
ATAN_COEFFS = tuple((-1.0) ** n / (2 * n + 1) for n in range(13))  # |u| <= tan(pi / 16): < 1e-19
HALF_PI = math.pi / 2
QUARTER_PI = math.pi / 4


@ti.func
def _horner(coeffs: ti.template(), x):
    acc = x * 0.0 + coeffs[ti.static(len(coeffs) - 1)]
    for k in ti.static(range(len(coeffs) - 2, -1, -1)):
        acc = acc * x + coeffs[k]
    return acc


@ti.func
def _exp_nonnegative(v):
    """e^v for 0 <= v <= 2 * TANH_ONE: v = k ln2 + r, e^r by its series, 2^k by exact squarings."""
    k = ti.floor(v / (LN2_HI + LN2_LO) + 0.5)
    r = (v - k * LN2_HI) - k * LN2_LO
    scale = 1.0
    base = 2.0
    n = ti.cast(k, ti.i32)
    while n > 0:
        if n % 2 == 1:
            scale *= base
        base *= base
        n //= 2
    return _horner(ti.static(EXP_COEFFS), r) * scale


@ti.func
def _tanh64(x):
    a = ti.abs(x)
    y = 1.0
    if a < TANH_SMALL:
        y = a * _horner(ti.static(TANH_COEFFS), a * a)
    elif a < TANH_ONE:
        y = 1.0 - 2.0 / (_exp_nonnegative(2.0 * a) + 1.0)
    if x < 0:
        y = -y
    return y


@ti.func
def _atan_unit(u):
    """atan u for 0 <= u <= 1: u > tan(pi/8) moves to pi/4 + atan((u-1)/(u+1)), then one halving."""
    shift = 0.0
    if u > 0.41421356237309503:
        shift = QUARTER_PI
        u = (u - 1.0) / (u + 1.0)
    h = u / (1.0 + ti.sqrt(1.0 + u * u))  # atan u = 2 atan h, |h| <= tan(pi/16)
    return shift + 2.0 * (h * _horner(ti.static(ATAN_COEFFS), h * h))


@ti.func
def _acos64(x):
    """acos x = 2 atan(sqrt((1 - x) / (1 + x))), exact at both ends; |x| <= 1."""
    t = ti.sqrt((1.0 - x) / (1.0 + x))
    out = 0.0
    if t <= 1.0:
        out = 2.0 * _atan_unit(t)
    else:  # atan t = pi/2 - atan(1/t)
        out = 2.0 * (HALF_PI - _atan_unit(1.0 / t))
    return out


@ti.func
def tanh(x):
    return _tanh64(x) if ti.static(_own_math()) else ti.tanh(x)


@ti.func
def acos(x):
    return _acos64(x) if ti.static(_own_math()) else ti.acos(x)
