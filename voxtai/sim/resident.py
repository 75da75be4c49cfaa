"""Vulkan: the kernel's arrays kept on the device between launches (BatchSim.step on a resident
backend).

torch cannot address a Vulkan device's memory, and Taichi would copy every torch argument to the
device and back at every launch. So the kernel's arrays live in Taichi ndarrays: the topology,
terrain and scratch uploaded once, at the first step; a call uploads the actions and the state the
host may have changed (reset, halt), runs on the device, and brings back the point state, status
and metrics once at the end.
"""

from __future__ import annotations

from types import ModuleType

import taichi as ti
import torch


def device_array(x: torch.Tensor):
    """A Taichi ndarray on the device of tensor x's shape and type (its values not copied)."""
    return ti.ndarray({torch.float64: ti.f64, torch.float32: ti.f32, torch.int32: ti.i32}[x.dtype], tuple(x.shape))


def device_copy(x: torch.Tensor):
    """A Taichi ndarray on the device holding tensor x."""
    out = device_array(x)
    out.from_numpy(x.contiguous().numpy())
    return out


class ResidentArrays:
    """One simulator's kernel arguments on the device, and its steps there: `substeps` is its
    kernel module, `parts` the launches a substep is cut into (0: one), `options` advance()'s
    compile-time arguments after `threads` (the local array sizes, walker, scene, spilled), the
    tensors the host's copies (BatchSim's)."""

    def __init__(self, substeps: ModuleType, parts: int, options: tuple, topology, terrain, scratch: tuple,
                 state: torch.Tensor, status: torch.Tensor, metrics: torch.Tensor):
        self.substeps, self.parts, self.options = substeps, parts, options
        self.state, self.status, self.metrics = state, status, metrics
        t, g = topology, terrain
        self.arrays = {name: device_copy(x) for name, x in (
            ("counts", t.counts), ("edges", t.edges), ("edge_params", t.edge_params), ("voxels", t.voxels),
            ("points", t.points), ("geometry", g.geometry), ("flags", g.flags), ("cells", g.cells),
            ("reals", scratch[0]), ("ints", scratch[1]), ("box", scratch[2]))}
        self.arrays.update({name: device_array(x) for name, x in (
            ("state", state), ("start", state), ("status", status), ("metrics", metrics))})

    def step(self, actions: torch.Tensor, n_steps: int) -> None:
        """n_steps env steps, a few substeps per launch (kernels.SPIRV_SUBSTEPS), or a part of one
        (kernels.SCENE_PARTS), under lavapipe's cap on one invocation's loop iterations. A robot
        that turns unstable within a step gets back the state it had at the step's start, as in
        one launch per step, which does not write that state."""
        d, k = self.arrays, self.substeps
        if "actions" not in d or tuple(d["actions"].shape) != tuple(actions.shape):
            d["actions"] = device_array(actions)
        host = (("actions", actions), ("state", self.state), ("status", self.status), ("metrics", self.metrics))
        for name, x in host:
            d[name].from_numpy(x.numpy())
        threads = 1 << (self.status.shape[0] - 1).bit_length()  # kernels.advance's `threads`
        for _ in range(n_steps):
            d["start"].copy_from(d["state"])
            stable = self.status[:, k.UNSTABLE] == 0
            for first in range(0, k.SUBSTEPS, k.SPIRV_SUBSTEPS):
                for part in range(max(self.parts, 1)):
                    k.advance(1, first, self.parts, part, k.SPIRV_SUBSTEPS, 1, False, threads, *self.options,
                              d["actions"], d["state"], d["status"], d["metrics"], d["counts"], d["edges"],
                              d["edge_params"], d["voxels"], d["points"], d["geometry"], d["flags"], d["cells"],
                              d["reals"], d["ints"], d["box"])
            self.status.copy_(torch.from_numpy(d["status"].to_numpy()))
            failed = stable & (self.status[:, k.UNSTABLE] != 0)
            if bool(failed.any()):
                state, start = (torch.from_numpy(d[n].to_numpy()) for n in ("state", "start"))
                state[:, failed] = start[:, failed]
                d["state"].from_numpy(state.numpy())
        self.state.copy_(torch.from_numpy(d["state"].to_numpy()))
        self.metrics.copy_(torch.from_numpy(d["metrics"].to_numpy()))
