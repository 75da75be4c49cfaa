"""Env-steps per second of voxtai's make_vec against EvoGym's SyncVectorEnv, same run.

    python scripts/bench_envs.py --vs-evogym /path/to/evogym-venv/bin/python [--num-envs 1 64 1024]

Both sides run the same task, body and sine actions through the gymnasium API (numpy actions in,
observations, rewards and flags out, autoreset on). EvoGym runs in its own interpreter, kept alive
so that each round times EvoGym and then voxtai moments apart; the ratio is the median (and the
lowest) of the rounds' ratios, because this kind of VM drifts by tens of percent within minutes.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import time

import numpy as np
import torch
from rich.console import Console
from rich.progress import Progress
from rich.table import Table

import voxtai.envs as ve
from voxtai.oracle import EVOGYM_VEC_BENCH


def sine_actions(t: int, shape: tuple[int, int]) -> np.ndarray:
    return np.broadcast_to(1.1 + 0.5 * np.sin(2 * math.pi * t / 25 + 0.9 * np.arange(shape[1])), shape).copy()


def voxtai_rate(vec: ve.VoxtaiVectorEnv, steps: int, clock: list[int]) -> float:
    start = time.perf_counter()
    for _ in range(steps):
        vec.step(sine_actions(clock[0], vec.action_space.shape))
        clock[0] += 1
    return vec.num_envs * steps / (time.perf_counter() - start)


def ask(oracle: subprocess.Popen, num_envs: int, steps: int) -> dict:
    """One timing request to the EvoGym process; waits for its answer, so voxtai is never timed
    while EvoGym still runs."""
    oracle.stdin.write(json.dumps({"num_envs": num_envs, "steps": steps}) + "\n")
    oracle.stdin.flush()
    line = oracle.stdout.readline()
    try:
        answer = json.loads(line)
        if answer["env_steps"] != num_envs * steps:
            raise ValueError
        return answer
    except (ValueError, KeyError, TypeError):
        raise SystemExit(f"--vs-evogym: the EvoGym process answered {line.strip()!r} to a request for "
                         f"{num_envs} envs x {steps} steps") from None


def steps_for(num_envs: int, env_steps: int) -> int:
    """Vector steps that make about `env_steps` env-steps (at least 2)."""
    return max(2, env_steps // num_envs)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--num-envs", type=int, nargs="+", default=[1, 64, 1024])
    parser.add_argument("--task", default="Walker-v0")
    parser.add_argument("--body", default="biped")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--env-steps", type=int, default=2048, help="voxtai env-steps per timing")
    parser.add_argument("--evogym-env-steps", type=int, default=256, help="EvoGym env-steps per timing")
    parser.add_argument("--vs-evogym", metavar="PYTHON", help="an interpreter with evogym==2.0.0")
    parser.add_argument("--torch-threads", type=int, default=1,
                        help="torch intra-op threads for the env's observation arithmetic (the simulator "
                             "kernel's threads are Taichi's and unaffected); 0 keeps torch's default")
    args = parser.parse_args()
    if args.torch_threads > 0:
        torch.set_num_threads(args.torch_threads)

    vecs = {n: ve.make_vec(args.task, args.body, n) for n in args.num_envs}
    clocks = {n: [0] for n in args.num_envs}
    for n, vec in vecs.items():  # first call: kernel compile or cache load, untimed
        vec.reset(seed=0)
        voxtai_rate(vec, 1, clocks[n])
    oracle = None
    if args.vs_evogym:
        body = json.dumps(vecs[args.num_envs[0]].body.tolist())
        oracle = subprocess.Popen([args.vs_evogym, str(EVOGYM_VEC_BENCH), args.task, body],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    ours = {n: [] for n in args.num_envs}
    theirs = {n: [] for n in args.num_envs}
    with Progress(transient=True) as progress:
        bar = progress.add_task("timing", total=args.rounds * len(args.num_envs))
        for r in range(args.rounds):
            for n in args.num_envs:
                if oracle is not None:
                    if r == 0:  # builds EvoGym's n envs; time again for the record
                        ask(oracle, n, 1)
                    answer = ask(oracle, n, steps_for(n, args.evogym_env_steps))
                    theirs[n].append(answer["env_steps"] / answer["seconds"])
                ours[n].append(voxtai_rate(vecs[n], steps_for(n, args.env_steps), clocks[n]))
                progress.advance(bar)
    if oracle is not None:
        oracle.stdin.close()
        oracle.wait()

    table = Table(title=f"{args.task}, {args.body}: env-steps/s, medians of {args.rounds} rounds")
    for col in ("num_envs", "voxtai make_vec", "EvoGym SyncVectorEnv", "ratio median (lowest)"):
        table.add_column(col, justify="right")
    for n in args.num_envs:
        row = [str(n), f"{np.median(ours[n]):,.0f}"]
        if theirs[n]:
            ratios = np.array(ours[n]) / np.array(theirs[n])
            row += [f"{np.median(theirs[n]):,.0f}", f"{np.median(ratios):.1f}x ({ratios.min():.1f}x)"]
        else:
            row += ["-", "-"]
        table.add_row(*row)
    Console().print(table)


if __name__ == "__main__":
    main()
