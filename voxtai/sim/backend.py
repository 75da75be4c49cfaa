"""Taichi start-up: one architecture and one precision per process, offline kernel cache on.

Architectures: cpu, cuda (torch and Taichi share the GPU's memory) and vulkan (any GPU with a
Vulkan driver, NVIDIA, AMD or Intel, or Mesa's lavapipe on the CPU; torch cannot see its memory,
so the simulator keeps its state in Taichi's device arrays, simulator.py). On the CPU and CUDA
the simulator state lives in torch tensors that Taichi kernels read and write in place, so a
re-initialisation (to switch precision) loses no data; only compiled kernels are rebuilt, and
those come from the on-disk cache after the first run.
"""

from __future__ import annotations

import contextlib
import io
import os
from dataclasses import dataclass
from pathlib import Path

import torch

from voxtai.errors import VoxtaiError

PRECISIONS = {"f64": torch.float64, "f32": torch.float32}
ARCHES = ("cpu", "cuda", "vulkan")
TAICHI_ARCHES = {"cpu": lambda: _taichi().cpu, "cuda": lambda: _taichi().cuda, "vulkan": lambda: _taichi().vulkan}


def _taichi():
    import taichi

    return taichi


@dataclass(frozen=True)
class Backend:
    arch: str
    precision: str

    @property
    def dtype(self) -> torch.dtype:
        return PRECISIONS[self.precision]

    @property
    def device(self) -> torch.device:
        """Where the simulator's torch tensors live (a Vulkan GPU's memory is Taichi's alone)."""
        return torch.device("cuda" if self.arch == "cuda" else "cpu")

    @property
    def resident(self) -> bool:
        """State kept in Taichi's own device arrays between launches (torch cannot address them)."""
        return self.arch == "vulkan"

    @property
    def gpu(self) -> bool:
        """One thread per robot (no CPU thread-pool spreading, no serial small launches)."""
        return self.arch != "cpu"


_current: Backend | None = None


def cache_dir() -> Path:
    """Taichi's offline cache; quick-compiled kernels apart (compile_mode), so that a run of the
    default mode never loads one."""
    root = os.environ.get("VOXTAI_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "voxtai")
    return Path(root) / ("taichi" if compile_mode() == "optimized" else "taichi-quick")


COMPILE_MODES = ("optimized", "quick")


def compile_mode() -> str:
    """$VOXTAI_COMPILE: `optimized` (default) runs Taichi's own IR passes before LLVM's; `quick`
    skips them, with the same bits (scripts/same_bits.py). On the CPU, with vectors kept whole,
    Walker-v0's step kernel compiles in about 5 s optimized and 2 quick, and the two ran within
    the VM's noise of each other (batch 1024, 2026-12-25; before, 93 and 4 s, quick 12 % slower).
    Quick suits short jobs and the test suite; a study should keep the default."""
    mode = os.environ.get("VOXTAI_COMPILE", "optimized")
    if mode not in COMPILE_MODES:
        raise VoxtaiError(f"VOXTAI_COMPILE={mode!r} is not a compile mode; choose one of {', '.join(COMPILE_MODES)}")
    return mode


def use_backend(arch: str = "cpu", precision: str = "f64") -> Backend:
    """Initialise Taichi for `arch` and `precision` (re-initialising only when they change)."""
    global _current
    if arch not in ARCHES:
        raise VoxtaiError(f"unknown arch {arch!r}; choose one of {', '.join(ARCHES)}")
    if precision not in PRECISIONS:
        raise VoxtaiError(f"unknown precision {precision!r}; choose one of {', '.join(PRECISIONS)}")
    wanted = Backend(arch, precision)
    if _current == wanted:
        return wanted
    if arch == "cuda" and not torch.cuda.is_available():
        raise VoxtaiError("arch 'cuda' asked for, but torch sees no CUDA GPU on this machine")
    if arch == "vulkan" and not has_vulkan_device():
        raise VoxtaiError("arch 'vulkan' asked for, but there is no Vulkan device on this machine (a GPU "
                          "driver, or on Debian the software one: apt-get install mesa-vulkan-drivers libvulkan1)")
    import taichi as ti

    threads = os.environ.get("VOXTAI_CPU_THREADS")  # set by launchers that share a node between jobs
    extra = {"cpu_max_num_threads": int(threads)} if threads else {}
    with contextlib.redirect_stdout(io.StringIO()):  # Taichi announces its arch on stdout
        ti.init(
            **extra,
            arch=TAICHI_ARCHES[arch](),
            default_fp=ti.f64 if precision == "f64" else ti.f32,
            default_ip=ti.i32,
            offline_cache=True,
            offline_cache_file_path=str(cache_dir()),
            log_level=ti.WARN,
            fast_math=False,  # fidelity: no reassociation, no approximate division or sqrt
            advanced_optimization=compile_mode() == "optimized",
            # On the CPU, vectors stay LLVM vectors, so that kernels.spring_groups' square roots and
            # divisions are packed: LLVM's own vectoriser sizes its vectors for the CPU it
            # recognises, and LLVM 15 recognises no CPU newer than itself (SSE2 then).
            real_matrix_scalarize=arch != "cpu",
        )
    if ti.lang.impl.current_cfg().arch != TAICHI_ARCHES[arch]():  # Taichi falls back to the CPU silently
        raise VoxtaiError(f"Taichi could not start on {arch} on this machine")
    _current = wanted
    return wanted


def current_backend() -> Backend | None:
    return _current


def reload_offline_cache() -> None:
    """Initialise Taichi again for the current backend: Taichi reads its offline cache's index once
    per initialisation, so a kernel that another process has compiled into the cache since would be
    compiled again here, not loaded (the test suite compiles kernels in background processes,
    tests/kernel_cache.py). This process's own kernels go to the cache as its old program ends."""
    global _current
    backend, _current = _current, None
    if backend is not None:
        use_backend(backend.arch, backend.precision)


def has_vulkan_device() -> bool:
    """A Vulkan loader with at least one physical device (asked of the loader directly: Taichi
    falls back to the CPU with only a warning when it finds none)."""
    import ctypes

    try:
        vk = ctypes.CDLL("libvulkan.so.1")
    except OSError:
        return False

    class InstanceCreateInfo(ctypes.Structure):
        _fields_ = [("sType", ctypes.c_int), ("pNext", ctypes.c_void_p), ("flags", ctypes.c_uint),
                    ("pApplicationInfo", ctypes.c_void_p), ("enabledLayerCount", ctypes.c_uint),
                    ("ppEnabledLayerNames", ctypes.c_void_p), ("enabledExtensionCount", ctypes.c_uint),
                    ("ppEnabledExtensionNames", ctypes.c_void_p)]

    instance, count = ctypes.c_void_p(), ctypes.c_uint(0)
    info = InstanceCreateInfo(1, None, 0, None, 0, None, 0, None)  # 1: VK_STRUCTURE_TYPE_INSTANCE_CREATE_INFO
    if vk.vkCreateInstance(ctypes.byref(info), None, ctypes.byref(instance)) != 0:
        return False
    try:
        vk.vkEnumeratePhysicalDevices(instance, ctypes.byref(count), None)
    finally:
        vk.vkDestroyInstance(instance, None)
    return count.value > 0
