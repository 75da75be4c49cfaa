"""Where the substep kernel's time goes, loop by loop: perf samples the running JIT code and gdb
disassembles it, so each machine-code loop gets its share of the samples.

    python scripts/profile_kernel.py [--task Balancer-v0] [--batch 128] [--seconds 8] [--top 25]
                                     [--out annotated.txt]

A child process steps a bench batch on one thread; `perf record -e cpu-clock` (a software event,
so it works in VMs without hardware counters) samples it, `gdb -p` disassembles the child's
anonymous executable mappings (Taichi's JIT code), and every loop (the range of a backward jump)
is listed with its share of the JIT samples, hottest first, nested loops included. Samples land a
few instructions after the one that stalled (skid), so read shares by loop, not by instruction.
--out writes the disassembly with a sample count in front of each instruction. Needs Linux perf
and gdb, and ptrace rights over a child process.
"""

import argparse
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections import Counter

CHILD = """
import os, sys, time
os.environ["VOXTAI_CPU_THREADS"] = "1"
from voxtai.bench import bench_bodies, sine_schedule
from voxtai.sim.simulator import BatchSim
sim = BatchSim(bench_bodies({batch}), task={task!r})
sim.step(sine_schedule(sim, 0))
print("ready", flush=True)
t, end = 1, time.time() + {seconds}
while time.time() < end and not bool(sim.done.all()):
    sim.step(sine_schedule(sim, t))
    t += 1
"""

INSTRUCTION = re.compile(r"\s+0x([0-9a-f]+)(?:\s+<[^>]*>)?:\s+(.*)")
JUMP = re.compile(r"j\w+\s+0x([0-9a-f]+)")


def jit_ranges(pid: int) -> list[tuple[int, int]]:
    """Executable mappings without a file: where Taichi's LLVM JIT put the kernels."""
    ranges = []
    with open(f"/proc/{pid}/maps") as maps:
        for line in maps:
            fields = line.split()
            if fields[1].startswith("r-x") and len(fields) == 5:
                lo, hi = fields[0].split("-")
                ranges.append((int(lo, 16), int(hi, 16)))
    return ranges


def disassemble(pid: int, ranges) -> list[tuple[int, str]]:
    commands = [arg for lo, hi in ranges for arg in ("-ex", f"disassemble {lo:#x},{hi:#x}")]
    out = subprocess.run(["gdb", "-p", str(pid), "-batch", *commands], capture_output=True, text=True).stdout
    return [(int(m.group(1), 16), m.group(2).strip()) for m in map(INSTRUCTION.match, out.splitlines()) if m]


def loops(code: list[tuple[int, str]], samples: Counter) -> list[tuple[int, int, int, int]]:
    """(samples, first address, last address, instructions) of every backward jump's range."""
    found = []
    for address, text in code:
        jump = JUMP.match(text)
        if jump and int(jump.group(1), 16) < address:
            lo = int(jump.group(1), 16)
            inside = [a for a, _ in code if lo <= a <= address]
            found.append((sum(samples[a] for a in inside), lo, address, len(inside)))
    return sorted(set(found), reverse=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--task", default="Balancer-v0")
    parser.add_argument("--batch", type=int, default=128)
    parser.add_argument("--seconds", type=float, default=8.0, help="sampling time")
    parser.add_argument("--top", type=int, default=25, help="loops listed")
    parser.add_argument("--out", help="write the annotated disassembly here")
    args = parser.parse_args()
    missing = [tool for tool in ("perf", "gdb") if shutil.which(tool) is None]
    if missing:
        sys.exit(f"profile_kernel: needs {' and '.join(missing)} on PATH")
    code = CHILD.format(batch=args.batch, task=args.task, seconds=args.seconds + 30)
    child = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    try:
        if child.stdout.readline().strip() != "ready":
            sys.exit("profile_kernel: the bench batch did not start")
        with tempfile.TemporaryDirectory() as tmp:
            data = os.path.join(tmp, "perf.data")
            record = subprocess.run(["perf", "record", "-e", "cpu-clock", "-F", "4000", "-p", str(child.pid), "-o",
                                     data, "--", "sleep", str(args.seconds)], capture_output=True, text=True)
            if record.returncode != 0:
                sys.exit(f"profile_kernel: perf record failed: {record.stderr.strip().splitlines()[-1:]}")
            ips = subprocess.run(["perf", "script", "-i", data, "-F", "ip"], capture_output=True, text=True).stdout
        samples = Counter(int(ip, 16) for ip in ips.split())
        code = disassemble(child.pid, jit_ranges(child.pid))
    finally:
        child.kill()
        child.wait()
    in_jit = sum(samples[a] for a, _ in code)
    total = sum(samples.values())
    if not in_jit:
        sys.exit("profile_kernel: no samples fell in JIT code (could gdb attach to the child?)")
    print(f"{args.task}, batch {args.batch}, one thread: {total} samples, {in_jit} ({100 * in_jit / total:.0f} %) "
          f"in JIT code; loops by share of those:")
    for count, lo, hi, size in loops(code, samples)[:args.top]:
        print(f"{100 * count / in_jit:6.1f} %  {lo:#x}-{hi:#x}  {size} instructions")
    if args.out:
        with open(args.out, "w") as out:
            out.writelines(f"{samples[a]:6d} {a:#x}: {text}\n" for a, text in code)


if __name__ == "__main__":
    main()
