"""The developer tools in scripts/ (benchmarks, A/B, profiler) still run against the current kernel."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def run_script(*args: str) -> str:
    env = {**os.environ, "COLUMNS": "200"}  # rich tables on one line per row
    done = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


@pytest.mark.slow
def test_ab_kernel_of_the_installed_kernel_against_itself_is_bit_identical():
    out = run_script("scripts/ab_kernel.py", "voxtai/sim/kernels.py", "--task", "Walker-v0", "--batch", "4",
                     "--pairs", "3")
    assert "same final state: True" in out
    median = float(re.search(r"median ([0-9.]+)", out).group(1))
    assert 0.2 < median < 5


def test_bench_divider_times_five_loops():
    out = run_script("scripts/bench_divider.py", "--body", "worm")
    times = [float(t) for t in re.findall(r"([0-9.]+) ns per edge", out)]
    assert len(times) == 5 and all(t > 0 for t in times)
    kernel, _, divider, edge_by_edge, _ = times
    assert divider < kernel < edge_by_edge  # the groups pack the divider's work, which bounds the scalar loop
    assert "worm: 47 edges" in out


@pytest.mark.slow
def test_bench_bound_times_the_bench_and_the_held_kernel():
    out = run_script("scripts/bench_bound.py", "--tasks", "Flipper-v0", "--batch", "4", "--steps", "4", "--hold", "2",
                     "--rounds", "1")
    cells = re.search(r"Flipper-v0\s*│\s*-" + r"\s*│\s*([0-9,.]+)" * 6, out)
    assert cells, out
    rates = [float(c.replace(",", "")) for c in cells.groups()]
    assert all(r > 0 for r in rates)  # bench, no task layer, held (robot-steps/s), us per robot-step, floors
    kernel_us, floor_us, springs_us = rates[3:]
    assert floor_us < springs_us < kernel_us  # the divider's work is part of the spring loop's, which is the kernel's
    loops = re.search(r"divider \(square root and division, packed\) ([0-9.]+); the kernel's spring loop on "
                      r"thread-local arrays ([0-9.]+), on a spilled entry's global rows ([0-9.]+)", out)
    divider, local, spilled = map(float, loops.groups())
    assert 0.02 < divider < local < spilled < 50


@pytest.mark.slow
def test_ab_kernel_against_another_copy_as_base(tmp_path):
    base = tmp_path / "base_kernels.py"
    base.write_text((ROOT / "voxtai/sim/kernels.py").read_text())
    out = run_script("scripts/ab_kernel.py", "voxtai/sim/kernels.py", "--base", str(base), "--task", "UpStepper-v0",
                     "--batch", "4", "--pairs", "3")
    assert "UpStepper-v0, batch 4, 3 pairs" in out and "same final state: True" in out


def can_profile() -> bool:
    """perf may sample (a software event) and gdb may attach to another process."""
    if not (shutil.which("perf") and shutil.which("gdb")):
        return False
    try:
        scope = int(Path("/proc/sys/kernel/yama/ptrace_scope").read_text())
    except (OSError, ValueError):
        scope = 0
    if scope > 0 and os.geteuid() != 0:
        return False
    probe = subprocess.run(["perf", "record", "-q", "-e", "cpu-clock", "-o", os.devnull, "--", "true"],
                           capture_output=True)
    return probe.returncode == 0


@pytest.mark.skipif(not can_profile(), reason="needs perf sampling and gdb attach rights")
@pytest.mark.slow
def test_profile_kernel_finds_the_substep_loop(tmp_path):
    out = run_script("scripts/profile_kernel.py", "--task", "Walker-v0", "--batch", "8", "--seconds", "2", "--top",
                     "3", "--out", str(tmp_path / "annotated.txt"))
    shares = [float(s) for s in re.findall(r"^\s*([0-9.]+) %", out, flags=re.M)]
    assert len(shares) == 3 and shares[0] > 50  # the loop over substeps holds most of the kernel's time
    annotated = (tmp_path / "annotated.txt").read_text().splitlines()
    assert sum(int(line.split()[0]) for line in annotated) > 0


@pytest.mark.slow
def test_the_quick_compile_the_suite_runs_on_gives_the_bits_of_the_optimized_one():
    """conftest.py runs the suite on quick-compiled kernels (backend.compile_mode); a study runs on
    optimized ones. Both must step the same bits: Walker-v0's ground, a fixed terrain, a world
    with a second body."""
    out = run_script("scripts/same_bits.py", "--against", ".", "--compile", "quick", "--base-compile", "optimized",
                     "--steps", "30", "--only", "walker_biped_sine.npz", "--only", "upstepper_v0_biped_sine.npz",
                     "--only", "pusher_v0_*")
    assert re.search(r"^(\d+) of \1 arrays identical \(4 cases", out, re.M), out
