"""Meshes -> one padded structure-of-arrays batch (robot index first), with counts as masks.

Padding entries are never read: every kernel loop runs to the robot's own count.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
import torch

from voxtai.sim.mesh import Mesh


@dataclass
class Topology:
    """Per-robot mesh structure on the device; constant through an episode."""

    n_points: torch.Tensor  # (B,) i32
    n_edges: torch.Tensor
    n_voxels: torch.Tensor
    n_actuators: torch.Tensor
    edge_ends: torch.Tensor  # (B, NE, 2) i32
    edge_k: torch.Tensor  # (B, NE) real
    edge_l0: torch.Tensor
    edge_act: torch.Tensor  # (B, NE, 2) i32, -1 padded
    vox_points: torch.Tensor  # (B, NV, 4) i32: TL, TR, BR, BL
    vox_edges: torch.Tensor  # (B, NV, 4) i32: top, right, bottom, left
    vox_flags: torch.Tensor  # (B, NV, 4) i32: bit 0 surface side, bit 1 stored against the outward cycle
    vox_info: torch.Tensor  # (B, NV, 3) i32: row, col, material
    rest_pos: torch.Tensor  # (B, NP, 2) real, Walker-v0 start positions


def side_flags(mesh: Mesh) -> np.ndarray:
    flags = mesh.voxel_surface_side.astype(np.int32)
    outward_start = mesh.voxel_points  # side s runs from corner s to corner s+1 (TL, TR, BR, BL)
    starts = mesh.edge_ends[mesh.voxel_edges, 0]
    flags |= (starts != outward_start).astype(np.int32) << 1
    return flags


def pack(meshes: list[Mesh], device: torch.device, dtype: torch.dtype) -> Topology:
    b = len(meshes)
    n_p = max(m.n_points for m in meshes)
    n_e = max(m.n_edges for m in meshes)
    n_v = max(m.n_voxels for m in meshes)
    i32 = np.int32
    arrays = {
        "n_points": np.array([m.n_points for m in meshes], i32),
        "n_edges": np.array([m.n_edges for m in meshes], i32),
        "n_voxels": np.array([m.n_voxels for m in meshes], i32),
        "n_actuators": np.array([m.n_actuators for m in meshes], i32),
        "edge_ends": np.zeros((b, n_e, 2), i32),
        "edge_k": np.zeros((b, n_e)),
        "edge_l0": np.ones((b, n_e)),
        "edge_act": np.full((b, n_e, 2), -1, i32),
        "vox_points": np.zeros((b, n_v, 4), i32),
        "vox_edges": np.zeros((b, n_v, 4), i32),
        "vox_flags": np.zeros((b, n_v, 4), i32),
        "vox_info": np.zeros((b, n_v, 3), i32),
        "rest_pos": np.zeros((b, n_p, 2)),
    }
    for r, m in enumerate(meshes):
        arrays["edge_ends"][r, : m.n_edges] = m.edge_ends
        arrays["edge_k"][r, : m.n_edges] = m.edge_k
        arrays["edge_l0"][r, : m.n_edges] = m.edge_l0
        arrays["edge_act"][r, : m.n_edges] = m.edge_actuators
        arrays["vox_points"][r, : m.n_voxels] = m.voxel_points
        arrays["vox_edges"][r, : m.n_voxels] = m.voxel_edges
        arrays["vox_flags"][r, : m.n_voxels] = side_flags(m)
        arrays["vox_info"][r, : m.n_voxels, :2] = m.voxel_cell
        arrays["vox_info"][r, : m.n_voxels, 2] = m.voxel_material
        arrays["rest_pos"][r, : m.n_points] = m.pos
    tensors = {}
    for f in fields(Topology):
        a = arrays[f.name]
        t = torch.from_numpy(a)
        t = t.to(device=device, dtype=dtype if a.dtype == np.float64 else torch.int32)
        tensors[f.name] = t.contiguous()
    return Topology(**tensors)
