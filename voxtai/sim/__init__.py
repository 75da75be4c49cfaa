"""The simulator: body -> mesh -> batched state -> substep kernels, for many robots at once.

Nothing here knows about controllers or evolution; everything above imports from here.
BatchSim is importable from this package directly; Taichi loads only when it is first used.
"""


def __getattr__(name):
    if name == "BatchSim":
        from voxtai.sim.simulator import BatchSim

        return BatchSim
    raise AttributeError(f"module 'voxtai.sim' has no attribute {name!r}")


__all__ = ["BatchSim"]
