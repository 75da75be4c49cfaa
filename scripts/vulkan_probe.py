"""Lavapipe's loop cap, probed in one step: two small bodies (16 and 18 points, 2 x 5 box) held still
for one env step, float64. When a whole step ran in one launch, llvmpipe's cap of 65535 loop
iterations per shader invocation (all loops together) cut it short around substep 21: the COM
after the step was x_0 / n and no point fell. With one substep per launch on Vulkan
(kernels.SPIRV_SUBSTEPS) both backends print the same numbers. Usage: python scripts/vulkan_probe.py [cpu|vulkan]"""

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
