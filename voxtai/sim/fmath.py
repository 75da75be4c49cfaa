"""Transcendental functions with the same bits on every machine the kernels run on.

The C library's float64 tanh and acos are not one function on x86-64: glibc picks a build
compiled with fused multiply-adds on CPUs that have them (Haswell, Zen and later) and a plain one
elsewhere, and the two round differently (on 1e6 arguments, under QEMU's Nehalem against an AMD
EPYC, 2026-12-22: tanh on 161, up to 3 ulp, almost all with |x| in [1/32, 1/4]; acos on 276).
SPIR-V has no float64 transcendental functions at all. So in float64 every backend (CPU, CUDA,
Vulkan) uses the functions below, written in +, -, *, /, sqrt and floor, which IEEE 754 rounds
the same on every machine. Nothing is contracted into a fused multiply-add: Taichi compiles
without contraction on the CPU and on lavapipe (tests/test_fmath.py checks both).

  expm1, tanh  fdlibm's algorithms (Sun Microsystems, 1993) with glibc's order of operations, so
               they are glibc's plain build bit for bit and differ from its FMA build only where
               that one rounds differently: a replay keeps EvoGym's bits nearly everywhere.
  acos         asin's Taylor series on |x| <= 1/2 and through sqrt((1 - |x|) / 2) beyond,
               within an ulp of the exact value and nearly always its correct rounding.
  sigmoid      the controllers' squashing function (control/forward.py), through expm1.

In float32, tanh and acos are the backend's own (glibc's float32 ones do not depend on the CPU
type; Vulkan's GLSL ones are another function) and sigmoid is an exp written here.
"""

import math
import struct
from fractions import Fraction

import taichi as ti


def _own_float64() -> bool:
    """At compile time: is the kernel's real type float64 (where the functions below are used)?"""
    return ti.lang.impl.current_cfg().default_fp == ti.f64


def _from_high_word(high: int) -> float:
    """The double whose high 32 bits are `high` and low 32 bits 0: fdlibm states its thresholds
    as high words, `hx < H` being |x| < _from_high_word(H)."""
    return struct.unpack("<d", struct.pack("<Q", high << 32))[0]


# expm1 (fdlibm): reduction x = k ln2 + r, |r| <= ln2 / 2, and a rational form of e^r - 1 whose
# five coefficients are fdlibm's.
LN2_HI = 6.93147180369123816490e-01  # ln 2's first 32 bits: k * LN2_HI is exact
LN2_LO = 1.90821492927058770002e-10
INV_LN2 = 1.44269504088896338700e+00
EXPM1_Q = (-3.33333333333331316428e-02, 1.58730158725481460165e-03, -7.93650757867487942473e-05,
           4.00821782732936239552e-06, -2.01099218183624371326e-07)
EXPM1_MINUS_ONE = _from_high_word(0x4043687A)  # 56 ln2: below -this, e^x - 1 rounds to -1
EXPM1_TINY = _from_high_word(0x3C900000)  # 2^-54: e^x - 1 rounds to x
EXPM1_REDUCE = _from_high_word(0x3FD62E43)  # just above ln2 / 2: reduce from here
EXPM1_ONE_LN2 = _from_high_word(0x3FF0A2B2)  # 1.5 ln2: below it, k = +-1
# tanh (fdlibm): +-1 from 22, x below 2^-55, through expm1 between.
TANH_ONE = 22.0
TANH_TINY = _from_high_word(0x3C800000)


def _asin_series(terms: int) -> tuple[float, ...]:
    """asin s = s + s * sum_n a_n z^n (z = s^2, n >= 1): a_n = (2n)! / (4^n (n!)^2 (2n + 1))."""
    return tuple(float(Fraction(math.comb(2 * n, n), 4 ** n * (2 * n + 1))) for n in range(1, terms + 1))


ASIN_COEFFS = _asin_series(25)  # z <= 1/4: the first term left out is below 2^-58
PIO2_HI = math.pi / 2  # pi/2 rounded; PIO2_LO = pi/2 - PIO2_HI
PIO2_LO = 6.123233995736766036e-17
VELTKAMP = 134217729.0  # 2^27 + 1: splits a double into two halves whose products are exact


@ti.func
def _pow2(k):
    """2^k exactly for |k| <= 126 (a float32's exponent field, then widened)."""
    return ti.cast(ti.bit_cast((k + 127) << 23, ti.f32), float)


@ti.func
def _horner(coeffs: ti.template(), x):
    acc = x * 0.0 + coeffs[ti.static(len(coeffs) - 1)]
    for k in ti.static(range(len(coeffs) - 2, -1, -1)):
        acc = acc * x + coeffs[k]
    return acc


@ti.func
def _expm1_reduced(r, c, k):
    """fdlibm's e^x - 1 from the reduced argument r (x = k ln2 + r + c, c the reduction's error)."""
    q = ti.static(EXPM1_Q)
    hfx = 0.5 * r
    hxs = r * hfx
    r1 = ((1.0 + hxs * q[0]) + (hxs * hxs) * (q[1] + hxs * q[2])) + ((hxs * hxs) * (hxs * hxs)) * (q[3] + hxs * q[4])
    t = 3.0 - r1 * hfx
    e = hxs * ((r1 - t) / (6.0 - r * t))
    out = 0.0
    if k == 0:
        out = r - (r * e - hxs)
    else:
        e = r * (e - c) - c
        e -= hxs
        if k == -1:
            out = 0.5 * (r - e) - 0.5
        elif k == 1:
            if r < -0.25:
                out = -2.0 * (e - (r + 0.5))
            else:
                out = 1.0 + 2.0 * (r - e)
        elif k <= -2 or k > 56:
            out = (1.0 - (e - r)) * _pow2(k) - 1.0
        elif k < 20:
            out = ((1.0 - _pow2(-k)) - (e - r)) * _pow2(k)
        else:
            out = ((r - (e + _pow2(-k))) + 1.0) * _pow2(k)
    return out


@ti.func
def expm1(x):
    """e^x - 1 for finite x below 87 (float64 kernels)."""
    a = ti.abs(x)
    out = x
    if x <= -EXPM1_MINUS_ONE:
        out = -1.0
    elif a >= EXPM1_TINY:
        k = 0
        r = x
        c = 0.0
        if a >= EXPM1_REDUCE:
            hi = x
            lo = 0.0
            if a < EXPM1_ONE_LN2:
                k = 1
                hi = x - LN2_HI
                lo = LN2_LO
                if x < 0:
                    k = -1
                    hi = x + LN2_HI
                    lo = -LN2_LO
            else:
                k = ti.cast(INV_LN2 * x + ti.select(x < 0, -0.5, 0.5), ti.i32)  # truncated, as C's (int)
                t = ti.cast(k, float)
                hi = x - t * LN2_HI
                lo = t * LN2_LO
            r = hi - lo
            c = (hi - r) - lo
        out = _expm1_reduced(r, c, k)
    return out


@ti.func
def _tanh64(x):
    a = ti.abs(x)
    out = x  # below 2^-55 (and zero, keeping its sign)
    if a >= TANH_TINY:
        z = 1.0
        if a < 1.0:
            t = expm1(-2.0 * a)
            z = -t / (t + 2.0)
        elif a < TANH_ONE:
            t = expm1(2.0 * a)
            z = 1.0 - 2.0 / (t + 2.0)
        out = ti.select(x < 0, -z, z)
    return out


@ti.func
def _asin_part(z):
    """(asin s - s) / s for z = s^2 <= 1/4."""
    return z * _horner(ti.static(ASIN_COEFFS), z)


@ti.func
def _acos64(x):
    """acos x for |x| <= 1: pi/2 - asin x within 1/2, 2 asin s beyond (s = sqrt((1 - |x|) / 2),
    pi minus that below -1/2). The large part of each sum is formed exactly (pi/2 in two parts,
    s split in halves whose square is exact, sqrt's rounding error added back), so only the last
    addition rounds a value of the result's size."""
    out = 0.0
    if ti.abs(x) <= 0.5:
        head = PIO2_HI - x
        error = (PIO2_HI - head) - x  # exact: |x| < PIO2_HI
        out = head + (error + (PIO2_LO - x * _asin_part(x * x)))
    elif ti.abs(x) >= 1.0:
        out = ti.select(x > 0, 0.0, 2.0 * PIO2_HI)
    else:
        z = (1.0 - ti.abs(x)) * 0.5
        s = ti.sqrt(z)
        t = s * VELTKAMP
        high = t - (t - s)  # s's first 26 bits: high * high is exact
        tail = (z - high * high) / (s + high) + _asin_part(z) * s  # asin s - high
        if x > 0:
            out = 2.0 * (high + tail)
        else:  # pi - 2 asin s; 2 PIO2_HI - 2 high is exact
            out = (2.0 * PIO2_HI - 2.0 * high) + 2.0 * (PIO2_LO - tail)
    return out


# float32 exp for the sigmoid: k ln2 + r, |r| <= ln2 / 2, Taylor to r^8 (truncation below 2^-30).
LN2_HI_F32 = math.floor(math.log(2) * 4096) / 4096  # 12 bits: k * LN2_HI_F32 is exact in float32 for |k| < 4096
LN2_LO_F32 = math.log(2) - LN2_HI_F32
EXP_COEFFS_F32 = tuple(1.0 / math.factorial(k) for k in range(9))
SIGMOID_EDGE_F32 = 88.0  # beyond, e^-|z| is below float32's smallest normal


@ti.func
def _exp32_negative(v):
    """e^v for -SIGMOID_EDGE_F32 <= v <= 0 in float32 arithmetic."""
    k = ti.floor(v * INV_LN2 + 0.5)
    r = (v - k * LN2_HI_F32) - k * LN2_LO_F32
    return _horner(ti.static(EXP_COEFFS_F32), r) * _pow2(ti.cast(k, ti.i32))


@ti.func
def tanh(x):
    return _tanh64(x) if ti.static(_own_float64()) else ti.tanh(x)


@ti.func
def acos(x):
    return _acos64(x) if ti.static(_own_float64()) else ti.acos(x)


@ti.func
def sigmoid(z):
    """1 / (1 + e^-z), within 2^-52 (float64) of the exact value."""
    out = 0.0
    if ti.static(_own_float64()):
        if z >= 0:
            out = 1.0 / (2.0 + expm1(-z))
        else:
            m = expm1(z)
            out = (1.0 + m) / (2.0 + m)
    else:
        e = _exp32_negative(ti.max(-ti.abs(z), -SIGMOID_EDGE_F32))
        out = ti.select(z >= 0, 1.0 / (1.0 + e), e / (1.0 + e))
    return out
