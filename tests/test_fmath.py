"""fmath's float64 functions (the kernels' on every backend) against the C library and exact values,
on a million arguments over the ranges the kernels use, on the CPU and on a Vulkan device where
one exists; and the backends' arithmetic itself: no multiply-add fused."""

import ctypes

import mpmath
import numpy as np
import pytest

from voxtai.sim import fmath
from voxtai.sim.backend import has_vulkan_device, use_backend

MILLION = 1_000_000
ARCHES = ["cpu", pytest.param("vulkan", marks=pytest.mark.skipif(
    not has_vulkan_device(), reason="no Vulkan device on this machine (Debian: mesa-vulkan-drivers libvulkan1)"))]


def _arguments() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """tanh's (friction's q / (mu N) over many magnitudes, both signs, and the edges), acos's
    (cosines of point angles, crowded at +-1) and sigmoid's (controller outputs, and extremes)."""
    rng = np.random.default_rng(0)
    n = MILLION
    x = np.concatenate([rng.uniform(0, 1, n // 2) * 2.0 ** rng.integers(-30, 6, n // 2) * rng.choice([-1, 1], n // 2),
                        rng.normal(0, 2, n // 2 - 12),
                        [0.0, -0.0, 1.0, -1.0, 22.0, -22.0, np.nextafter(22.0, 0), 1e300, -1e300, 5e-324,
                         2.0 ** -56, np.nextafter(1.0, 0)]])
    c = np.concatenate([rng.uniform(-1, 1, n // 2), 1 - rng.uniform(0, 1e-3, n // 4), -1 + rng.uniform(0, 1e-3, n // 4 - 8),
                        [-1.0, 1.0, 0.0, -0.0, 0.5, -0.5, np.nextafter(0.5, 1), np.nextafter(-0.5, -1)]])
    z = np.concatenate([rng.normal(0, 4, 20_000), [0.0, 40.0, -40.0, 745.0, -745.0, 1e6, -1e6]])
    return x, c, z


def _evaluate(arch: str):
    import taichi as ti

    use_backend(arch, "f64")

    @ti.kernel
    def functions(x: ti.types.ndarray(), c: ti.types.ndarray(), z: ti.types.ndarray(), t: ti.types.ndarray(),
                  a: ti.types.ndarray(), s: ti.types.ndarray()):
        for i in range(x.shape[0]):
            t[i] = fmath.tanh(x[i])
        for i in range(c.shape[0]):
            a[i] = fmath.acos(c[i])
        for i in range(z.shape[0]):
            s[i] = fmath.sigmoid(z[i])

    x, c, z = _arguments()
    t, a, s = np.zeros_like(x), np.zeros_like(c), np.zeros_like(z)
    functions(x, c, z, t, a, s)
    use_backend("cpu", "f64")
    return t, a, s


def _ulps(ours: np.ndarray, ref: np.ndarray) -> np.ndarray:
    step = np.spacing(np.abs(ref))
    return np.where(ours == ref, 0.0, np.abs(ours - ref) / np.where(step > 0, step, 5e-324))


def _libm(name: str, values: np.ndarray) -> np.ndarray:
    function = getattr(ctypes.CDLL("libm.so.6"), name)
    function.restype, function.argtypes = ctypes.c_double, [ctypes.c_double]
    return np.array([function(v) for v in values])


def _has_fma() -> bool:
    try:
        from numpy._core._multiarray_umath import __cpu_features__
    except ImportError:
        from numpy.core._multiarray_umath import __cpu_features__
    return bool(__cpu_features__.get("FMA3"))


@pytest.fixture(scope="module")
def on_cpu():
    return _evaluate("cpu")


def test_tanh_is_the_c_librarys_plain_build(on_cpu):
    """glibc's float64 tanh is fdlibm's; on a CPU with FMA glibc runs a build whose contracted
    multiply-adds round otherwise on a few arguments in ten thousand (up to 3 ulp), and fmath
    keeps the plain build's bits. Exactly equal where the plain build runs (no FMA; and under
    QEMU's Nehalem in test_same_bits.py)."""
    x = _arguments()[0]
    ours, theirs = on_cpu[0], _libm("tanh", x)
    differing = np.count_nonzero(ours != theirs)
    assert differing == 0 if not _has_fma() else differing <= 1e-3 * x.size
    assert _ulps(ours, theirs).max() <= 3
    assert ours[x == 1e300].tolist() == [1.0] and ours[x == -1e300].tolist() == [-1.0]
    assert np.signbit(ours[np.signbit(x) & (x == 0)]).all()  # tanh(-0) = -0


def test_acos_within_an_ulp_of_exact_and_nearly_always_the_c_librarys(on_cpu):
    c = _arguments()[1]
    ours = on_cpu[1]
    mpmath.mp.prec = 120
    sample = np.concatenate([c[::100], c[-8:]])
    exact = np.array([float(mpmath.acos(mpmath.mpf(v))) for v in sample])
    assert _ulps(np.concatenate([ours[::100], ours[-8:]]), exact).max() <= 1
    theirs = _libm("acos", c)
    assert np.count_nonzero(ours != theirs) <= 0.01 * c.size and _ulps(ours, theirs).max() <= 2
    assert ours[c == -1.0].tolist() == [np.pi] and ours[c == 1.0].tolist() == [0.0]


def test_sigmoid_within_an_ulp_of_one(on_cpu):
    z = _arguments()[2]
    mpmath.mp.prec = 120
    exact = np.array([float(1 / (1 + mpmath.exp(-mpmath.mpf(v)))) for v in z])
    assert np.abs(on_cpu[2] - exact).max() <= 2.0 ** -52
    assert on_cpu[2][z == 0.0].tolist() == [0.5] and on_cpu[2][z == 1e6].tolist() == [1.0]


@pytest.mark.parametrize("arch", ARCHES)
def test_no_multiply_add_is_fused(arch):
    """a * b + c as two roundings, where a fused multiply-add would round once: every kernel's
    bits rest on it."""
    import taichi as ti

    use_backend(arch, "f64")

    @ti.kernel
    def multiply_add(a: ti.types.ndarray(), b: ti.types.ndarray(), c: ti.types.ndarray(), out: ti.types.ndarray()):
        for i in range(a.shape[0]):
            out[i] = a[i] * b[i] + c[i]

    rng = np.random.default_rng(1)
    a, b, c = rng.normal(size=(3, 100_000))
    out = np.zeros_like(a)
    multiply_add(a, b, c, out)
    use_backend("cpu", "f64")
    assert np.array_equal(out, a * b + c)


@pytest.mark.skipif(not has_vulkan_device(), reason="no Vulkan device on this machine")
def test_vulkan_within_an_ulp_or_two_of_the_cpu(on_cpu):
    """Not the same bits: SPIR-V compilers (spirv-opt in Taichi, NIR in Mesa) rewrite float
    expressions that are not marked NoContraction, which Taichi 1.7 never marks, e.g. the error
    term (a - (a - b)) - b of an exact sum to 0 (README, guarantees)."""
    for ours, cpu, bound in zip(_evaluate("vulkan"), on_cpu, (2, 2, 2)):
        assert _ulps(ours, cpu).max() <= bound
