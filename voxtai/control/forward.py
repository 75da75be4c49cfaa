"""The controllers' forward pass as one Taichi kernel, so that a genome's actions are the same bits
on every CPU type and device.

A BLAS matmul chooses its blocking, vector width and kernels by CPU (MKL by instruction set and by
vendor) and torch's sigmoid its approximation by instruction set, so the same genome acted
differently on an Intel and an AMD machine. Here every output is fixed by its order of operations,
each product and sum rounded once (IEEE 754 does that the same everywhere):

  hidden_j = relu((x_0 W1[j, 0] + x_1 W1[j, 1] + ... + x_last W1[j, last]) + b1_j)     from +0
  action_o = offset + sigmoid((hidden_0 W2[o, 0] + ... + hidden_31 W2[o, 31]) + b2_o)    from +0

with fmath's sigmoid (offset 0.6 for actions). Inputs that are zero are skipped: a product with a
zero factor added to a sum that started at +0 changes no bit, and most of an observation is zero
(the material one-hot has one 1, whose product is the weight itself; empty cells), so a row costs
about a fifth of the dense sum.

The inputs are read where the bridge keeps them: each row's 26 blocks are indices into a table of
blocks (observations.block_table of cell_values: each window cell's 8 inputs as 4 numbers, the
one-hot as its index; then the time block, whose first number is the time input), followed by the
robot's world inputs. One thread per modular row
(robot, actuator) or per global robot; a robot's result does not depend on the rest of the batch.
"""

import functools

import taichi as ti

from voxtai.sim import fmath

arr = ti.types.ndarray()

CELL_FEATURES = 8  # inputs per window cell: material one-hot (5), volume, velocity (2)
ONE_HOT = 5
CELL_VALUES = 4  # how the table holds them: the one-hot's index, volume, velocity (observations.py)
CELL_BLOCKS = 25  # the blocks before the time block (observations.ROW_BLOCKS - 1)
TIME_INPUT = CELL_BLOCKS * CELL_FEATURES  # 200
FIRST_WORLD_INPUT = TIME_INPUT + 1


@functools.cache
def kernel(width: int, real):
    """The forward kernel for `width` hidden units in `real` (ti.f64 or ti.f32).

    A hidden layer's weights and the table's blocks are vector-typed arrays, so that a thread reads
    one input's `width` weights as one vector and LLVM computes the `width` products and sums as
    vector instructions (each lane the same IEEE operation as alone, so the same bits): a scalar
    array's element addresses are computed one by one, and that code ran 2.4x slower."""
    hidden_row = ti.types.vector(width, real)
    block = ti.types.vector(CELL_VALUES, real)

    @ti.func
    def accumulate(acc: ti.template(), x, weights):
        if x != 0:
            acc += x * weights

    @ti.func
    def hidden(b, r, table: ti.template(), rows: ti.template(), world: ti.template(), w1: ti.template()):
        acc = ti.Vector.zero(real, width)
        for p in range(CELL_BLOCKS):
            x = table[rows[b, r, p]]
            acc += w1[b, p * CELL_FEATURES + ti.cast(x[0], ti.i32)]  # the one-hot's 1 (times 1: exactly)
            for f in ti.static(range(1, CELL_VALUES)):
                accumulate(acc, x[f], w1[b, p * CELL_FEATURES + ONE_HOT - 1 + f])
        accumulate(acc, table[rows[b, r, CELL_BLOCKS]][0], w1[b, TIME_INPUT])
        wr = ti.min(r, world.shape[1] - 1)  # one row of world inputs per robot, or one per row
        bias = w1.shape[1] - 1
        for w in range(bias - FIRST_WORLD_INPUT):
            accumulate(acc, world[b, wr, w], w1[b, FIRST_WORLD_INPUT + w])
        return ti.max(acc + w1[b, bias], 0.0)

    @ti.func
    def output(h, b, o, offset, w2: ti.template()):
        z = ti.cast(0.0, real)
        for j in ti.static(range(width)):
            z += h[j] * w2[b, j, o]
        return offset + fmath.sigmoid(z + w2[b, width, o])

    @ti.kernel
    def forward(modular: ti.template(), serial: ti.template(), offset: real,
                table: ti.types.ndarray(dtype=block, ndim=1), rows: arr, counts: arr, cells: arr, world: arr,
                w1: ti.types.ndarray(dtype=hidden_row, ndim=2), w2: arr, out: arr):
        """out[b, j] = offset + sigmoid(output) for robot b's j-th actuator, j < counts[b].

        table (N, 4) blocks of CELL_VALUES; rows (B, R, 26) i32 block indices per input row; world (B, 1 or R, W)
        the inputs after the 201 paper ones; w1 (B, inputs + 1, width) W1 transposed then b1; w2
        (B, width + 1, K) W2 transposed then b2; cells (B, A) i32, the global controller's output
        for actuator j (unused when modular, where row j is actuator j and K = 1)."""
        ti.loop_config(serialize=serial)
        if ti.static(modular):
            for task in range(rows.shape[0] * rows.shape[1]):
                b = task // rows.shape[1]
                r = task % rows.shape[1]
                if r < counts[b]:
                    out[b, r] = output(hidden(b, r, table, rows, world, w1), b, 0, offset, w2)
        else:
            for b in range(rows.shape[0]):
                h = hidden(b, 0, table, rows, world, w1)
                for j in range(counts[b]):
                    out[b, j] = output(h, b, cells[b, j], offset, w2)

    return forward
