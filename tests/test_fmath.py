"""The float64 tanh and acos written for SPIR-V (fmath.py) against the C library's, on the CPU
(always) and on a Vulkan device where one exists."""

import numpy as np
import pytest

from voxtai.sim.backend import use_backend
from voxtai.sim import fmath


def _inputs() -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.normal(0, 1, 4000), rng.uniform(-30, 30, 4000), rng.normal(0, 1e-6, 500),
                        [0.0, -0.0, 0.5, -0.5, np.nextafter(0.5, 0), 20.0, -20.0, 1e300, -1e300, 5e-324]])
    c = np.concatenate([rng.uniform(-1, 1, 4000), 1 - rng.uniform(0, 1e-3, 500), -1 + rng.uniform(0, 1e-3, 500),
                        [-1.0, 1.0, 0.0, 0.41421356237309503, -0.99999, 0.99999]])
    return x, c


def _ulps(ours: np.ndarray, ref: np.ndarray) -> float:
    step = np.spacing(np.abs(ref))
    return float(np.max(np.where(ours == ref, 0.0, np.abs(ours - ref) / np.where(step > 0, step, 5e-324))))


def _evaluate(arch: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    import taichi as ti

    use_backend(arch, "f64")

    @ti.kernel
    def both(x: ti.types.ndarray(), c: ti.types.ndarray(), t: ti.types.ndarray(), a: ti.types.ndarray()):
        for i in range(x.shape[0]):
            t[i] = fmath._tanh64(x[i])
        for i in range(c.shape[0]):
            a[i] = fmath._acos64(c[i])

    x, c = _inputs()
    t, a = np.zeros_like(x), np.zeros_like(c)
    both(x, c, t, a)
    return x, c, t, a


@pytest.mark.parametrize("arch", ["cpu", "vulkan"])
def test_float64_tanh_and_acos_agree_with_the_c_library_to_a_few_ulps(arch):
    if arch == "vulkan":
        from voxtai.sim.backend import has_vulkan_device

        if not has_vulkan_device():
            pytest.skip("no Vulkan device on this machine (Debian: mesa-vulkan-drivers libvulkan1)")
    x, c, t, a = _evaluate(arch)
    assert _ulps(t, np.tanh(x)) <= 2
    assert _ulps(a, np.arccos(c)) <= 4
    assert t[x == 1e300].tolist() == [1.0] and a[c == -1.0].tolist() == [np.pi] and a[c == 1.0].tolist() == [0.0]
    use_backend("cpu", "f64")
