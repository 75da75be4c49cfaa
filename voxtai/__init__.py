"""voxtai: batched Taichi simulation and evolution of EvoGym voxel soft robots."""

import os

os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "0")  # keep Taichi's banner out of CLI output

__version__ = "0.1.0"
