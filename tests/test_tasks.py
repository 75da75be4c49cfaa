"""The 18 fixed-terrain tasks against EvoGym 2.0.0's recordings (tests/data/tasks/REFERENCE.md):
points, observations and rewards before half the chaos onset (the first 120 steps at most here;
the whole episodes under the slow marker), final COM, episode length and ending (slow)."""

from pathlib import Path

import numpy as np
import pytest

from voxtai.errors import VoxtaiError
from voxtai.sim.replay import load_case, parity, replay, short_horizon
from voxtai.sim.tasks import TASKS

QUICK_STEPS = 120
CASE_FILES = sorted((Path(__file__).parent / "data" / "tasks").glob("*.npz"))


def replays(steps: int | None = None):
    cases = [load_case(p) for p in CASE_FILES]
    if steps is not None:
        for c in cases:
            c.actions = c.actions[: min(steps, short_horizon(c.reference))]
    return cases, replay(cases)


@pytest.fixture(scope="module")
def short_replays():
    return replays(QUICK_STEPS)


@pytest.fixture(scope="module")
def whole_replays():
    return replays()


def test_every_fixed_terrain_task_is_replayed():
    from voxtai.sim.worlds import load_world

    fixed_terrain = [t for t in TASKS if not load_world(t).bodies and t != "BidirectionalWalker-v0"]
    tasks = {str(np.load(p)["task"]) for p in CASE_FILES}
    assert len(fixed_terrain) == 18 and sorted(tasks) == sorted(fixed_terrain)


def check_before_chaos(cases, trajectories, least_steps: int) -> None:
    """Points and observations within 1e-6, rewards within 1e-9, before half the chaos onset."""
    for case, ours in zip(cases, trajectories):
        p = parity(case, ours)
        assert p.horizon >= least_steps, case.name
        assert p.short_error <= 1e-6 and p.obs_error <= 1e-6, (case.name, p.short_error, p.obs_error)
        assert ours.obs.shape[1] == case.reference["obs"].shape[1], case.name
        h = p.horizon
        np.testing.assert_allclose(ours.reward[:h], case.reference["reward"][:h], atol=1e-9, err_msg=case.name)


def test_points_observations_and_rewards_within_1e6_over_the_first_steps(short_replays):
    check_before_chaos(*short_replays, least_steps=50)


@pytest.mark.slow
def test_points_observations_and_rewards_within_1e6_over_the_whole_short_horizon(whole_replays):
    check_before_chaos(*whole_replays, least_steps=50)


@pytest.mark.slow
def test_long_horizon_com_length_and_ending_on_every_case(whole_replays):
    misses = [c.name for c, t in zip(*whole_replays) if not parity(c, t).long_ok]
    assert not misses  # the criterion asks for 75 %; all 36 match today


@pytest.mark.slow
def test_falls_and_goals_end_episodes_like_evogym(whole_replays):
    ended = {c.name: (t.steps, bool(t.done[-1])) for c, t in zip(*whole_replays)}
    assert ended["gapjumper_v0_random31b_random"] == (114, True)  # fell between platforms
    assert ended["upstepper_v0_biped_sine"] == (272, True)  # turned over
    assert ended["climber_v0_biped_sine"] == (400, False)  # the time limit truncates


def test_unknown_task_in_a_case_file(tmp_path):
    d = dict(np.load(CASE_FILES[0]))
    d["task"] = np.array("Swimmer-v0")
    np.savez(tmp_path / "bad.npz", **d)
    with pytest.raises(VoxtaiError, match="unknown task 'Swimmer-v0'; known tasks: Walker-v0"):
        load_case(tmp_path / "bad.npz")
