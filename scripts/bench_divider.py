"""What bounds the kernel's spring loop on a CPU, one thread: its gathers or the divider.

    python scripts/bench_divider.py [--body biped] [--precision f64]

Every spring of every RK4 stage needs one square root and one division (EvoGym's arithmetic,
which bit-identity requires). Three loops over one body's edges, in nanoseconds per edge: the
spring force as kernels.stage_forces computes it (edge ends gathered from the flat point array);
the same loop with the square root and division replaced by multiplications (the gathers and the
rest); a square root and a division per edge on contiguous values (the divider alone, vectorised
by LLVM). When all three are about equal, neither removing the divisions nor removing the gathers
would make the loop faster.
"""

import argparse
import time

import numpy as np
import taichi as ti

from voxtai.sim.body import named_body
from voxtai.sim.mesh import build_mesh

arr = ti.types.ndarray()
REPEATS = 100_000


@ti.kernel
def spring_loop(variant: ti.template(), reps: ti.i32, ends: arr, k: arr, rest: arr, pos: arr, out: arr):
    ti.loop_config(serialize=True)
    for _ in range(1):
        ne = ends.shape[0]
        SX = ti.Vector.zero(float, 256)
        SY = ti.Vector.zero(float, 256)
        P = ti.Vector.zero(float, 128)
        UX = ti.Vector.zero(float, 256)
        UY = ti.Vector.zero(float, 256)
        for j in range(pos.shape[0]):
            P[j] = pos[j]
        for e in range(ne):
            UX[e] = P[2 * ends[e, 0]] - P[2 * ends[e, 1]]
            UY[e] = P[2 * ends[e, 0] + 1] - P[2 * ends[e, 1] + 1]
        for r in range(reps):
            for e in range(ne):
                if ti.static(variant == 2):  # the divider's work alone
                    SX[e] = ti.sqrt(UX[e] * UX[e] + UY[e] * UY[e]) / rest[e]
                else:
                    ia, ib = ends[e, 0], ends[e, 1]
                    ux, uy = P[2 * ia] - P[2 * ib], P[2 * ia + 1] - P[2 * ib + 1]
                    d = ux * ux + uy * uy
                    s = (d - rest[e]) * k[e] * d
                    if ti.static(variant == 0):  # the kernel's spring force
                        d = ti.sqrt(d)
                        s = (d - rest[e]) * k[e] / d
                    SX[e], SY[e] = s * ux, s * uy
            P[0] += SX[r % ne] * 1e-30  # keeps every repetition live
        total = 0.0
        for e in range(ne):
            total += SX[e] + SY[e]
        out[0] = total


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--body", default="biped")
    parser.add_argument("--precision", choices=["f64", "f32"], default="f64")
    args = parser.parse_args()
    real = ti.f64 if args.precision == "f64" else ti.f32
    ti.init(arch=ti.cpu, default_fp=real, cpu_max_num_threads=1, offline_cache=False, fast_math=False,
            log_level=ti.WARN)
    mesh = build_mesh(named_body(args.body))
    dtype = np.float64 if args.precision == "f64" else np.float32
    ends = mesh.edge_ends.astype(np.int32)
    k, rest = mesh.edge_k.astype(dtype), mesh.edge_l0.astype(dtype) * dtype(1.02)
    pos = mesh.pos.astype(dtype).reshape(-1)
    out = np.zeros(1, dtype)
    print(f"{args.body}: {mesh.n_edges} edges, {args.precision}, one thread, best of 5")
    for variant, name in enumerate(("spring force (kernel)", "without sqrt and division", "sqrt and division, contiguous")):
        spring_loop(variant, 10, ends, k, rest, pos, out)
        best = min(_timed(variant, ends, k, rest, pos, out) for _ in range(5))
        print(f"  {name:28s} {best / (REPEATS * mesh.n_edges) * 1e9:6.2f} ns per edge")


def _timed(variant, ends, k, rest, pos, out) -> float:
    start = time.process_time()
    spring_loop(variant, REPEATS, ends, k, rest, pos, out)
    return time.process_time() - start


if __name__ == "__main__":
    main()
