import numpy as np
import pytest

from voxtai.sim.body import named_body
from voxtai.sim.mesh import DIAG_K, K_ACT, K_RIGID, K_SOFT, build_mesh


@pytest.mark.parametrize(
    "body, points, edges, surface",
    [
        ([[3, 3, 3, 3, 3]], 12, 26, 5),
        ([[4, 3, 4], [3, 2, 3], [1, 4, 1]], 16, 42, 8),
        ([[3] * 5] * 5, 36, 110, 16),
    ],
)
def test_counts_match_evogym(body, points, edges, surface):
    m = build_mesh(np.array(body))
    assert (m.n_points, m.n_edges, int(m.voxel_is_surface.sum())) == (points, edges, surface)


def test_start_positions_equal_evogym_bit_for_bit(case_files):
    for f in case_files:
        with np.load(f) as d:
            m = build_mesh(d["body"])
            assert np.array_equal(m.pos.T / 0.1, d["pos"][0]), f.name


def test_point_order_and_bottom_height():
    m = build_mesh(named_body("worm"))
    # First voxel (row 3, col 0): TL, TR, BL, BR are points 0, 1, 2, 3; its right neighbour reuses TR, BR.
    assert m.voxel_points[0].tolist() == [0, 1, 3, 2]
    assert m.voxel_points[1, 0] == 1 and m.voxel_points[1, 3] == 3
    assert m.pos[:, 1].min() == 0.09999999999999998  # just below the ground top: starts in contact


def test_corners_shared_when_connected_around_them():
    m = build_mesh(np.array([[3, 0, 3], [3, 0, 3], [3, 3, 3]]))
    assert len(np.unique(m.pos, axis=0)) == m.n_points


def test_diagonal_only_corner_gets_two_coincident_points():
    # Cells (1,0) and (2,1) meet only at grid corner (2,1): EvoGym gives each its own point there.
    m = build_mesh(np.array([[3, 3, 3], [3, 0, 3], [0, 3, 3]]))
    assert m.n_points - len(np.unique(m.pos, axis=0)) == 1


def test_spring_constants_later_non_rigid_cell_wins_shared_side():
    m = build_mesh(np.array([[1, 2], [3, 3]]))
    top, right, bottom, left = range(4)
    shared = m.voxel_edges[0, right]  # rigid (0,0) | soft (0,1)
    assert m.edge_k[shared] == K_SOFT
    assert m.edge_k[m.voxel_edges[0, top]] == K_RIGID
    assert m.edge_k[m.voxel_edges[0, bottom]] == K_ACT  # shared with the actuator below
    diagonals = m.edge_k[-8:]
    assert diagonals.tolist() == [DIAG_K[1]] * 2 + [DIAG_K[2]] * 2 + [DIAG_K[3]] * 4


def test_surface_edges_point_outward():
    m = build_mesh(named_body("biped"))
    for v in range(m.n_voxels):
        centre = m.pos[m.voxel_points[v]].mean(axis=0)
        for s in range(4):
            if m.voxel_surface_side[v, s]:
                a, b = m.pos[m.edge_ends[m.voxel_edges[v, s]]]
                normal = np.array([-(b - a)[1], (b - a)[0]])
                assert normal @ ((a + b) / 2 - centre) > 0


def test_actuator_edges_h_drives_top_bottom_v_drives_sides():
    m = build_mesh(np.array([[3], [4]]))  # H above V: the shared side is driven by the H voxel only
    top, right, bottom, left = range(4)
    assert m.edge_actuators[m.voxel_edges[0, bottom]].tolist() == [0, -1]
    assert m.edge_actuators[m.voxel_edges[1, left]].tolist() == [1, -1]
    m = build_mesh(np.array([[3], [3]]))  # stacked H voxels share a side: mean of two actions
    assert m.edge_actuators[m.voxel_edges[0, bottom]].tolist() == [0, 1]
