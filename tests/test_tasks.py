"""The 18 fixed-terrain tasks against EvoGym 2.0.0's recordings (tests/data/tasks/REFERENCE.md):
points and observations before half the chaos onset, final COM, episode length and ending."""

from pathlib import Path

import numpy as np
import pytest

from voxtai.errors import VoxtaiError
from voxtai.sim.replay import load_case, parity, replay
from voxtai.sim.tasks import TASKS

CASE_FILES = sorted((Path(__file__).parent / "data" / "tasks").glob("*.npz"))


@pytest.fixture(scope="module")
def task_replays():
    cases = [load_case(p) for p in CASE_FILES]
    return cases, replay(cases)


def test_every_fixed_terrain_task_is_replayed(task_replays):
    from voxtai.sim.worlds import load_world

    cases, _ = task_replays
    fixed_terrain = [t for t in TASKS if not load_world(t).bodies and t != "BidirectionalWalker-v0"]
    assert len(fixed_terrain) == 18 and sorted({c.task for c in cases}) == sorted(fixed_terrain)


def test_short_horizon_points_and_observations_within_1e6(task_replays):
    for case, ours in zip(*task_replays):
        p = parity(case, ours)
        assert p.short_error <= 1e-6 and p.obs_error <= 1e-6, (case.name, p.short_error, p.obs_error)
        assert ours.obs.shape[1] == case.reference["obs"].shape[1], case.name


def test_long_horizon_com_length_and_ending_on_every_case(task_replays):
    misses = [c.name for c, t in zip(*task_replays) if not parity(c, t).long_ok]
    assert not misses  # the criterion asks for 75 %; all 36 match today


def test_task_rewards_follow_evogym_before_chaos(task_replays):
    for case, ours in zip(*task_replays):
        h = parity(case, ours).horizon
        np.testing.assert_allclose(ours.reward[:h], case.reference["reward"][:h], atol=1e-9, err_msg=case.name)


def test_falls_and_goals_end_episodes_like_evogym(task_replays):
    ended = {c.name: (t.steps, bool(t.done[-1])) for c, t in zip(*task_replays)}
    assert ended["gapjumper_v0_random31b_random"] == (114, True)  # fell between platforms
    assert ended["upstepper_v0_biped_sine"] == (272, True)  # turned over
    assert ended["climber_v0_biped_sine"] == (400, False)  # the time limit truncates


def test_unknown_task_in_a_case_file(tmp_path):
    d = dict(np.load(CASE_FILES[0]))
    d["task"] = np.array("Swimmer-v0")
    np.savez(tmp_path / "bad.npz", **d)
    with pytest.raises(VoxtaiError, match="unknown task 'Swimmer-v0'; known tasks: Walker-v0"):
        load_case(tmp_path / "bad.npz")
