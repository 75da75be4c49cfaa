"""Float64 replays of EvoGym 2.0.0's recorded episodes (criterion: tests/data/REFERENCE.md)."""

import numpy as np
import pytest

from voxtai.sim.replay import parity


def test_short_horizon_every_point_within_1e6_of_evogym(replayed):
    cases, trajectories = replayed
    for case, ours in zip(cases, trajectories):
        p = parity(case, ours)
        assert p.horizon >= 43, case.name  # the earliest onset (86 steps) halves to 43
        assert p.short_error <= 1e-6, f"{case.name}: {p.short_error:.3e} over {p.horizon} steps"


def test_long_horizon_final_com_and_length_on_most_cases(replayed):
    cases, trajectories = replayed
    verdicts = {c.name: parity(c, t).long_ok for c, t in zip(cases, trajectories)}
    share = np.mean(list(verdicts.values()))
    assert share >= 0.75, verdicts
    # The cases that never diverge in EvoGym must match to the end.
    for name in ("walker_biped_random", "walker_biped_sine", "walker_block_random", "walker_block_sine"):
        assert verdicts[name], name


def test_non_chaotic_cases_match_whole_episode_closely(replayed):
    cases, trajectories = replayed
    for case, ours in zip(cases, trajectories):
        if case.name.startswith(("walker_biped", "walker_block")):
            assert np.abs(ours.pos - case.reference["pos"]).max() < 1e-9, case.name
            assert np.abs(ours.reward - case.reference["reward"]).max() < 1e-12, case.name


def test_instability_ending_is_reproduced(replayed):
    cases, trajectories = replayed
    i = [c.name for c in cases].index("walker_triped_sine")
    ours, ref = trajectories[i], cases[i].reference
    assert ours.steps == len(ref["reward"]) == 264
    assert ours.done[-1] and not ours.done[:-1].any()
    assert ours.reward[-1] == -3.0  # EvoGym's penalty; the snapshot did not advance
    assert np.array_equal(ours.pos[-1], ours.pos[-2])


def test_rewards_are_com_differences(replayed):
    cases, trajectories = replayed
    ours = trajectories[0]
    com = ours.pos[:, 0].mean(axis=1) * 0.1  # back to sim units
    assert np.allclose(ours.reward, np.diff(com), atol=1e-14, rtol=0)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["walker_biped_sine", "walker_worm_sine"])
def test_float32_runs_and_drifts_only_slowly(case_files, name):
    from voxtai.sim.replay import load_case, replay

    case = load_case(next(f for f in case_files if f.stem == name))
    ours = replay([case], precision="f32")[0]
    ref = case.reference["pos"]
    assert ours.steps == 500 and np.isfinite(ours.pos).all()
    # float32 is not faithful: measured 0.15 (biped) and 0.38 (worm) grid units after 50 steps.
    # This guards against it getting worse (e.g. a double-rounded constant), not for parity.
    assert np.abs(ours.pos[:51] - ref[:51]).max() < 0.5
