"""What tests/test_same_bits.py compares across CPU types: run by the test natively and under QEMU's
CPU models (one process each), it writes every number a run's bits depend on to one .npz.

    python tests/same_bits_child.py OUT.npz

fmath's functions on arguments over the ranges the kernels use (and the C library's tanh beside
them), the mutation noise, the forward pass on random inputs, a batched evaluation of both
controllers on Walker-v0, queries of a terrain task and of a world with another body (their
actions, rewards and points), and the logs of a 2 x 3 co-optimisation
run with short episodes."""

import ctypes
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

ARGUMENTS = 200_000
STEPS = 40
TASKS = ("UpStepper-v0", "Carrier-v0")  # a terrain world; a world with another body (the scene kernel)


def fmath_values() -> dict:
    import taichi as ti

    from voxtai.sim import fmath
    from voxtai.sim.backend import use_backend

    use_backend("cpu", "f64")
    rng = np.random.default_rng(7)
    x = np.concatenate([rng.uniform(0, 1, ARGUMENTS // 2) * 2.0 ** rng.integers(-12, 5, ARGUMENTS // 2),
                        rng.normal(0, 3, ARGUMENTS // 2)])  # friction's q / (mu N) and the ground's, both signs
    c = rng.uniform(-1, 1, ARGUMENTS)
    out = np.zeros((4, ARGUMENTS))

    @ti.kernel
    def functions(x: ti.types.ndarray(), c: ti.types.ndarray(), out: ti.types.ndarray()):
        for i in range(x.shape[0]):
            out[0, i] = fmath.tanh(x[i])
            out[1, i] = fmath.acos(c[i])
            out[2, i] = fmath.sigmoid(x[i] * 4.0)
            out[3, i] = fmath.expm1(ti.min(x[i], 40.0))

    functions(x, c, out)
    libm = ctypes.CDLL("libm.so.6")
    libm.tanh.restype, libm.tanh.argtypes = ctypes.c_double, [ctypes.c_double]
    return {"fmath": out, "libm_tanh": np.array([libm.tanh(v) for v in x])}


def evaluations() -> dict:
    from voxtai.control.controllers import Architecture, Policy, init_genomes
    from voxtai.envs import es
    from voxtai.evolve.noise import standard_normal
    from test_controllers import observation_rows

    values = {"noise": standard_normal(50_000, torch.Generator().manual_seed(3)).numpy()}
    for kind in ("modular", "global"):
        arch = Architecture(kind)
        genomes = init_genomes(arch, 3, torch.Generator().manual_seed(11))
        rows = observation_rows(3, 25 if kind == "modular" else 1, 12)
        values[f"policy_{kind}"] = Policy.of(arch, genomes)(rows).numpy()
        x = es.initial_genomes(kind, 4, seed=5)
        values[f"evaluate_{kind}"] = es.evaluate(x, ["biped", "worm"], kind, steps=STEPS)
    for task in TASKS:
        values.update(task_queries(task))
    return values


def task_queries(task: str) -> dict:
    """The modular controller's actions over a few queries of `task` (world inputs: terrain sight,
    a package's position), the reward of every step and where every point ends."""
    from voxtai.control.bridge import Bridge
    from voxtai.evolve.episodes import task_architecture
    from voxtai.control.controllers import init_genomes
    from voxtai.sim.body import named_body
    from voxtai.sim.simulator import BatchSim
    from voxtai.sim.tasks import TaskRun

    sim = BatchSim([named_body("biped"), named_body("worm")], task=task)
    run = TaskRun(sim, task)
    arch = task_architecture("modular", task)
    bridge = Bridge(sim, arch, init_genomes(arch, 2, torch.Generator().manual_seed(13)), world=run.world_inputs)
    seen, rewards = [], []
    for _ in range(5):
        act, _ = bridge()
        seen.append(act.numpy().copy())
        for _ in range(4):
            rewards.append(run.step(act)[0].numpy().copy())
    return {f"{task}_actions": np.stack(seen), f"{task}_rewards": np.stack(rewards),
            f"{task}_points": sim.pos.double().numpy().copy()}  # the robots and the world's bodies


def run_logs() -> dict:
    from voxtai.evolve.config import RunConfig
    from voxtai.runs.runner import Run

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "run"
        Run.create(out, RunConfig(reps=2, generations=3, episode_steps=STEPS)).run()
        return {name: np.frombuffer((out / name).read_bytes(), np.uint8) for name in ("fitness.csv", "genealogy.csv")}


def main() -> None:
    values = {**fmath_values(), **evaluations(), **run_logs()}
    np.savez(sys.argv[1], **values)


if __name__ == "__main__":
    main()
