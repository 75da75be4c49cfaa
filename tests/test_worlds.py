"""The recorded task worlds against EvoGym: terrain and body points, and the start placements."""

from pathlib import Path

import numpy as np
import pytest
import torch

from voxtai.errors import VoxtaiError
from voxtai.sim.mesh import VOXEL_SIZE, build_mesh
from voxtai.sim.scene import combine, drawn_start
from voxtai.sim.worlds import TASK_NAMES, load_world, terrain_arrays

DATA = Path(__file__).parent / "data"
CASES = [p for p in sorted(DATA.glob("tasks/*.npz")) + sorted(DATA.glob("objects/*.npz"))
         if str(np.load(p)["task"]) in TASK_NAMES]


@pytest.mark.parametrize("task", TASK_NAMES)
def test_terrain_points_are_evogyms(task):
    """voxtai's terrain mesh of every object has EvoGym's points, bit for bit in voxel units."""
    world = load_world(task)
    for t in world.terrain + world.bodies:
        np.testing.assert_array_equal(t.mesh.pos.T / VOXEL_SIZE, t.evogym_points, err_msg=t.name)


def test_every_task_has_two_references():
    tasks = sorted(str(np.load(p)["task"]) for p in CASES)
    assert tasks == sorted(TASK_NAMES * 2)


@pytest.mark.parametrize("path", CASES, ids=[p.stem for p in CASES])
def test_start_placement_is_evogyms(path):
    with np.load(path) as d:
        world = load_world(str(d["task"]))
        mesh = build_mesh(d["body"], origin=world.robot_cell)
        np.testing.assert_array_equal(mesh.pos.T / VOXEL_SIZE, d["pos"][0])
        assert len(d["reward"]) <= world.max_episode_steps
        if world.bodies:  # the other bodies too, Catcher-v0's where its recorded draw put them
            scene = combine(mesh, world)
            offset = tuple(int(v) for v in d["draws"]) if world.drawn else (0, 0)
            start = drawn_start(world, scene, offset) if world.drawn else scene.mesh.pos
            for name, (lo, hi) in zip(scene.names[1:], scene.point_ranges[1:]):
                np.testing.assert_array_equal(start[lo:hi].T / VOXEL_SIZE, d[f"pos_{name}"][0], err_msg=name)


def test_terrain_arrays_index_surface_voxels():
    arrays = terrain_arrays(load_world("UpStepper-v0"), torch.device("cpu"), torch.float64)
    grid = arrays.grid.numpy()
    hit = grid[grid >= 0]
    assert sorted(hit) == list(range(len(arrays.corners)))
    # each indexed voxel's box lies in its cell
    rows, cols = np.nonzero(grid >= 0)
    box = arrays.box.numpy()[grid[rows, cols]]
    np.testing.assert_allclose(box[:, 0], cols * VOXEL_SIZE, atol=1e-12)
    np.testing.assert_allclose(box[:, 1], rows * VOXEL_SIZE, atol=1e-12)


def test_terrain_cell_counts_are_a_summed_area_table():
    # the kernel skips a robot voxel's terrain scan when these counts say its cells are empty
    for task in ("Climber-v2", "ObstacleTraverser-v1"):
        cells = terrain_arrays(load_world(task), torch.device("cpu"), torch.float64).cells.numpy()
        occupied = cells[0, :-1, :-1] >= 0
        rng = np.random.default_rng(0)
        for _ in range(200):
            r_lo, r_hi = sorted(rng.integers(0, occupied.shape[0], 2))
            c_lo, c_hi = sorted(rng.integers(0, occupied.shape[1], 2))
            s = cells[1]
            count = s[r_hi + 1, c_hi + 1] - s[r_lo, c_hi + 1] - s[r_hi + 1, c_lo] + s[r_lo, c_lo]
            assert count == occupied[r_lo:r_hi + 1, c_lo:c_hi + 1].sum()
        assert (cells[0, -1] == -1).all() and (cells[0, :, -1] == -1).all()


def test_unknown_task_lists_the_known_ones():
    with pytest.raises(VoxtaiError, match="known tasks: Walker-v0, UpStepper-v0"):
        load_world("Walker-v9")


def test_no_world_has_a_rigid_voxel_on_a_fixed_point():
    """The kernel computes the pinned voxels' boxes once per call (kernels.pinned_boxes): their
    corners are fixed points, which only a rigid voxel's ±3 % projection could move (it has no
    fixed check in EvoGym), and no world puts a rigid voxel on a fixed point."""
    from voxtai.sim.body import FIXED, RIGID, named_body
    from voxtai.sim.mesh import build_mesh
    from voxtai.sim.scene import combine
    from voxtai.sim.worlds import TASK_NAMES, load_world

    for task in TASK_NAMES:
        world = load_world(task)
        mesh = combine(build_mesh(named_body("biped"), "biped", world.robot_cell), world).mesh
        fixed = set(mesh.voxel_points[mesh.voxel_material == FIXED].reshape(-1).tolist())
        rigid = set(mesh.voxel_points[mesh.voxel_material == RIGID].reshape(-1).tolist())
        assert not fixed & rigid, task
