"""The broad phase of a world with other bodies lists exactly the surface voxels whose boxes meet,
in index order: the chunk scan (kernels.chunk_candidates), and the pair lists kept across substeps
(kernels.build_pair_lists) after the boxes have moved, each listed pair with its code (kernels.pair_code:
one body or two, shared corners, neighbours). The contact loop tests each candidate's box again, so a broad phase that lists too many keeps every force's bits and only costs time:
same_bits.py cannot see it, this test does; one that lists too few shows in both."""

import numpy as np
import pytest

from voxtai.sim import kernels
from voxtai.sim.backend import use_backend

VOXELS = 96  # box rows before the chunk rows, as a world's voxel count
TRIALS = 24


def _broad_phase(boxes: np.ndarray) -> list[list[int]]:
    """chunk_candidates() for every surface voxel X, on thread-local arrays as advance() has them."""
    import taichi as ti

    use_backend("cpu", "f64")

    @ti.kernel
    def candidates(boxes: ti.types.ndarray(), listed: ti.types.ndarray(), counts: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for _ in range(1):
            n_surf = boxes.shape[0]
            box = ti.Matrix.zero(float, VOXELS + VOXELS // kernels.CHUNK + 1, 4)
            cand = ti.Vector.zero(ti.i32, VOXELS)
            for r in range(n_surf):
                for k in ti.static(range(4)):
                    box[r, k] = boxes[r, k]
            kernels.chunk_boxes(box, VOXELS, 0, (n_surf + kernels.CHUNK - 1) // kernels.CHUNK, n_surf)
            for ix in range(n_surf):
                x_lo = ti.Vector([box[ix, 0], box[ix, 1]])
                x_hi = ti.Vector([box[ix, 2], box[ix, 3]])
                n = kernels.chunk_candidates(box, cand, 0, ix, n_surf, VOXELS, x_lo, x_hi)
                counts[ix] = n
                for j in range(n):
                    listed[ix, j] = cand[j]

    listed = np.full((len(boxes), VOXELS), -1, np.int32)
    counts = np.zeros(len(boxes), np.int32)
    candidates(boxes, listed, counts)
    return [listed[ix, :counts[ix]].tolist() for ix in range(len(boxes))]


def _meeting(boxes: np.ndarray) -> list[list[int]]:
    lo, hi = boxes[:, :2], boxes[:, 2:]
    meets = (lo[None, :, :] <= hi[:, None, :]).all(-1) & (lo[:, None, :] <= hi[None, :, :]).all(-1)
    return [[iy for iy in range(ix + 1, len(boxes)) if meets[ix, iy]] for ix in range(len(boxes))]


def _worlds():
    """Boxes as the kernel meets them: voxels of bodies on a grid, stored row by row (so a chunk
    is a strip and its neighbours touch), jittered as deformed voxels are, beside scattered loose
    ones; counts on and off multiples of CHUNK."""
    rng = np.random.default_rng(0)
    for trial in range(TRIALS):
        n = int(rng.integers(1, VOXELS + 1)) if trial > 2 else (kernels.CHUNK, 2 * kernels.CHUNK + 1, VOXELS)[trial]
        if trial % 2:
            cells = np.array([(i % 12, i // 12) for i in range(n)], float) * 0.1
            lo = cells + rng.uniform(-0.01, 0.01, (n, 2))
            hi = cells + 0.1 + rng.uniform(-0.01, 0.01, (n, 2))
        else:
            lo = rng.uniform(0, 1.2, (n, 2))
            hi = lo + rng.uniform(0.02, 0.2, (n, 2))
        yield np.concatenate([lo, hi], axis=1)


@pytest.mark.parametrize("boxes", list(_worlds()), ids=lambda b: f"{len(b)} voxels")
def test_candidates_are_the_meeting_boxes_in_index_order(boxes):
    assert _broad_phase(boxes) == _meeting(boxes)


def _topology(n: int) -> dict[str, np.ndarray]:
    """Voxel i as surface voxel i: corners drawn from few points (so that pairs share some), grid
    cells close together (neighbours and not), three bodies (0: the robot)."""
    rng = np.random.default_rng(n)
    return {"VP": rng.integers(0, 40, (n, 4)).astype(np.int32), "VRC": rng.integers(0, 5, (n, 2)).astype(np.int32),
            "VB": rng.integers(0, 3, n).astype(np.int32), "surface": np.arange(n, dtype=np.int32)}


def _pair_code(t: dict[str, np.ndarray], x: int, y: int) -> int:
    """kernels.pair_code() from its definition: 1, and for one body 2 | shared corners and
    FAR_PAIR (the robot's only) << 2."""
    if t["VB"][x] != t["VB"][y]:
        return 1
    bits = 0
    for j in range(4):
        for m in range(4):
            if t["VP"][x, j] == t["VP"][y, m]:
                bits |= (1 << j) | (1 << (4 + m))
    if t["VB"][x] == 0 and (np.abs(t["VRC"][x] - t["VRC"][y]) > 1).any():
        bits |= kernels.FAR_PAIR
    return 1 | 2 | (bits << 2)


def _listed(before: np.ndarray, after: np.ndarray, n_move: int) -> tuple[list[list[int]], int, bool, list]:
    """The pair lists built on `before`, then the movable boxes (the first n_move) moved to `after`
    and a substep's broad phase run again (scene_broad_phase, scene_candidates): each voxel's
    candidates whose boxes meet now, the lists' state, whether they were rebuilt, and the codes
    listed with the candidates beside their definition (_pair_code; none from a scan)."""
    import taichi as ti

    use_backend("cpu", "f64")
    t = _topology(len(before))

    @ti.kernel
    def listed(before: ti.types.ndarray(), after: ti.types.ndarray(), n_move: ti.i32,
               out: ti.types.ndarray(), codes: ti.types.ndarray(), counts: ti.types.ndarray(),
               info: ti.types.ndarray(), surface: ti.types.ndarray(), VP: ti.types.ndarray(),
               VRC: ti.types.ndarray(), VB: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for _ in range(1):
            n_surf = before.shape[0]
            box = ti.Matrix.zero(float, 2 * VOXELS + VOXELS // kernels.CHUNK + 1, 4)
            cand = ti.Vector.zero(ti.i32, (kernels.PAIR_SLOTS + 1) * VOXELS)
            starts = ti.Vector.zero(ti.i32, VOXELS + 2)
            for r in range(n_surf):
                for k in ti.static(range(4)):
                    box[r, k] = before[r, k]
            kernels.chunk_boxes(box, VOXELS, 0, (n_surf + kernels.CHUNK - 1) // kernels.CHUNK, n_surf)
            kernels.scene_broad_phase(box, cand, starts, n_move, n_surf, VOXELS, True, surface, VP, VRC, VB)
            for r in range(n_move):
                for k in ti.static(range(4)):
                    box[r, k] = after[r, k]
            kernels.scene_broad_phase(box, cand, starts, n_move, n_surf, VOXELS, True, surface, VP, VRC, VB)
            info[0] = starts[0]
            info[1] = 1 if box[kernels.built_row(box, starts, 0), 0] == after[0, 0] else 0
            for ix in range(n_move):
                x_lo = ti.Vector([box[ix, 0], box[ix, 1]])
                x_hi = ti.Vector([box[ix, 2], box[ix, 3]])
                first, n = kernels.scene_candidates(box, cand, starts, ix, n_surf, VOXELS, x_lo, x_hi, True)
                m = 0
                for j in range(n):
                    iy = cand[first + j] & kernels.PAIR_INDEX_MASK
                    if kernels.box_meets(box, iy, x_lo, x_hi):
                        out[ix, m] = iy
                        codes[ix, m] = cand[first + j] >> kernels.PAIR_CODE_SHIFT
                        m += 1
                counts[ix] = m

    out = np.full((n_move, VOXELS), -1, np.int32)
    codes = np.zeros((n_move, VOXELS), np.int32)
    counts = np.zeros(n_move, np.int32)
    info = np.zeros(2, np.int32)
    listed(before, after, n_move, out, codes, counts, info, t["surface"], t["VP"], t["VRC"], t["VB"])
    pairs = [(ix, out[ix, j]) for ix in range(n_move) for j in range(counts[ix])]
    code_check = [(codes[ix, j], _pair_code(t, ix, out[ix, j]) if info[0] == 1 else 0)
                  for ix in range(n_move) for j in range(counts[ix])]
    assert len(code_check) == len(pairs)
    return [out[ix, :counts[ix]].tolist() for ix in range(n_move)], int(info[0]), bool(info[1]), code_check


@pytest.mark.parametrize("moved_by, rebuilt", [(0.24, False), (0.26, True), (3.0, True)])
def test_pair_lists_give_the_meeting_boxes_after_a_move(moved_by, rebuilt):
    """Boxes moved by up to a quarter of PAIR_MARGIN keep the lists, farther ones rebuild them;
    either way the listed pairs that meet are exactly the meeting pairs, pinned voxels (after the
    movable ones) included."""
    rng = np.random.default_rng(int(moved_by * 100))
    for before in list(_worlds())[3:9]:
        n_move = max(1, len(before) * 2 // 3)
        shift = np.zeros_like(before)
        shift[:n_move] = rng.uniform(-1, 1, (n_move, 4)) * moved_by * kernels.PAIR_MARGIN
        shift[0, 0] = moved_by * kernels.PAIR_MARGIN  # one side moved by the whole amount
        after = before + shift
        after[:, 2:] = np.maximum(after[:, 2:], after[:, :2])
        lists, state, was_rebuilt, codes = _listed(before, after[:n_move], n_move)
        assert state == 1 and was_rebuilt == rebuilt
        assert lists == _meeting(after)[:n_move]
        listed, defined = zip(*codes) if codes else ((), ())
        assert listed == defined


def test_lists_that_outgrow_their_room_leave_a_scan_per_substep():
    """Every box on top of every other: more candidates than PAIR_SLOTS per voxel, so the lists are
    not built (state 2) and each voxel's scan still lists every pair."""
    n = VOXELS // 2
    boxes = np.tile([0.0, 0.0, 0.1, 0.1], (n, 1)) + np.random.default_rng(3).uniform(0, 0.01, (n, 1))
    lists, state, _, codes = _listed(boxes, boxes[:n], n)
    assert state == 2 and all(listed == 0 for listed, _ in codes)
    assert lists == _meeting(boxes)
