"""Body -> mesh: point masses and springs built exactly as EvoGym builds them (physics spec §2).

The point order is EvoGym's, so positions compare index by index with `object_pos_at_time`.
This runs once per body, in plain Python; the hot path only sees the packed arrays of `batch.py`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from voxtai.sim.body import ACTUATORS, EMPTY, FIXED, H_ACT, RIGID, SOFT, V_ACT, validate_body

VOXEL_SIZE = 0.1
ORIGIN = (1, 1)  # Walker-v0 places the body array's lower-left corner at world grid (1, 1)
KEEPS_K = (RIGID, FIXED)  # cells whose sides keep the rigid constant in pass 2

K_RIGID = 3e8 / 3.5
K_SOFT = 3e8 / 6
K_ACT = 3e8 / 5
SIDE_K = {RIGID: K_RIGID, SOFT: K_SOFT, H_ACT: K_ACT, V_ACT: K_ACT}
DIAG_K = {RIGID: K_RIGID / 2, FIXED: K_RIGID / 2, SOFT: K_SOFT / 4, H_ACT: K_ACT / 2, V_ACT: K_ACT / 2}
SIDE_L0 = VOXEL_SIZE
DIAG_L0 = math.sqrt(VOXEL_SIZE * VOXEL_SIZE + VOXEL_SIZE * VOXEL_SIZE)

# Corner and side slots, in the order the per-voxel lists keep them.
TL, TR, BR, BL = 0, 1, 2, 3
TOP, RIGHT, BOTTOM, LEFT = 0, 1, 2, 3


@dataclass(frozen=True)
class Mesh:
    """One robot's point masses and springs. Voxels are the non-empty cells in reading order."""

    body: np.ndarray  # (H, W) int64
    pos: np.ndarray  # (n_points, 2) float64, sim units
    edge_ends: np.ndarray  # (n_edges, 2) int64, oriented (surface edges point their normal outward)
    edge_k: np.ndarray  # (n_edges,) float64
    edge_l0: np.ndarray  # (n_edges,) float64
    voxel_cell: np.ndarray  # (n_voxels, 2) int64: row, col in the body matrix
    voxel_material: np.ndarray  # (n_voxels,) int64
    voxel_points: np.ndarray  # (n_voxels, 4) int64: TL, TR, BR, BL
    voxel_edges: np.ndarray  # (n_voxels, 4) int64: top, right, bottom, left
    voxel_surface_side: np.ndarray  # (n_voxels, 4) bool: that side has no neighbour
    actuator_voxels: np.ndarray  # (n_actuators,) int64 voxel index, reading order
    edge_actuators: np.ndarray  # (n_edges, 2) int64: actuators driving the edge, -1 padded

    @property
    def n_points(self) -> int:
        return len(self.pos)

    @property
    def n_edges(self) -> int:
        return len(self.edge_ends)

    @property
    def n_voxels(self) -> int:
        return len(self.voxel_material)

    @property
    def n_actuators(self) -> int:
        return len(self.actuator_voxels)

    @property
    def voxel_is_surface(self) -> np.ndarray:
        return self.voxel_surface_side.any(axis=1)


def _neighbour_flags(body: np.ndarray) -> dict[tuple[int, int], set[str]]:
    """Side flags from full connectivity (every 4-adjacent non-empty pair), plus diagonal flags."""
    rows, cols = body.shape
    flags = {(r, c): set() for r in range(rows) for c in range(cols) if body[r, c] != EMPTY}
    for (r, c), f in flags.items():
        if (r, c + 1) in flags:
            f.add("RIGHT")
            flags[(r, c + 1)].add("LEFT")
        if (r + 1, c) in flags:
            f.add("BOT")
            flags[(r + 1, c)].add("TOP")
    for (r, c), f in flags.items():
        def has(cell, flag):
            return cell in flags and flag in flags[cell]

        if ("TOP" in f and has((r - 1, c), "LEFT")) or ("LEFT" in f and has((r, c - 1), "TOP")):
            f.add("TL")
        if ("TOP" in f and has((r - 1, c), "RIGHT")) or ("RIGHT" in f and has((r, c + 1), "TOP")):
            f.add("TR")
        if ("BOT" in f and has((r + 1, c), "LEFT")) or ("LEFT" in f and has((r, c - 1), "BOT")):
            f.add("BL")
        if ("BOT" in f and has((r + 1, c), "RIGHT")) or ("RIGHT" in f and has((r, c + 1), "BOT")):
            f.add("BR")
    return flags


# For each corner: (neighbour flag, neighbour offset, the neighbour's corner that coincides), in
# EvoGym's lookup order. Only already-visited neighbours (above, or left in the same row) own points.
_CORNER_SOURCES = {
    TL: (("TOP", (-1, 0), BL), ("LEFT", (0, -1), TR), ("TL", (-1, -1), BR)),
    TR: (("TOP", (-1, 0), BR), ("RIGHT", (0, 1), TL), ("TR", (-1, 1), BL)),
    BL: (("BOT", (1, 0), TL), ("LEFT", (0, -1), BR), ("BL", (1, -1), TR)),
    BR: (),
}
_CORNER_OFFSET = {TL: (0, 0), TR: (0, 1), BL: (1, 0), BR: (1, 1)}  # (row, col) of the corner


def build_mesh(body, name: str = "body", origin: tuple[int, int] = ORIGIN) -> Mesh:
    """Build the EvoGym mesh of a (validated) body whose array's lower-left corner is at world
    grid cell `origin` (Walker-v0's start cell by default)."""
    return object_mesh(validate_body(body, name), origin)


def object_mesh(body: np.ndarray, origin: tuple[int, int]) -> Mesh:
    """The mesh of any fully connected object, fixed terrain (material 5) included."""
    rows, cols = body.shape
    flags = _neighbour_flags(body)
    h = VOXEL_SIZE
    x0, y0 = origin
    top_y = y0 * h + rows * h

    pos: list[tuple[float, float]] = []
    corners: dict[tuple[int, int], list[int]] = {}  # cell -> points [TL, TR, BR, BL]
    sides: dict[tuple[int, int], list[int]] = {}  # cell -> edges [top, right, bottom, left]
    ends: list[list[int]] = []
    ks: list[float] = []
    l0s: list[float] = []

    def new_edge(a: int, b: int, k: float, l0: float) -> int:
        ends.append([a, b])
        ks.append(k)
        l0s.append(l0)
        return len(ends) - 1

    for r in range(rows):
        for c in range(cols):
            if body[r, c] == EMPTY:
                continue
            f = flags[(r, c)]
            own = [-1, -1, -1, -1]
            for corner in (TL, TR, BL, BR):  # EvoGym's visiting order
                for flag, (dr, dc), their in _CORNER_SOURCES[corner]:
                    other = (r + dr, c + dc)
                    if flag in f and other in corners:
                        own[corner] = corners[other][their]
                        break
                if own[corner] < 0:
                    cr, cc = _CORNER_OFFSET[corner]
                    pos.append((x0 * h + (c + cc) * h, top_y - (r + cr) * h))
                    own[corner] = len(pos) - 1
            corners[(r, c)] = own
            # Pass 1: sides in the order top, bottom, left, right, all rigid-constant to begin with.
            top = sides[(r - 1, c)][BOTTOM] if "TOP" in f else new_edge(own[TL], own[TR], K_RIGID, SIDE_L0)
            bottom = new_edge(own[BL], own[BR], K_RIGID, SIDE_L0)
            left = sides[(r, c - 1)][RIGHT] if "LEFT" in f else new_edge(own[TL], own[BL], K_RIGID, SIDE_L0)
            right = new_edge(own[TR], own[BR], K_RIGID, SIDE_L0)
            sides[(r, c)] = [top, right, bottom, left]

    cells = list(corners)  # reading order
    diagonals: dict[tuple[int, int], list[int]] = {}
    for cell in cells:  # Pass 2: material constants for sides (later cells win), then diagonals
        material = int(body[cell])
        if material not in KEEPS_K:
            for e in sides[cell]:
                ks[e] = SIDE_K[material]
        own = corners[cell]
        diagonals[cell] = [
            new_edge(own[TR], own[BL], DIAG_K[material], DIAG_L0),
            new_edge(own[TL], own[BR], DIAG_K[material], DIAG_L0),
        ]

    side_flag = {TOP: "TOP", RIGHT: "RIGHT", BOTTOM: "BOT", LEFT: "LEFT"}
    surface = np.array([[side_flag[s] not in flags[cell] for s in range(4)] for cell in cells], dtype=bool)
    for v, cell in enumerate(cells):  # orient surface edges so rot90(b - a) points outward
        own = corners[cell]
        if surface[v, BOTTOM]:
            ends[sides[cell][BOTTOM]] = [own[BR], own[BL]]
        if surface[v, LEFT]:
            ends[sides[cell][LEFT]] = [own[BL], own[TL]]

    materials = np.array([body[cell] for cell in cells], dtype=np.int64)
    actuator_voxels = np.flatnonzero(np.isin(materials, ACTUATORS))
    drivers: list[list[int]] = [[] for _ in ends]
    for act, v in enumerate(actuator_voxels):
        driven = (TOP, BOTTOM) if materials[v] == H_ACT else (LEFT, RIGHT)
        for s in driven:
            drivers[sides[cells[v]][s]].append(act)
    edge_actuators = np.full((len(ends), 2), -1, dtype=np.int64)
    for e, acts in enumerate(drivers):
        edge_actuators[e, : len(acts)] = acts

    return Mesh(
        body=body,
        pos=np.array(pos, dtype=np.float64),
        edge_ends=np.array(ends, dtype=np.int64),
        edge_k=np.array(ks, dtype=np.float64),
        edge_l0=np.array(l0s, dtype=np.float64),
        voxel_cell=np.array(cells, dtype=np.int64),
        voxel_material=materials,
        voxel_points=np.array([[corners[c][i] for i in (TL, TR, BR, BL)] for c in cells], dtype=np.int64),
        voxel_edges=np.array([sides[c] for c in cells], dtype=np.int64),
        voxel_surface_side=surface,
        actuator_voxels=actuator_voxels,
        edge_actuators=edge_actuators,
    )


def fixed_points(mesh: Mesh) -> np.ndarray:
    """(n_points,) bool: the corners of fixed voxels, which never move."""
    fixed = np.zeros(mesh.n_points, bool)
    fixed[mesh.voxel_points[mesh.voxel_material == FIXED].reshape(-1)] = True
    return fixed


def integrated_points(mesh: Mesh) -> np.ndarray:
    """(n_points,) bool: the points whose RK4 stages reach a moving point, which the kernel integrates.

    A fixed point is not frozen inside EvoGym's RK4 stages (spec §3.4): its stage positions follow
    its forces, and the springs from it to moving points see them. So the moving points and the
    fixed points with a spring to a moving point are integrated; a fixed point deeper in (every
    spring of it to a fixed point) keeps its position, and its stage positions reach only springs
    whose forces no moving point feels."""
    fixed = fixed_points(mesh)
    integrated = ~fixed
    integrated[mesh.edge_ends[~fixed[mesh.edge_ends].all(axis=1)].reshape(-1)] = True
    return integrated


def inert_edges(mesh: Mesh) -> np.ndarray:
    """(n_edges,) bool: the springs whose force no moving point ever feels, which the kernel skips:
    both ends are fixed points that are not integrated (integrated_points)."""
    return ~integrated_points(mesh)[mesh.edge_ends].any(axis=1)


def side_flags(mesh: Mesh) -> np.ndarray:
    """Per voxel side: bit 0 a surface side, bit 1 its edge stored against the outward cycle
    (side s runs from corner s to corner s+1: TL, TR, BR, BL), as the kernels read them."""
    flags = mesh.voxel_surface_side.astype(np.int32)
    outward_start = mesh.voxel_points  # side s runs from corner s to corner s+1 (TL, TR, BR, BL)
    starts = mesh.edge_ends[mesh.voxel_edges, 0]
    flags |= (starts != outward_start).astype(np.int32) << 1
    return flags
