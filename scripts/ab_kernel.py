"""A/B of a modified copy of voxtai/sim/kernels.py against the installed one (or another copy), in one process.

    python scripts/ab_kernel.py VARIANT.py [--base OTHER.py] [--task Balancer-v0] [--batch 128] [--pairs 40]

Kernel changes of a few percent drown in this kind of VM's drift (15-40 % between runs minutes
apart), so both kernels advance their own copy of the same bench batch in alternating chunks of
three steps on one thread, timed by CPU time, and the ratio of each adjacent pair of chunks is
kept: the median of those ratios (variant over base) and its quartiles. An A/A run (the
installed file as the variant) gives a median within 1 % and quartiles of about +-4 %. It also
says whether the two batches ended in the same state (the variant must be bit-identical). The
variant keeps `advance`'s signature (BatchSim.step launches it).
"""

import argparse
import importlib.util
import os
import statistics
import time

os.environ["VOXTAI_CPU_THREADS"] = "1"

from voxtai.bench import bench_bodies, sine_schedule  # noqa: E402
from voxtai.sim import kernels  # noqa: E402
from voxtai.sim.simulator import BatchSim  # noqa: E402

CHUNK = 3


def stepper(module, task: str, batch: int):
    """A bench batch whose steps launch `module`'s advance, and its step at schedule time t."""
    sim = BatchSim(bench_bodies(batch), task=task)
    sim.substeps = module
    return sim, lambda t: sim.step(sine_schedule(sim, t))


def load_kernels(path: str, name: str):
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def chunk_rate(sim: BatchSim, step, t: int) -> float:
    done = int(sim.steps.sum())
    start = time.process_time()
    for k in range(CHUNK):
        step(t + k)
    return (int(sim.steps.sum()) - done) / (time.process_time() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("variant", help="a modified copy of voxtai/sim/kernels.py")
    parser.add_argument("--base", help="compare against this modified copy instead of the installed kernel")
    parser.add_argument("--task", default="Balancer-v0")
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--pairs", type=int, default=40, help="chunk pairs timed")
    args = parser.parse_args()
    variant = load_kernels(args.variant, "kernels_variant")
    installed = kernels if args.base is None else load_kernels(args.base, "kernels_base")

    base, base_step = stepper(installed, args.task, args.batch)
    other, other_step = stepper(variant, args.task, args.batch)
    base_step(0)  # compile (or load) both before timing
    other_step(0)
    ratios, best_base, best_other = [], 0.0, 0.0
    for i in range(args.pairs):
        t = 1 + CHUNK * i
        if base.done.all() or other.done.all():
            break
        if i % 2:  # alternate which goes first
            r_other = chunk_rate(other, other_step, t)
            r_base = chunk_rate(base, base_step, t)
        else:
            r_base = chunk_rate(base, base_step, t)
            r_other = chunk_rate(other, other_step, t)
        ratios.append(r_other / r_base)
        best_base, best_other = max(best_base, r_base), max(best_other, r_other)
    q1, _, q3 = statistics.quantiles(ratios, n=4)
    same = bool((base.state == other.state).all()) and bool((base.status == other.status).all())
    print(f"{args.task}, batch {args.batch}, {len(ratios)} pairs: variant / base median "
          f"{statistics.median(ratios):.3f} (quartiles {q1:.3f}-{q3:.3f}); best robot-steps/s "
          f"base {best_base:,.0f}, variant {best_other:,.0f}; same final state: {same}")


if __name__ == "__main__":
    main()
