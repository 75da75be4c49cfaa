"""What bounds the kernel's spring loop on a CPU, one thread: its gathers or the divider.

    python scripts/bench_divider.py [--body biped] [--precision f64]

Every spring of every RK4 stage needs one square root and one division (EvoGym's arithmetic,
which bit-identity requires). Loops over one body's edges, in nanoseconds per edge: the spring
force as the kernel computes it on the CPU (kernels.spring_groups, SPRING_LANES edges to a
vector: their ends gathered from the flat point array, their square roots and divisions packed);
the same edge by edge (scalar: bound by the divider, as the kernel was before the groups); the
edge-by-edge loop with the square root and division replaced by multiplications (the gathers and
the rest); a square root and a division per edge on contiguous values, SPRING_LANES to a vector
(the divider alone, at the machine's packed rate). When the kernel's loop and the one without the
divider are about equal, the gathers bound it. The last: the kernel's spring loop as a spilled
entry runs it (spring_groups on rows of a flat global array, ten bodies' springs).
"""

import argparse
import math
import time

import numpy as np
import taichi as ti

from voxtai.sim.body import named_body
from voxtai.sim.kernels import SPRING_LANES, FlatView, spring_groups, spring_width
from voxtai.sim.mesh import build_mesh

arr = ti.types.ndarray()
REPEATS = 100_000


@ti.kernel
def spring_loop(variant: ti.template(), reps: ti.i32, ends: arr, k: arr, rest: arr, pos: arr, out: arr):
    """VARIANTS[variant] over the edges, `reps` times, on thread-local arrays."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        ne = ends.shape[0]
        SX = ti.Vector.zero(float, 256)
        SY = ti.Vector.zero(float, 256)
        P = ti.Vector.zero(float, 128)
        UX = ti.Vector.zero(float, 256)
        UY = ti.Vector.zero(float, 256)
        EA = ti.Vector.zero(ti.i32, 256)
        EB = ti.Vector.zero(ti.i32, 256)
        EK = ti.Vector.zero(float, 256)
        R = ti.Vector.zero(float, 256)
        G = ti.Vector.zero(float, 256)
        for j in range(pos.shape[0]):
            P[j] = pos[j]
        for e in range(ne):
            EA[e], EB[e], EK[e], R[e], G[e] = ends[e, 0], ends[e, 1], k[e], rest[e], rest[e]
            UX[e] = P[2 * ends[e, 0]] - P[2 * ends[e, 1]]
            UY[e] = P[2 * ends[e, 0] + 1] - P[2 * ends[e, 1] + 1]
        for r in range(reps):
            if ti.static(variant == 2):  # the divider's work alone, a vector of SPRING_LANES at a time
                for g in range(ne // SPRING_LANES):
                    x = ti.Vector([UX[g * SPRING_LANES + j] for j in ti.static(range(SPRING_LANES))])
                    y = ti.Vector([UY[g * SPRING_LANES + j] for j in ti.static(range(SPRING_LANES))])
                    q = ti.Vector([R[g * SPRING_LANES + j] for j in ti.static(range(SPRING_LANES))])
                    v = ti.sqrt(x * x + y * y) / q
                    for j in ti.static(range(SPRING_LANES)):
                        SX[g * SPRING_LANES + j] = v[j]
            else:
                e_from = 0
                if ti.static(variant == 0):  # the kernel's loop: groups, then the last few edges one by one
                    e_from = spring_groups(P, SX, SY, ne, EA, EB, EK, R, G, False, ti.static(spring_width()), SX,
                                           False)
                for e in range(e_from, ne):
                    ia, ib = EA[e], EB[e]
                    ux, uy = P[2 * ia] - P[2 * ib], P[2 * ia + 1] - P[2 * ib + 1]
                    d = ux * ux + uy * uy
                    s = (d - R[e]) * EK[e] * d
                    if ti.static(variant != 1):  # the spring force (variant 1 without its sqrt and division)
                        d = ti.sqrt(d)
                        s = (d - R[e]) * EK[e] / d
                    SX[e], SY[e] = s * ux, s * uy
            P[0] += SX[r % ne] * 1e-30  # keeps every repetition live
        total = 0.0
        for e in range(ne):
            total += SX[e] + SY[e]
        out[0] = total


VARIANTS = ("spring force (kernel, groups)", "without sqrt and division", "sqrt and division, packed",
            "spring force, edge by edge")


SPILLED_COPIES = 10  # bodies side by side in the spilled loop's rows: as many springs as a large world's


@ti.kernel
def spilled_spring_loop(reps: ti.i32, ne: ti.i32, row: ti.i32, reals: arr, ints: arr):
    """The spring loop as the kernel runs it on a spilled entry (kernels.spring_groups), on rows
    of one flat global array as BatchSim's scratch holds them; every fourth repetition is an RK4
    first stage, which also moves the rest lengths."""
    ti.loop_config(serialize=True)
    for _ in range(1):
        for r in range(reps):
            rows = ti.static(spilled_views(reals, ints, row))
            spring_groups(rows[0], rows[1], rows[2], ne, rows[3], rows[4], rows[5], rows[6], rows[7], r % 4 == 0,
                          ti.static(spring_width()), rows[1], False)
            reals[0] += reals[row + r % ne] * 1e-30  # keeps every repetition live


def spilled_views(reals, ints, row):
    """spring_groups' rows (SP, SX, SY, EA, EB, EK, rest, goal) in spilled_rows()' arrays."""
    real = [FlatView(reals, j * row) for j in range(6)]
    return (*real[:3], FlatView(ints, 0), FlatView(ints, row), *real[3:])


def spilled_rows(mesh, dtype, copies: int = SPILLED_COPIES):
    """`copies` of the mesh side by side in spilled_spring_loop's rows (positions, forces x and y,
    stiffnesses, rest lengths, goals; ends): the edge count, a multiple of four, and the rows."""
    n_p, ne = mesh.pos.shape[0], (mesh.n_edges * copies) // 4 * 4
    row = max(2 * n_p * copies, ne)
    ends = (mesh.edge_ends[None] + n_p * np.arange(copies)[:, None, None]).reshape(-1, 2)[:ne]
    pos = (mesh.pos[None] + np.array([[[10.0 * c, 0.0]] for c in range(copies)])).reshape(-1)
    reals, ints = np.zeros(6 * row, dtype), np.zeros(2 * row, np.int32)
    reals[: pos.size] = pos
    reals[3 * row: 3 * row + ne] = np.tile(mesh.edge_k, copies)[:ne]
    reals[4 * row: 4 * row + ne] = np.tile(mesh.edge_l0, copies)[:ne] * 1.02
    reals[5 * row: 5 * row + ne] = np.tile(mesh.edge_l0, copies)[:ne]
    ints[:ne], ints[row: row + ne] = ends[:, 0], ends[:, 1]
    return ne, row, reals, ints


def best_seconds(call, tries: int = 5) -> float:
    """The shortest CPU time of `tries` calls of `call`."""
    best = math.inf
    for _ in range(tries):
        start = time.process_time()
        call()
        best = min(best, time.process_time() - start)
    return best


def spring_loop_ns(mesh, dtype, variant: int) -> float:
    """Nanoseconds per edge of spring_loop's `variant` over the mesh's edges, one thread (best of 5)."""
    ends = mesh.edge_ends.astype(np.int32)
    k, rest = mesh.edge_k.astype(dtype), mesh.edge_l0.astype(dtype) * dtype(1.02)
    pos, out = mesh.pos.astype(dtype).reshape(-1), np.zeros(1, dtype)
    spring_loop(variant, 10, ends, k, rest, pos, out)  # compiled before timing
    return best_seconds(lambda: spring_loop(variant, REPEATS, ends, k, rest, pos, out)) / (REPEATS * mesh.n_edges) * 1e9


def spilled_ns(mesh, dtype, repeats: int = REPEATS // 10) -> float:
    """Nanoseconds per edge of spilled_spring_loop, one thread (best of 5)."""
    ne, row, reals, ints = spilled_rows(mesh, dtype)
    spilled_spring_loop(4, ne, row, reals, ints)
    return best_seconds(lambda: spilled_spring_loop(repeats, ne, row, reals, ints)) / (repeats * ne) * 1e9


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--body", default="biped")
    parser.add_argument("--precision", choices=["f64", "f32"], default="f64")
    args = parser.parse_args()
    real = ti.f64 if args.precision == "f64" else ti.f32
    ti.init(arch=ti.cpu, default_fp=real, cpu_max_num_threads=1, offline_cache=False, fast_math=False,
            real_matrix_scalarize=False, log_level=ti.WARN)  # as voxtai.sim.backend sets them for the CPU
    mesh = build_mesh(named_body(args.body))
    dtype = np.float64 if args.precision == "f64" else np.float32
    print(f"{args.body}: {mesh.n_edges} edges, {args.precision}, one thread, best of 5")
    for variant, name in enumerate(VARIANTS):
        print(f"  {name:30s} {spring_loop_ns(mesh, dtype, variant):6.2f} ns per edge")
    print(f"  {'spring force, spilled rows':30s} {spilled_ns(mesh, dtype):6.2f} ns per edge "
          f"({SPILLED_COPIES} bodies' springs in global rows, as a large world's entry)")


if __name__ == "__main__":
    main()
