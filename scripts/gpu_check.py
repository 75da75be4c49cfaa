"""Prepared GPU check: parity replays and benchmarks on CUDA, and on the GPU's Vulkan driver where
it has one, results into one file.

    python scripts/gpu_check.py [--out gpu_check.txt] [--steps 10]

Replays every Walker-v0 reference case on `cuda` in float64 and float32 with the float64 parity
criterion, then times `voxtai bench --arch cuda` at batch 1024, 16384 and 65536; where a Vulkan
device is there too, the float64 replays and the batch-1024 and 16384 bench again on `vulkan`.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--out", default="gpu_check.txt")
    parser.add_argument("--steps", type=int, default=10)
    args = parser.parse_args()

    import torch

    if not torch.cuda.is_available():
        print("gpu_check: no CUDA GPU visible to torch on this machine; nothing was run", file=sys.stderr)
        return 2
    from voxtai.bench import run_voxtai
    from voxtai.sim.backend import has_vulkan_device
    from voxtai.sim.replay import load_case, parity, replay

    lines = [f"voxtai GPU check, {time.strftime('%Y-%m-%d %H:%M:%S')}, {torch.cuda.get_device_name(0)}, "
             f"torch {torch.__version__}, python {platform.python_version()}"]
    report: dict = {"device": torch.cuda.get_device_name(0), "parity": {}, "bench": []}
    cases = [load_case(f) for f in sorted((ROOT / "tests" / "data").glob("walker_*.npz"))]
    vulkan = has_vulkan_device()
    runs = [("cuda", "f64"), ("cuda", "f32")] + ([("vulkan", "f64")] if vulkan else [])
    for arch, precision in runs:
        start = time.perf_counter()
        trajectories = replay(cases, arch=arch, precision=precision)
        elapsed = time.perf_counter() - start
        rows = []
        for case, traj in zip(cases, trajectories):
            p = parity(case, traj)
            rows.append({"case": case.name, "short_error": p.short_error, "horizon": p.horizon,
                         "short_ok": p.short_ok, "final_com_x": p.final_com_x, "com_range": p.com_range,
                         "steps": p.steps, "reference_steps": p.reference_steps, "long_ok": p.long_ok})
        report["parity"][f"{arch}/{precision}"] = rows
        short = sum(r["short_ok"] for r in rows)
        long = sum(r["long_ok"] for r in rows)
        lines.append(f"\nreplay {arch}/{precision} ({elapsed:.1f} s incl. compile): short horizon {short}/{len(rows)}, "
                     f"long horizon {long}/{len(rows)}")
        for r in rows:
            lines.append(f"  {r['case']:26s} short {r['short_error']:.2e} over {r['horizon']:3d} steps   "
                         f"COM {r['final_com_x']:8.3f} in [{r['com_range'][0]:.3f}, {r['com_range'][1]:.3f}]   "
                         f"steps {r['steps']} vs {r['reference_steps'][0]}-{r['reference_steps'][1]}")
    if not vulkan:
        lines.append("\nvulkan: no Vulkan device on this machine (the GPU's Vulkan driver, e.g. libnvidia-gl, "
                     "is not installed); not run")
    benches = [("cuda", p, b) for p in ("f64", "f32") for b in (1024, 16384, 65536)]
    benches += [("vulkan", "f64", b) for b in (1024, 16384)] if vulkan else []
    lines.append("\nbench (robot-steps/s, 1 step = 30 substeps)")
    for arch, precision, batch in benches:
        r = run_voxtai(batch, args.steps, precision, arch)
        report["bench"].append(dict(r.__dict__, arch=arch))
        lines.append(f"  {arch:6s} batch {batch:6d} {precision}: {r.robot_steps_per_s:12,.0f}   first call "
                     f"{r.first_call_s:6.2f} s   peak GPU memory {r.peak_memory_mb:8,.0f} MB")
    text = "\n".join(lines) + "\n\n" + json.dumps(report, indent=1, default=float) + "\n"
    Path(args.out).write_text(text)
    print("\n".join(lines))
    print(f"\nwritten to {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
