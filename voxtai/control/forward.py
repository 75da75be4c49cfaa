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
(the material one-hot, empty cells), so a row costs about a third of the dense sum.

The inputs are read where the bridge keeps them: each row's 26 blocks of 8 numbers are indices
into a table of blocks (observations.block_table: 25 window cells, then the time block, whose
first number is the time input), followed by the robot's world inputs. One thread per modular row
(robot, actuator) or per global robot; a robot's result does not depend on the rest of the batch.
"""

import taichi as ti

from voxtai.sim import fmath

arr = ti.types.ndarray()

CELL_FEATURES = 8
CELL_BLOCKS = 25  # the blocks before the time block (observations.ROW_BLOCKS - 1)
TIME_INPUT = CELL_BLOCKS * CELL_FEATURES  # 200
FIRST_WORLD_INPUT = TIME_INPUT + 1


@ti.func
def _accumulate(acc: ti.template(), x, w1t: ti.template(), b, k):
    """acc_j += x W1[j, k] for every hidden unit j, unless x is zero."""
    if x != 0:
        for j in ti.static(range(acc.n)):
            acc[j] += x * w1t[b, k, j]


@ti.func
def _hidden(b, r, width: ti.template(), table: ti.template(), rows: ti.template(), world: ti.template(),
            w1t: ti.template(), b1: ti.template()):
    acc = ti.Vector.zero(float, width)
    for p in range(CELL_BLOCKS):
        block = rows[b, r, p]
        for f in ti.static(range(CELL_FEATURES)):
            _accumulate(acc, table[block, f], w1t, b, p * CELL_FEATURES + f)
    _accumulate(acc, table[rows[b, r, CELL_BLOCKS], 0], w1t, b, TIME_INPUT)
    wr = ti.min(r, world.shape[1] - 1)  # one row of world inputs per robot, or one per row
    for w in range(w1t.shape[1] - FIRST_WORLD_INPUT):
        _accumulate(acc, world[b, wr, w], w1t, b, FIRST_WORLD_INPUT + w)
    for j in ti.static(range(width)):
        acc[j] = ti.max(acc[j] + b1[b, j], 0.0)
    return acc


@ti.func
def _output(hidden, b, o, offset, w2t: ti.template(), b2: ti.template()):
    z = 0.0
    for j in ti.static(range(hidden.n)):
        z += hidden[j] * w2t[b, j, o]
    return offset + fmath.sigmoid(z + b2[b, o])


@ti.kernel
def forward(modular: ti.template(), width: ti.template(), serial: ti.template(), offset: float, table: arr,
            rows: arr, counts: arr, cells: arr, world: arr, w1t: arr, b1: arr, w2t: arr, b2: arr, out: arr):
    """out[b, j] = offset + sigmoid(output) for robot b's j-th actuator, j < counts[b].

    table (N, 8) blocks; rows (B, R, 26) i32 block indices per input row; world (B, 1 or R, W) the
    inputs after the 201 paper ones; w1t (B, inputs, width), b1 (B, width), w2t (B, width, K),
    b2 (B, K); cells (B, A) i32, the global controller's output for actuator j (unused when
    modular, where row j is actuator j and K = 1)."""
    ti.loop_config(serialize=serial)
    if ti.static(modular):
        for task in range(rows.shape[0] * rows.shape[1]):
            b = task // rows.shape[1]
            r = task % rows.shape[1]
            if r < counts[b]:
                hidden = _hidden(b, r, width, table, rows, world, w1t, b1)
                out[b, r] = _output(hidden, b, 0, offset, w2t, b2)
    else:
        for b in range(rows.shape[0]):
            hidden = _hidden(b, 0, width, table, rows, world, w1t, b1)
            for j in range(counts[b]):
                out[b, j] = _output(hidden, b, cells[b, j], offset, w2t, b2)
