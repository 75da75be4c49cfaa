"""The same bits on every x86-64 CPU type: tests/same_bits_child.py (fmath, mutation noise, the
forward pass, batched evaluations of both controllers, a terrain task and a world with another
body (Carrier-v0, the scene kernel) with world inputs, a short co-optimisation run's logs)
natively and under QEMU's user-mode emulation of four CPU models, whose CPUID the libraries see
(Nehalem: SSE4.2, no AVX, no FMA; SandyBridge: AVX, no FMA; Haswell: AVX2 and FMA, Intel;
EPYC-Rome: AVX2 and FMA, AMD), byte for byte. On the two models
without FMA the C library's plain float64 build runs, which fmath's tanh must equal exactly.

About 4 minutes on 2 cores (each emulated process compiles its kernels; QEMU runs 10-15x slower);
skipped, with the reason, where qemu-user is not installed (Debian: apt-get install qemu-user)."""

import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

CHILD = Path(__file__).parent / "same_bits_child.py"
# Each model with the OpenBLAS kernel set (numpy's BLAS) that the real CPU would get: an emulated
# process reads the host's /proc/cpuinfo, and on a host with AVX-512 OpenBLAS picked its Haswell
# kernels under -cpu Nehalem, whose AVX2 instructions QEMU then refused (SIGILL).
OPENBLAS_CORE = {"Nehalem": "NEHALEM", "SandyBridge": "SANDYBRIDGE", "Haswell": "HASWELL", "EPYC-Rome": "ZEN"}
MODELS = tuple(OPENBLAS_CORE)
WITHOUT_FMA = ("Nehalem", "SandyBridge")
QEMU = shutil.which("qemu-x86_64")

pytestmark = [pytest.mark.slow, pytest.mark.skipif(
    QEMU is None, reason="no qemu-x86_64 on this machine (Debian: apt-get install qemu-user)")]


def _values(tmp: Path, model: str | None) -> dict:
    """The child's arrays, run natively (model None) or under QEMU's `model`, with a kernel cache of
    its own (a kernel compiled for one CPU's instructions must not run on another)."""
    out = tmp / f"{model or 'native'}.npz"
    env = dict(os.environ, VOXTAI_CACHE=str(tmp / f"cache-{model or 'native'}"), VOXTAI_COMPILE="quick",
               OMP_NUM_THREADS="1", VOXTAI_CPU_THREADS="1")
    command = [sys.executable, str(CHILD), str(out)]
    if model:
        command = [QEMU, "-cpu", model] + command
        env["OPENBLAS_CORETYPE"] = OPENBLAS_CORE[model]
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=1500)
    assert done.returncode == 0, f"{model or 'native'}: {done.stderr[-3000:]}"
    with np.load(out) as data:
        return {k: data[k] for k in data.files}


def test_every_cpu_model_computes_the_same_bytes(tmp_path):
    with ThreadPoolExecutor(2) as pool:
        results = dict(zip(("native",) + MODELS, pool.map(lambda m: _values(tmp_path, m), (None,) + MODELS)))
    native = results["native"]
    assert native["fitness.csv"].size > 100 and np.isfinite(native["evaluate_modular"]).all()
    assert np.abs(native["Carrier-v0_points"]).max() > 0 and np.abs(native["Carrier-v0_rewards"]).max() > 0
    for model in MODELS:
        ours = results[model]
        differing = [k for k in native if k != "libm_tanh" and native[k].tobytes() != ours[k].tobytes()]
        assert not differing, f"{model} computes other bits than this machine in {differing}"
    for model in WITHOUT_FMA:  # the C library's plain build: fdlibm's tanh, as fmath writes it
        ours = results[model]
        assert np.array_equal(ours["fmath"][0], ours["libm_tanh"]), model
