"""How far the task bench's ratio could rise without any per-call or task cost: the substep kernel
alone against one EvoGym process, in the same rounds as the bench itself.

    python scripts/bench_bound.py [--vs-evogym /path/to/evogym-venv/bin/python]
                                  [--tasks Balancer-v0 Flipper-v0] [--batch 1024] [--hold 10]

`voxtai bench --task T` advances one env step per kernel launch, with the task's reward and
termination judged after each (actions change every step). Two more batches of the same bodies
judge nothing: one still advances one step per launch (the bench without its task layer), the other
holds each sine action for `--hold` env steps in one launch, so that the launch, the per-robot
setup and the state copies are paid once per `hold` steps: its rate is what the one-step bench
would reach if all of that cost nothing. Each round times EvoGym first, then the three voxtai
batches in turns (`hold` steps of the bench, `hold` of the bare batch, one launch of the held one,
and again), each batch's time summed over the round: this kind of VM drifts by tens of percent in
minutes, and timed one after the other the batches could each see another speed (once the bench ran
faster than its own kernel held). Ratios are medians of the rounds' ratios. The next column is the
kernel's time per robot-step and per core, next to the time per robot-step per core that 40x EvoGym
allows. The last is the divider's floor: the time per robot-step per core that the square root and
the division of every live spring in every RK4 stage (EvoGym's arithmetic, which no bit-identical
kernel can skip) take alone at the machine's packed rate (bench_divider.py's contiguous loop,
SPRING_LANES to a vector, timed here), for the batch's mean count of live springs. "spring loop us"
is the same count at the rate of the kernel's own spring loop, timed here on its path for that
world (thread-local arrays, or a spilled entry's global rows): what the spring forces alone cost a
robot-step of this kernel, however fast everything else were. Without --vs-evogym only voxtai's
rates are printed.
"""

from __future__ import annotations

import argparse
import math

import numpy as np
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

from bench_divider import spilled_ns, spring_loop_ns
from voxtai.bench import bench_bodies, run_evogym, sine_schedule, timed_steps
from voxtai.sim.backend import use_backend
from voxtai.sim.body import named_body
from voxtai.sim.kernels import SUBSTEPS
from voxtai.sim.mesh import build_mesh
from voxtai.sim.simulator import BatchSim
from voxtai.sim.tasks import TaskRun
from voxtai.sim.threads import cpu_threads

SMALL_WORLDS = ["Balancer-v0", "Balancer-v1", "Flipper-v0", "GapJumper-v0", "WingspanMazimizer-v0",
                "HeightMaximizer-v0"]
TARGET = 40.0
RK4_STAGES = 4


def loop_ns(precision: str) -> dict[str, float]:
    """Nanoseconds per edge on one thread (best of 5) of bench_divider's loops over the biped: the
    divider alone (a square root and a division, packed), the kernel's spring loop on
    thread-local arrays and on a spilled entry's global rows."""
    use_backend("cpu", precision)
    real = np.float64 if precision == "f64" else np.float32
    mesh = build_mesh(named_body("biped"))
    return {"divider": spring_loop_ns(mesh, real, 2), "local": spring_loop_ns(mesh, real, 0),
            "spilled": spilled_ns(mesh, real)}


class TaskBatches:
    """One task's three batches of the bench's bodies: stepped like the bench, stepped without the
    task layer, and held."""

    def __init__(self, task: str, batch: int, precision: str, hold: int):
        bodies = bench_bodies(batch)
        self.stepped = BatchSim(bodies, precision=precision, task=task)
        self.run = TaskRun(self.stepped, task)
        self.bare = BatchSim(bodies, precision=precision, task=task)
        self.held = BatchSim(bodies, precision=precision, task=task)
        self.live_springs = float(self.held.topology.counts[:, 6].double().mean())
        self.hold, self.t = hold, 0
        self.one_step()  # the kernels' first launch (compile or cache load), untimed
        self.bare_step()
        self.held_steps()

    def one_step(self) -> None:
        self.run.step(sine_schedule(self.stepped, self.t))
        self.t += 1

    def bare_step(self) -> None:
        self.bare.step(sine_schedule(self.bare, self.t))
        self.t += 1

    def held_steps(self) -> None:
        self.held.step(sine_schedule(self.held, self.t), self.hold)
        self.t += 1

    def interleaved_rates(self, steps: int) -> list[float]:
        """Robot-steps/s of the bench, the bare batch and the held one over about `steps` env
        steps each, in turns of `hold` steps, so that the VM's drift within the round reaches all
        three alike (ended robots stop counting)."""
        turns = ((self.stepped, self.one_step, self.hold), (self.bare, self.bare_step, self.hold),
                 (self.held, self.held_steps, 1))
        counted, spent = [0, 0, 0], [0.0, 0.0, 0.0]
        for _ in range(max(1, steps // self.hold)):
            for k, (sim, advance, calls) in enumerate(turns):
                done, seconds = timed_steps(sim, advance, calls)
                counted[k] += done
                spent[k] += seconds
        return [c / s for c, s in zip(counted, spent)]


def row(evogym: np.ndarray, stepped: np.ndarray, bare: np.ndarray, held: np.ndarray, threads: int,
        floor_us: float, springs_us: float) -> list[str]:
    """A task's cells: each voxtai rate with its ratio (medians of the rounds' ratios) where EvoGym
    ran, the kernel's time per robot-step and core, the divider's floor and the spring loop's."""
    def rate(r):
        if np.isnan(evogym).any():
            return f"{np.median(r):,.0f}"
        return f"{np.median(r / evogym):.1f}x ({np.median(r):,.0f})"

    per_core = f"{threads / np.median(held) * 1e6:.1f}"
    if np.isnan(evogym).any():
        return ["-", rate(stepped), rate(bare), rate(held), per_core, f"{floor_us:.1f}", f"{springs_us:.1f}"]
    allowed = threads / (TARGET * np.median(evogym)) * 1e6
    return [f"{np.median(evogym):,.0f}", rate(stepped), rate(bare), rate(held), f"{per_core} ({allowed:.1f})",
            f"{floor_us:.1f}", f"{springs_us:.1f}"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vs-evogym", metavar="PYTHON", help="an interpreter with evogym==2.0.0")
    parser.add_argument("--tasks", nargs="+", default=SMALL_WORLDS)
    parser.add_argument("--batch", type=int, default=1024)
    parser.add_argument("--precision", default="f64", choices=["f32", "f64"])
    parser.add_argument("--hold", type=int, default=10, help="env steps per launch of the held batch")
    parser.add_argument("--steps", type=int, default=20, help="env steps per timing")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    versus = " x one EvoGym process (robot-steps/s)," if args.vs_evogym else " robot-steps/s,"
    table = Table(title=f"batch {args.batch}, {args.precision}:{versus} medians of {args.rounds} rounds")
    for col in ("task", "EvoGym robot-steps/s", "bench (1 step per launch)", "no task layer (1 per launch)",
                f"kernel alone ({args.hold} per launch)",
                "kernel us per robot-step per core (40x allows)", "divider floor us", "spring loop us"):
        table.add_column(col, justify="right")
    ns = loop_ns(args.precision)
    with Progress(transient=True) as progress:
        bar = progress.add_task("timing", total=len(args.tasks) * args.rounds)
        for task in args.tasks:
            batches = TaskBatches(task, args.batch, args.precision, args.hold)
            evogym, stepped, bare, held = [], [], [], []
            for _ in range(args.rounds):
                evogym.append(run_evogym(args.vs_evogym, 8, 200, task) if args.vs_evogym else math.nan)
                for series, rate in zip((stepped, bare, held), batches.interleaved_rates(args.steps)):
                    series.append(rate)
                progress.advance(bar)
            per_edge_us = batches.live_springs * RK4_STAGES * SUBSTEPS / 1e3
            springs_us = per_edge_us * ns["spilled" if batches.held.spilled else "local"]
            table.add_row(task, *row(*map(np.array, (evogym, stepped, bare, held)), cpu_threads(),
                                     per_edge_us * ns["divider"], springs_us))
            del batches
    Console().print(table)
    print(f"ns per edge, one thread, {args.precision}: divider (square root and division, packed) "
          f"{ns['divider']:.2f}; the kernel's spring loop on thread-local arrays {ns['local']:.2f}, on a "
          f"spilled entry's global rows {ns['spilled']:.2f}")


if __name__ == "__main__":
    main()
