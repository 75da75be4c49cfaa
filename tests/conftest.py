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


_warm_up = None  # the kernel_cache.py process, started once the collected tests are known to need it


def pytest_collection_modifyitems(session, config, items):
    """Start compiling the child processes' kernels as soon as a collected test needs them, beside
    the first tests: the suite runs in one process, so a 2-core machine's other core is free."""
    global _warm_up
    if _warm_up is None and not config.option.collectonly and any("kernel_cache" in i.fixturenames for i in items):
        import subprocess
        import sys

        _warm_up = subprocess.Popen([sys.executable, str(Path(__file__).parent / "kernel_cache.py")],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


@pytest.fixture(scope="session")
def kernel_cache():
    """The kernels child processes use, compiled once and on disk before the first child starts
    (kernel_cache.py says why)."""
    _, err = _warm_up.communicate(timeout=900)
    assert _warm_up.returncode == 0, err[-2000:]
