"""The open Vulkan divergence (issue: the GPU path on lavapipe), reproduced in one step: two small
bodies (16 and 18 points, 2 x 5 box) held still for one env step, float64. On the CPU the COM x
barely moves and the bodies settle; on lavapipe (Mesa 22.3) the kernel's COM after the step is
x_0 / n, as if only the first point had reached the kernel's thread-local arrays, and no point
falls. In the 5 x 5 box kernel, bodies of up to 8 voxels agreed with the CPU to round-off and
larger ones failed the same way. The same loads in small kernels do not fail (see the README's
GPU section for what was ruled out). Usage: python scripts/vulkan_probe.py [cpu|vulkan]"""

import sys

import numpy as np
import torch

from voxtai.sim.simulator import BatchSim

arch = sys.argv[1] if len(sys.argv) > 1 else "vulkan"
for body in (np.array([[0, 0, 3, 3, 3], [3, 3, 3, 3, 3]]), np.full((2, 5), 3)):  # 16 and 18 points
    sim = BatchSim([body], arch=arch, precision="f64")
    sim.step(torch.ones((1, sim.max_actuators), dtype=torch.float64))
    print(f"{arch}: {sim.meshes[0].n_points} points, COM x before {float(sim.com_x0[0]):.6f}, "
          f"after one step {float(sim.com_x[0]):.6f}, lowest y {float(sim.pos[0, :, 1].min()):.6f}")
