"""The GPU code path, run on Vulkan: float64 replays of EvoGym recordings over their first 100
steps, 45 for the large world (criterion of tests/data/REFERENCE.md: every point, and every
observation entry, within 1e-6 grid units before half the chaos onset), on Walker-v0 (the biped,
which once diverged under GPU-style execution, and the worm), a fixed-terrain task, a world with a second body and a large
world (BridgeWalker-v0's soft bridge, whose substeps run in parts under lavapipe's loop cap). Mesa's
lavapipe runs it on the CPU (about 0.1 s a step, most of the test's minute is compiling);
skipped, with the reason, where no Vulkan device exists."""

from pathlib import Path

import numpy as np
import pytest

from voxtai.sim.backend import has_vulkan_device
from voxtai.sim.replay import load_case, replay, short_horizon

DATA = Path(__file__).parent / "data"
STEPS = 100
# (case, steps replayed): the large world 45 steps, its substeps costing seven launches each
CASES = [(DATA / "walker_biped_sine.npz", STEPS), (DATA / "walker_worm_sine.npz", STEPS),
         (DATA / "tasks" / "upstepper_v0_biped_sine.npz", STEPS),
         (DATA / "objects" / "pusher_v0_random20261218a_sine.npz", STEPS),
         (DATA / "objects" / "bridgewalker_v0_random20261218a_sine.npz", 45)]

pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not has_vulkan_device(), reason="no Vulkan device on this machine "
                       "(Debian: apt-get install mesa-vulkan-drivers libvulkan1)"),
]


def test_float64_on_vulkan_follows_evogym_point_by_point():
    cases = [load_case(p) for p, _ in CASES]
    for c, (_, steps) in zip(cases, CASES):
        c.actions = c.actions[:steps]
    for case, (_, steps), ours in zip(cases, CASES, replay(cases, arch="vulkan", precision="f64")):
        ref = case.reference
        checked = min(steps, short_horizon(ref)) + 1
        assert ours.steps == steps, case.name
        assert checked > 40, case.name
        assert np.abs(ours.pos[:checked] - ref["pos"][:checked]).max() <= 1e-6, case.name
        for name, points in ours.bodies.items():
            assert np.abs(points[:checked] - ref[f"pos_{name}"][:checked]).max() <= 1e-6, (case.name, name)
        if "obs" in ref:
            assert np.abs(ours.obs[:checked] - ref["obs"][:checked]).max() <= 1e-6, case.name
