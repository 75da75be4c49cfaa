"""Compile the kernels the suite's child processes use, in a process of its own, so that they are on
disk before any test starts one (conftest.py runs this once per session).

Taichi writes its offline cache when a process ends, not when it compiles; without this every
child process of a cold session (the CLI runs killed mid-way, the worker processes, Ray's workers,
the crash probes) compiled the same kernels again, tens of seconds each on a 2-core machine. With
a warm cache this takes a few seconds.

With --worlds it compiles instead the kernels of the 14 worlds with other bodies (a few classes of
thread-local sizes, tens of seconds each), by replaying one step of test_bodies.py's replay batches.
conftest.py runs it beside the other tests and runs the tests that step those worlds (the
world_kernels fixture) last, so that on a cold machine those kernels compile on the second core
while the first core runs the rest of the suite."""

import sys
import tempfile
from pathlib import Path


def world_replays() -> None:
    """One step of each replay batch of test_bodies.py's short_replays."""
    from test_bodies import cases

    from voxtai.sim.replay import replay

    replay(cases(1))


def main() -> None:
    if sys.argv[1:] == ["--worlds"]:
        return world_replays()
    from voxtai.bench import bench_bodies, sine_schedule
    from voxtai.evolve.config import RunConfig
    from voxtai.runs.runner import Run
    from voxtai.sim.simulator import BatchSim

    # Both launch paths (the calling thread for small batches, Taichi's pool for large ones: threads.py)
    # of the Walker-v0 ground and of the general terrain (Balancer-v0's, the kernel Walker-v0 without
    # its fast ground runs too).
    for task in ("Walker-v0", "Balancer-v0"):
        for size in (1, 512):
            sim = BatchSim(bench_bodies(size), task=task)
            sim.step(sine_schedule(sim, 0))
    with tempfile.TemporaryDirectory() as tmp:  # an evolution's own path, as the CLI runs it
        Run.create(Path(tmp) / "run", RunConfig(reps=2, generations=1, episode_steps=30, save_every=1,
                                                checkpoint_every=1)).run()


if __name__ == "__main__":
    sys.exit(main())
