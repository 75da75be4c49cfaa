"""voxtai: batched Taichi simulation and evolution of EvoGym voxel soft robots."""

import os

os.environ.setdefault("TI_LOG_LEVEL", "warn")  # keep Taichi's start-up banner out of CLI output

__version__ = "0.1.0"
