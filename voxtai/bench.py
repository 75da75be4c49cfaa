"""`voxtai bench`: robot-steps per second of the batched simulator, optionally against EvoGym.

The workload is a mix of the paper's four bodies and random bodies grown by the paper's operator
(the bodies evolution actually evaluates), driven by a sine schedule, with full physics. EvoGym,
when asked for, runs the same bodies and actions in a subprocess in the same run, so the ratio
compares two measurements taken on the same machine at the same time. `task` picks any of the
fixed-terrain tasks: voxtai then times its steps with the task's reward and termination judged
(TaskRun; Walker-v0's are in the kernel), EvoGym its env.step on that task.
"""

from __future__ import annotations

import json
import math
import resource
import subprocess
import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from voxtai.sim.body import NAMED_BODIES, named_body
from voxtai.errors import VoxtaiError
from voxtai.evolve.mutation import random_body
from voxtai.oracle import EVOGYM_BENCH
from voxtai.sim.simulator import BatchSim
from voxtai.sim.tasks import TaskRun


@dataclass
class BenchResult:
    batch: int
    precision: str
    arch: str
    robot_steps_per_s: float  # median over rounds
    first_call_s: float  # compile, or load from the offline cache
    peak_memory_mb: float
    evogym_ratio: float | None = None  # median over rounds of (this round's rate / EvoGym's)
    evogym_ratio_min: float | None = None


def bench_bodies(count: int, seed: int = 0) -> list[np.ndarray]:
    """Half the paper's bodies (cycled), half random grown bodies."""
    rng = np.random.default_rng(seed)
    paper = [named_body(n) for n in NAMED_BODIES]
    return [paper[i % 4] if i % 2 == 0 else random_body(rng) for i in range(count)]


def sine_schedule(sim: BatchSim, t: int) -> torch.Tensor:
    phase = 0.9 * torch.arange(sim.max_actuators, dtype=torch.float64)
    row = 1.1 + 0.5 * torch.sin(2 * math.pi * t / 25 + phase)
    return row.expand(sim.batch_size, -1).to(device=sim.backend.device, dtype=sim.backend.dtype)


def _peak_memory_mb(arch: str) -> float:
    if arch == "cuda":
        return torch.cuda.max_memory_allocated() / 2**20
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


class _Timed:
    """One benchmark batch: its simulator and the time step of its action schedule."""

    def __init__(self, batch: int, precision: str, arch: str, task: str = "Walker-v0"):
        self.sim = BatchSim(bench_bodies(batch), arch=arch, precision=precision, task=task)
        self.run = None if task == "Walker-v0" else TaskRun(self.sim, task)
        start = time.perf_counter()
        self._step(0)
        self.first_call_s = time.perf_counter() - start
        self.t = 1

    def _step(self, t: int) -> None:
        if self.run is None:
            self.sim.step(sine_schedule(self.sim, t))
        else:
            self.run.step(sine_schedule(self.sim, t))
        if self.sim.backend.arch == "cuda":
            torch.cuda.synchronize()

    def rate(self, steps: int) -> float:
        def advance():
            self._step(self.t)
            self.t += 1

        return timed_rate(self.sim, advance, steps)


def timed_steps(sim: BatchSim, advance, calls: int) -> tuple[int, float]:
    """Robot-steps of `sim` over `calls` calls of `advance` (ended robots stop counting), and the
    seconds they took."""
    before = int(sim.steps.sum())
    start = time.perf_counter()
    for _ in range(calls):
        advance()
    return int(sim.steps.sum()) - before, time.perf_counter() - start


def timed_rate(sim: BatchSim, advance, calls: int) -> float:
    """Robot-steps per second of `sim` over `calls` calls of `advance` (timed_steps)."""
    steps, seconds = timed_steps(sim, advance, calls)
    return steps / seconds


def run_bench(batches: list[int], precisions: list[str], arch: str, steps: int, rounds: int = 3,
              evogym_python: str | None = None, evogym_bodies: int = 8, evogym_steps: int = 200,
              on_round=None, task: str = "Walker-v0") -> tuple[list[BenchResult], list[float]]:
    """Rates of every (precision, batch) in `rounds` rounds; with `evogym_python`, each round
    first times EvoGym, so each ratio compares measurements taken moments apart (this kind of VM
    drifts by tens of % within minutes). Returns the results and EvoGym's rate of every round."""
    results, evogym_rates = [], []
    for precision in precisions:
        timed = [_Timed(b, precision, arch, task) for b in batches]
        rates = [[] for _ in batches]
        ratios = [[] for _ in batches]
        for _ in range(rounds):
            evogym = run_evogym(evogym_python, evogym_bodies, evogym_steps, task) if evogym_python else None
            if evogym is not None:
                evogym_rates.append(evogym)
            for i, t in enumerate(timed):
                rates[i].append(t.rate(steps))
                if evogym is not None:
                    ratios[i].append(rates[i][-1] / evogym)
            if on_round:
                on_round()
        for b, t, r, q in zip(batches, timed, rates, ratios):
            results.append(BenchResult(b, precision, arch, float(np.median(r)), t.first_call_s,
                                       _peak_memory_mb(arch), float(np.median(q)) if q else None,
                                       min(q) if q else None))
        del timed
    return results, evogym_rates


def run_voxtai(batch: int, steps: int, precision: str, arch: str, repeats: int = 3) -> BenchResult:
    """Median rate over `repeats` timings of `steps` steps each, no EvoGym."""
    return run_bench([batch], [precision], arch, steps, repeats)[0][0]


def run_evogym(python: str, n_bodies: int, steps: int, task: str = "Walker-v0") -> float:
    """Robot-steps/s of one EvoGym process on the first `n_bodies` bodies of the same mix."""
    bodies = [b.tolist() for b in bench_bodies(n_bodies)]
    with tempfile.TemporaryDirectory() as tmp:
        job = Path(tmp) / "job.json"
        job.write_text(json.dumps({"bodies": bodies, "steps": steps, "task": task}))
        try:
            proc = subprocess.run([python, str(EVOGYM_BENCH), str(job)], capture_output=True, text=True,
                                  timeout=1800)
        except FileNotFoundError:
            raise VoxtaiError(f"--vs-evogym: no such interpreter {python!r}") from None
        except OSError as exc:
            raise VoxtaiError(f"--vs-evogym: cannot run {python!r} ({exc.strerror}); give a Python interpreter "
                              f"with evogym==2.0.0") from None
    if proc.returncode != 0:
        last = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        raise VoxtaiError(f"--vs-evogym: EvoGym run failed ({last}); does {python} have evogym==2.0.0?")
    try:
        result = json.loads(proc.stdout.strip().splitlines()[-1])
        return float(result["robot_steps"]) / float(result["seconds"])
    except (IndexError, ValueError, KeyError, TypeError, ZeroDivisionError):
        raise VoxtaiError(f"--vs-evogym: {python} ran but did not print the timing line; is it a Python "
                          f"interpreter with evogym==2.0.0?") from None


@dataclass
class EpisodeBenchResult:
    batch: int
    controller: str
    robot_steps_per_s: float
    seconds: float
    bridge_share: float  # observations + controller inference, of the episode's wall time


def run_episodes_bench(batch: int, controller: str, precision: str, arch: str,
                       steps: int = 500, task: str = "Walker-v0") -> EpisodeBenchResult:
    """Full episodes with a controller in the loop on random initial bodies and fresh genomes,
    i.e. one generation of batch/17 repetitions (on a task other than Walker-v0 its own episodes,
    which `steps` does not change). A short evaluation (one held action on Walker-v0, the
    launches the episodes make) of the same population first loads the kernels for its sizes, so
    that the timing is the episodes' and not whichever configuration the process ran first."""
    from voxtai.control.controllers import init_genomes
    from voxtai.evolve.episodes import EpisodeConfig, Individual, evaluate, task_architecture

    rng = np.random.default_rng(1)
    genomes = init_genomes(task_architecture(controller, task), batch, torch.Generator().manual_seed(1))
    population = [Individual([random_body(rng)], genomes[i], f"robot {i}") for i in range(batch)]
    config = EpisodeConfig(controller=controller, steps=steps, arch=arch, precision=precision, task=task)
    evaluate(population[:1] if task != "Walker-v0" else population, replace(config, steps=config.action_repeat))
    result = evaluate(population, config)
    executed = float(result.steps.sum())
    return EpisodeBenchResult(batch, controller, executed / result.seconds, result.seconds,
                              result.bridge_seconds / result.seconds)
