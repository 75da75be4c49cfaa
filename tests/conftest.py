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


# kernel_cache.py's processes (fixture name -> process), started once the collected tests are known
# to need them
_warm_ups = {}
WARM_UPS = {"kernel_cache": [], "world_kernels": ["--worlds"]}


@pytest.hookimpl(trylast=True)  # after -m and -k have deselected
def pytest_collection_modifyitems(session, config, items):
    """Start compiling the kernels of child processes and of the worlds' replays as soon as a
    collected test needs them, beside the first tests: the suite runs in one process, so a 2-core
    machine's other core is free. The tests that wait for the worlds' kernels run last."""
    import subprocess
    import sys

    if config.option.collectonly:
        return
    for fixture, args in WARM_UPS.items():
        if fixture not in _warm_ups and any(fixture in i.fixturenames for i in items):
            _warm_ups[fixture] = subprocess.Popen(
                [sys.executable, str(Path(__file__).parent / "kernel_cache.py"), *args],
                stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    items.sort(key=lambda i: "world_kernels" in i.fixturenames)  # stable: the others keep their order


def _compiled(fixture: str) -> None:
    process = _warm_ups[fixture]
    _, err = process.communicate(timeout=900)
    assert process.returncode == 0, err[-2000:]


@pytest.fixture(scope="session")
def kernel_cache():
    """The kernels child processes use, compiled once and on disk before the first child starts
    (kernel_cache.py says why)."""
    _compiled("kernel_cache")


@pytest.fixture(scope="session")
def world_kernels():
    """The kernels of test_bodies.py's replays, compiled beside the other tests (kernel_cache.py),
    then loaded from the cache rather than compiled again here."""
    from voxtai.sim.backend import reload_offline_cache

    _compiled("world_kernels")
    reload_offline_cache()
