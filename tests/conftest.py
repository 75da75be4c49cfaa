import os
from pathlib import Path

import pytest

# Quick-compiled kernels (voxtai.sim.backend.compile_mode): minutes less of compiling on a fresh
# machine, the same bits as a study's optimized ones (test_dev_scripts checks it). Child processes
# inherit it.
os.environ.setdefault("VOXTAI_COMPILE", "quick")

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="session")
def case_files():
    files = sorted(DATA.glob("walker_*.npz"))
    assert len(files) == 20, "the project's copy of the EvoGym reference traces is missing"
    return files


@pytest.fixture(scope="session")
def replayed(case_files):
    """Every reference case replayed once, in one float64 CPU batch."""
    from voxtai.sim.replay import load_case, replay

    cases = [load_case(f) for f in case_files]
    return cases, replay(cases, arch="cpu", precision="f64")


@pytest.fixture(scope="session")
def kernel_cache():
    """The kernels child processes use, compiled once and on disk before the first child starts
    (kernel_cache.py says why)."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, str(Path(__file__).parent / "kernel_cache.py")], capture_output=True,
                          text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-2000:]
