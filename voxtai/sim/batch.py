"""Scenes -> one padded structure-of-arrays batch (entry index first), with counts as masks.

Padding entries are never read: every kernel loop runs to the entry's own count.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import torch

from voxtai.sim.mesh import inert_edges, integrated_points, side_flags

if TYPE_CHECKING:
    from voxtai.sim.scene import Scene

VOX_POINTS, VOX_EDGES, VOX_FLAGS, VOX_INFO = 0, 4, 8, 12  # column groups of Topology.voxels
VOX_BODY = 15  # column of Topology.voxels: the body the voxel belongs to (0 = the robot)
VOX_COLUMNS = 16


@dataclass
class Topology:
    """Per-entry mesh structure on the device (the robot and the world's other bodies, scene.py),
    constant through an episode: one table per kind of element, which the kernel takes whole
    (Taichi's Python side spends about 10 us per array argument on every call, a large share of a
    step at small batches). The named fields below are views into the tables; the robot's points
    and voxels come first in them."""

    # (B, 8) i32: points, edges, voxels, actuators; the robot's points, voxels; live edges, integrated points
    counts: torch.Tensor
    # (B, NE, 4) i32: ends a, b; driving actuators (-1 = none). The live edges first, in the mesh's
    # order, then the inert ones (mesh.inert_edges), which the kernel never reads.
    edges: torch.Tensor
    edge_params: torch.Tensor  # (B, NE, 2) real: stiffness, build length
    voxels: torch.Tensor  # (B, NV, 16) i32: corners, sides, side flags, row, col, material, body
    # (B, NP) i32: the integrated points (mesh.integrated_points) in ascending order, then the others
    # (fixed points deeper in a world, which keep their positions: the kernel's point loops skip them)
    points: torch.Tensor
    rest_pos: torch.Tensor  # (B, NP, 2) real, the start positions

    n_scene_points = property(lambda t: t.counts[:, 0])
    n_edges = property(lambda t: t.counts[:, 1])
    n_scene_voxels = property(lambda t: t.counts[:, 2])
    n_actuators = property(lambda t: t.counts[:, 3])
    n_points = property(lambda t: t.counts[:, 4])  # the robot's
    n_voxels = property(lambda t: t.counts[:, 5])
    n_live_edges = property(lambda t: t.counts[:, 6])
    n_integrated = property(lambda t: t.counts[:, 7])
    edge_ends = property(lambda t: t.edges[..., 0:2])
    edge_act = property(lambda t: t.edges[..., 2:4])
    edge_k = property(lambda t: t.edge_params[..., 0])
    edge_l0 = property(lambda t: t.edge_params[..., 1])
    vox_points = property(lambda t: t.voxels[..., VOX_POINTS:VOX_POINTS + 4])  # TL, TR, BR, BL
    vox_edges = property(lambda t: t.voxels[..., VOX_EDGES:VOX_EDGES + 4])  # top, right, bottom, left
    # bit 0 surface side, bit 1 stored against the outward cycle
    vox_flags = property(lambda t: t.voxels[..., VOX_FLAGS:VOX_FLAGS + 4])
    vox_info = property(lambda t: t.voxels[..., VOX_INFO:VOX_INFO + 3])  # row, col, material


def pack(scenes: list[Scene], device: torch.device, dtype: torch.dtype) -> Topology:
    meshes = [s.mesh for s in scenes]
    b = len(meshes)
    n_p = max(m.n_points for m in meshes)
    n_e = max(m.n_edges for m in meshes)
    n_v = max(m.n_voxels for m in meshes)
    inert = [inert_edges(m) for m in meshes]
    integrated = [integrated_points(m) for m in meshes]
    counts = np.array([[m.n_points, m.n_edges, m.n_voxels, m.n_actuators, s.robot_points, s.robot_voxels,
                        m.n_edges - np.count_nonzero(i), np.count_nonzero(p)]
                       for m, s, i, p in zip(meshes, scenes, inert, integrated)], np.int32)
    points = np.zeros((b, n_p), np.int32)
    edges = np.zeros((b, n_e, 4), np.int32)
    edges[..., 2:] = -1
    edge_params = np.zeros((b, n_e, 2))
    edge_params[..., 1] = 1.0
    voxels = np.zeros((b, n_v, VOX_COLUMNS), np.int32)
    rest_pos = np.zeros((b, n_p, 2))
    for r, (m, s) in enumerate(zip(meshes, scenes)):
        ne, nv = m.n_edges, m.n_voxels
        order = np.argsort(inert[r], kind="stable")  # live edges first, each group in the mesh's order
        slot = np.empty(ne, np.int64)
        slot[order] = np.arange(ne)
        edges[r, :ne, 0:2] = m.edge_ends[order]
        edges[r, :ne, 2:4] = m.edge_actuators[order]
        edge_params[r, :ne, 0] = m.edge_k[order]
        edge_params[r, :ne, 1] = m.edge_l0[order]
        voxels[r, :nv, VOX_POINTS:VOX_POINTS + 4] = m.voxel_points
        voxels[r, :nv, VOX_EDGES:VOX_EDGES + 4] = slot[m.voxel_edges]
        voxels[r, :nv, VOX_FLAGS:VOX_FLAGS + 4] = side_flags(m)
        voxels[r, :nv, VOX_INFO:VOX_INFO + 2] = m.voxel_cell
        voxels[r, :nv, VOX_INFO + 2] = m.voxel_material
        voxels[r, :nv, VOX_BODY] = s.voxel_body
        rest_pos[r, : m.n_points] = m.pos
        points[r, : m.n_points] = np.argsort(~integrated[r], kind="stable")

    def on_device(a, real=False):
        return torch.from_numpy(a).to(device=device, dtype=dtype if real else torch.int32).contiguous()

    return Topology(on_device(counts), on_device(edges), on_device(edge_params, True), on_device(voxels),
                    on_device(points), on_device(rest_pos, True))
