"""Taichi start-up: one architecture and one precision per process, offline kernel cache on.

The simulator state lives in torch tensors that Taichi kernels read and write in place, so a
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
ARCHES = ("cpu", "cuda")


@dataclass(frozen=True)
class Backend:
    arch: str
    precision: str

    @property
    def dtype(self) -> torch.dtype:
        return PRECISIONS[self.precision]

    @property
    def device(self) -> torch.device:
        return torch.device("cuda" if self.arch == "cuda" else "cpu")


_current: Backend | None = None


def cache_dir() -> Path:
    root = os.environ.get("VOXTAI_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "voxtai")
    return Path(root) / "taichi"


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
    import taichi as ti

    threads = os.environ.get("VOXTAI_CPU_THREADS")  # set by launchers that share a node between tasks
    extra = {"cpu_max_num_threads": int(threads)} if threads else {}
    with contextlib.redirect_stdout(io.StringIO()):  # Taichi announces its arch on stdout
        ti.init(
            **extra,
            arch=ti.cuda if arch == "cuda" else ti.cpu,
            default_fp=ti.f64 if precision == "f64" else ti.f32,
            default_ip=ti.i32,
            offline_cache=True,
            offline_cache_file_path=str(cache_dir()),
            log_level=ti.WARN,
            fast_math=False,  # fidelity: no reassociation, no approximate division or sqrt
        )
    if arch == "cuda" and ti.lang.impl.current_cfg().arch != ti.cuda:
        raise VoxtaiError("Taichi could not start on CUDA on this machine")
    _current = wanted
    return wanted


def current_backend() -> Backend | None:
    return _current
