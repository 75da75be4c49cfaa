from pathlib import Path

import pytest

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
