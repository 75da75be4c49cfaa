"""The developer benchmarks in scripts/ still run against the current kernel's interface."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def run_script(*args: str) -> str:
    done = subprocess.run([sys.executable, *args], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return done.stdout


def test_ab_kernel_of_the_installed_kernel_against_itself_is_bit_identical():
    out = run_script("scripts/ab_kernel.py", "voxtai/sim/kernels.py", "--task", "Walker-v0", "--batch", "4",
                     "--pairs", "3")
    assert "same final state: True" in out
    median = float(re.search(r"median ([0-9.]+)", out).group(1))
    assert 0.2 < median < 5


def test_bench_divider_times_three_loops():
    out = run_script("scripts/bench_divider.py", "--body", "worm")
    times = [float(t) for t in re.findall(r"([0-9.]+) ns per edge", out)]
    assert len(times) == 3 and all(t > 0 for t in times)
    assert "worm: 47 edges" in out
