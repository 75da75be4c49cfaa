"""Worlds with several bodies against EvoGym 2.0.0's recordings (tests/data/objects/REFERENCE.md):
every body's points and the observations before half the chaos onset (the first 100 steps at most
here; the whole episodes, with the long-horizon criterion, under the slow marker), plus the draws
and the start checks of those worlds."""

from pathlib import Path

import numpy as np
import pytest
import torch

from voxtai.errors import VoxtaiError
from voxtai.sim.replay import load_case, parity, replay, short_horizon
from voxtai.sim.simulator import BatchSim
from voxtai.sim.tasks import TaskRun
from voxtai.sim.worlds import TASK_NAMES

QUICK_STEPS = 100
CASE_FILES = sorted((Path(__file__).parent / "data" / "objects").glob("*.npz"))


def cases(steps: int | None = None):
    out = [load_case(p) for p in CASE_FILES if str(np.load(p)["task"]) in TASK_NAMES]
    if steps is not None:
        for c in out:
            c.actions = c.actions[: min(steps, short_horizon(c.reference))]
    return out


@pytest.fixture(scope="module")
def short_replays(world_kernels):
    group = cases(QUICK_STEPS)
    return group, replay(group)


def test_every_body_and_observation_within_1e6_before_chaos(short_replays):
    group, trajectories = short_replays
    assert len({c.task for c in group}) == 14
    for case, ours in zip(group, trajectories):
        p = parity(case, ours)
        assert p.horizon >= 40, case.name
        assert p.short_error <= 1e-6 and p.obs_error <= 1e-6, (case.name, p.short_error, p.obs_error)
        simulated = set(ours.bodies)
        recorded = {str(n) for n in case.reference["objects"]}
        assert simulated <= recorded, case.name
        for name in simulated:  # a body that moves, moves as EvoGym's does
            ref = case.reference[f"pos_{name}"][: p.horizon + 1]
            assert np.abs(ours.bodies[name][: p.horizon + 1] - ref).max() <= 1e-6, (case.name, name)
        np.testing.assert_allclose(ours.reward[: p.horizon], case.reference["reward"][: p.horizon], atol=1e-9,
                                   err_msg=case.name)


def test_the_package_is_pushed(short_replays):
    """Pusher-v0's sine case moves its package right (not a body left standing: a contact test)."""
    group, trajectories = short_replays
    i = [c.name for c in group].index("pusher_v0_random20261218a_sine")
    package = trajectories[i].bodies["package"]
    assert package[-1, 0].mean() - package[0, 0].mean() > 0.1


@pytest.mark.slow
def test_whole_episodes_meet_the_long_horizon_criterion():
    group = cases()
    verdicts = {c.name: parity(c, t) for c, t in zip(group, replay(group))}
    assert all(p.short_ok for p in verdicts.values())
    assert np.mean([p.long_ok for p in verdicts.values()]) >= 0.75, {n: p.long_ok for n, p in verdicts.items()}


def _catcher(seed=None, draws=None, n=2):
    sim = BatchSim([np.array([[3, 3, 3], [3, 0, 3]])] * n, task="Catcher-v0")
    return sim, TaskRun(sim, "Catcher-v0", seed=seed, draws=draws)


def test_catcher_draws_follow_the_seed_and_place_the_package():
    sim, run = _catcher(seed=3, n=8)
    first = run.draws.copy()
    assert first.shape == (8, 2) and ((first[:, 0] >= -6) & (first[:, 0] <= 4)).all()
    assert ((first[:, 1] >= 0) & (first[:, 1] <= 5)).all() and len({tuple(r) for r in first}) > 1
    run.reset(seed=3)
    assert np.array_equal(run.draws, first)
    run.reset(seed=4)
    assert not np.array_equal(run.draws, first)
    package = sim.gather_points(sim.pos, sim.body_points("package")).numpy()
    x0 = (21 + run.draws[:, 0]) * 0.1  # the package's lower-left corner, EvoGym's cell (21 + dx, 41 + dy)
    assert np.allclose(package[:, :, 0].min(axis=1), x0)
    assert np.allclose(package[:, :, 1].min(axis=1), (41 + run.draws[:, 1]) * 0.1)


def test_catcher_takes_given_draws_and_refuses_impossible_ones():
    _, run = _catcher(draws=[[-1, 3]])
    assert run.draws.tolist() == [[-1, 3], [-1, 3]]
    with pytest.raises(VoxtaiError, match=r"Catcher-v0 draws its package's offsets \(x in -6..4, y in 0..5\), got \[9.0, 0.0\]"):
        run.reset(draws=[[9, 0]])


def test_bidirectional_goals_are_drawn_until_100_voxels_of_walking():
    sim = BatchSim([np.array([[3, 3, 3], [3, 0, 3]])] * 4, task="BidirectionalWalker-v0")
    run = TaskRun(sim, "BidirectionalWalker-v0", seed=0)
    for row in run.draws:
        goals = row[~np.isnan(row)]
        walked = np.abs(np.diff(np.concatenate([[35], goals])))
        assert walked.sum() >= 100 > walked[:-1].sum() and ((goals >= 20) & (goals < 50)).all()
    obs = run.observe()
    size = int(run.obs_size[0])
    first = run.draws[0, 0] * 0.1
    assert obs[0, size - 3].item() == 0.0 and obs[0, size - 2].item() == pytest.approx(first)  # goal 0, its x


def test_a_body_overlapping_another_body_at_its_start_is_one_line():
    tall = np.full((7, 5), 3)  # reaches world row 7, where Carrier-v0's package lies
    with pytest.raises(VoxtaiError, match=r"tall: does not fit Carrier-v0's start area \(body placed at cell \(1, 1\) "
                                          r"overlaps package at \(3, 6\)"):
        BatchSim([tall], names=["tall"], task="Carrier-v0")


def test_world_inputs_of_a_package_task():
    sim = BatchSim([np.array([[3, 3, 3], [3, 0, 3]])], task="Pusher-v0")
    run = TaskRun(sim, "Pusher-v0")
    world = run.world_inputs()
    assert world.shape == (1, 4)  # the package's COM relative to the robot's (2), its velocity (2)
    package = sim.gather_points(sim.pos, sim.body_points("package"))[0].mean(dim=0)
    robot = sim.pos[0, : sim.meshes[0].n_points].mean(dim=0)
    assert torch.allclose(world[0, :2], package - robot)


@pytest.mark.usefixtures("world_kernels")  # the worlds' kernels: conftest.py
def test_a_large_world_keeps_each_entry_to_itself():
    """Climber-v1's pipe (300 points) in global scratch rows (kernels.advance's `spilled`, as
    Vulkan runs it): a robot steps the same bits alone as beside other robots, and the pipe,
    pinned by fixed voxels, keeps its fixed corners where they were built. The kernel skips the
    pipe's 415 inert springs (mesh.inert_edges) and integrates 140 of its 330 points
    (mesh.integrated_points): with every spring and every point simulated the bits are the same,
    and so they are in thread-local arrays, as the CPU runs the world."""
    biped, worm = np.array([[3, 3, 3], [3, 0, 3]]), np.array([[4, 4, 4, 4]])
    together = BatchSim([worm, biped, worm], task="Climber-v1", spill=True)
    alone = BatchSim([biped], task="Climber-v1", spill=True)
    every_spring = BatchSim([biped], task="Climber-v1", spill=True)
    local = BatchSim([biped], task="Climber-v1")
    t = every_spring.topology
    assert t.counts[0, 1] - t.counts[0, 6] == 415 and t.counts[0, 0] - t.counts[0, 7] == 190
    t.counts[:, 6], t.counts[:, 7] = t.counts[:, 1], t.counts[:, 0]
    t.points[:] = torch.arange(t.points.shape[1], dtype=t.points.dtype)
    assert together.spilled and alone.spilled and not local.spilled
    rng = np.random.default_rng(1)
    for _ in range(4):
        a = rng.uniform(0.6, 1.6, 5)  # the biped's 5 actuators; the worm's 4
        together.step([a[:4], a, a[:4]])
        alone.step([a])
        every_spring.step([a])
        local.step([a])
    assert torch.equal(alone.state, every_spring.state) and torch.equal(alone.state, local.state)
    pipe = together.gather_points(together.pos, together.body_points("pipe"))[1]
    assert torch.equal(pipe, alone.gather_points(alone.pos, alone.body_points("pipe"))[0])
    assert torch.equal(together.pos[1, :12], alone.pos[0, :12])
    scene = together.scenes[1]
    lo = scene.point_ranges[scene.names.index("pipe")][0]
    fixed = np.unique(scene.mesh.voxel_points[scene.mesh.voxel_material == 5])
    assert torch.equal(together.pos[1, fixed], together.topology.rest_pos[1, fixed])
    assert lo == 12 and not torch.equal(together.pos[1, :12], together.topology.rest_pos[1, :12])


def test_a_substep_cut_into_vulkans_parts_gives_the_bits_of_the_whole():
    """On Vulkan a world's substep runs as kernels.SCENE_PARTS launches (lavapipe's loop cap),
    the scratch rows carrying the contacts, the RK4 stages and the overlap count from one to the
    next. The same launches on the CPU's Taichi ndarrays give the bits of whole substeps."""
    from voxtai.sim import kernels
    from voxtai.sim.resident import ResidentArrays

    bodies = [np.array([[3, 3, 3], [3, 0, 3]]), np.array([[4, 4, 4, 4]])]
    whole, cut = (BatchSim(bodies, task="BridgeWalker-v0", spill=True) for _ in range(2))
    assert whole.spilled and kernels.SCENE_PARTS > 1
    parts = ResidentArrays(kernels, kernels.SCENE_PARTS, (*cut._local_sizes, False, True, True), cut.topology,
                           cut.terrain, cut._scratch, cut.state, cut.status, cut.metrics)
    rng = np.random.default_rng(3)
    for _ in range(3):
        a = torch.as_tensor(rng.uniform(0.6, 1.6, (2, whole.max_actuators)))
        whole.step(a)
        parts.step(cut.check_actions(a), 1)
    assert torch.equal(whole.state, cut.state) and torch.equal(whole.metrics, cut.metrics)
    assert torch.equal(whole.status, cut.status) and int(whole.steps[0]) == 3
