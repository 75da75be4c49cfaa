"""The GPU code path, run on Vulkan: short float64 replays of EvoGym recordings (criterion of
tests/data/REFERENCE.md: every point within 1e-6 grid units), on Walker-v0 and on a world with a
second body. Mesa's lavapipe runs it on the CPU (slowly: seconds per step), so the replays are
short; skipped, with the reason, where no Vulkan device exists."""

from pathlib import Path

import numpy as np
import pytest

from voxtai.sim.backend import has_vulkan_device
from voxtai.sim.replay import load_case, replay

DATA = Path(__file__).parent / "data"
STEPS = 8
CASES = [DATA / "walker_worm_sine.npz", DATA / "objects" / "pusher_v0_random20261218a_sine.npz"]

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not has_vulkan_device(), reason="no Vulkan device on this machine "
                       "(Debian: apt-get install mesa-vulkan-drivers libvulkan1)"),
]


def test_float64_on_vulkan_follows_evogym_point_by_point():
    cases = [load_case(p) for p in CASES]
    for c in cases:
        c.actions = c.actions[:STEPS]
    for case, ours in zip(cases, replay(cases, arch="vulkan", precision="f64")):
        ref = case.reference
        assert ours.steps == STEPS, case.name
        assert np.abs(ours.pos - ref["pos"][: STEPS + 1]).max() <= 1e-6, case.name
        for name, points in ours.bodies.items():
            assert np.abs(points - ref[f"pos_{name}"][: STEPS + 1]).max() <= 1e-6, (case.name, name)
