"""Substep kernels: EvoGym's physics for a whole batch of robots on one task's fixed terrain
(physics spec §3-§5; Walker-v0's ground row as a fast path, any terrain through worlds.py), each
robot with the world's other bodies where the task has them (scene.py).

One Taichi thread advances one batch entry (a robot, and the bodies of its world) through all its
env steps. The entry's point state and topology are loaded once per call into thread-local arrays
(registers/stack, sized by the batch's largest entry), so the 30 substeps per step touch no global
memory; off the CPU a world of hundreds of points (a soft bridge, a pipe, loose blocks) keeps them
in global scratch rows instead (`spilled`, EntryView), with the same arithmetic. Arithmetic runs
in EvoGym's order (springs in edge order, constraints Jacobi then Gauss-Seidel, contacts in
voxel-index order), so a robot's trajectory does not depend on what else is in the batch.

Speed on CPU comes from vector instructions within one robot: point arrays are flat (x0, y0, x1,
y1, ...), the topology is copied to local arrays once per call, every loop that computes per-edge
values (spring forces, limit corrections) is separate from the scatter that adds them to points,
which keeps EvoGym's summation order, and the spring forces are computed a vector of edges at a
time (spring_groups), their square roots and divisions packed. In a world with other bodies each
movable surface voxel's contact candidates are listed once and kept while the boxes stay within
a margin (build_pair_lists), instead of a scan of the surface in every substep.

Global arrays are torch tensors passed as ndarrays, a few tables rather than one array per
quantity because each argument costs Python time on every launch (B robots, padded; the counts
say what is real):
  state   (4, B, NP, 2)  pos, vel (RK4 velocity), vel_true (finite difference), pos_last
  counts  (B, 8) i32     points, edges, voxels, actuators of the entry; the robot's points, voxels; live
                         edges; integrated points
  edges   (B, NE, 4) i32 ends a, b, driving actuators (-1 = none); (B, NE, 2) stiffness, build length
  voxels  (B, NV, 16) i32 corners TL,TR,BR,BL; sides top,right,bottom,left; side flags (bit 0
          surface, bit 1 stored against the outward cycle); row, col, material; body (0 = robot)
  robots  (B, 4) i32 status [done, steps, unstable, goal]; (B, 4) real metrics
          [com_x, com_x at reset, last reward, reward sum]; (B, NA) actions
  terrain (NT, 12) corners and box, (NT, 4) i32 side flags, (2, rows + 1, cols + 1) i32 cells:
          each cell's surface voxel and the grid's summed-area counts (worlds.TerrainArrays)
  scratch reals, ints, box: the spilled entries' working arrays (see advance)
"""

import taichi as ti
from taichi.lang import impl

from voxtai.sim import fmath
from voxtai.sim.batch import VOX_BODY, VOX_EDGES, VOX_FLAGS, VOX_INFO, VOX_POINTS
from voxtai.sim.body import FIXED, RIGID

arr = ti.types.ndarray()
tmpl = ti.template()

# Physics constants (physics spec §1).
DT = 1e-4
SUBSTEPS = 30
H = 0.1
DRAG = 0.1
GRAVITY = 110.0
K_GROUND_PLANE = 2e6 * 7
K_CONTACT = 3e5 * 7
CONTACT_OFFSET = 0.005
CONTACT_DAMPING = 140.0
FRICTION_GAIN = 150.0 * 8
DYNAMIC_FRICTION = 0.2
REST_CONVERGENCE = 0.006
GROUND_VOXELS = 100
GOAL_X = 99 * 0.1
UNSTABLE_PENALTY = 3.0
GOAL_BONUS = 1.0
ACTION_MIN, ACTION_MAX = 0.6, 1.6

CPU_SPREAD = 512  # see advance()
# Substeps per launch on Vulkan (see advance()): Mesa's llvmpipe, which lavapipe runs on, caps the
# loop iterations of one shader invocation, all loops together, at 65535 (LP_MAX_TGSI_LOOP_ITERATIONS,
# a compile-time constant of Mesa's gallivm); past it every loop runs its body once and exits, with no
# error. One substep of a 16-point body takes about 3000 iterations, so a whole step (30 substeps)
# per launch overruns it; one substep per launch stays far below it. It must divide SUBSTEPS.
SPIRV_SUBSTEPS = 1
# On Vulkan a substep of a world with other bodies is cut further, into launches of a share of its
# contacts each, two of RK4's stages each and the edge limits (advance_entry's `parts`): one
# substep of a large world (BridgeWalker-v0, Traverser-v0: 120-161 movable surface voxels) overran
# the cap in its contacts.
CONTACT_PARTS = 4
SCENE_PARTS = CONTACT_PARTS + 3
assert SUBSTEPS % SPIRV_SUBSTEPS == 0
# One robot-step's work on one CPU core, at the least, by precision: the bench mix takes 20-30 us in
# f32 and 45-60 us in f64 on the README's VM. It decides which launches are too small for the
# thread pool (threads.py).
ROBOT_STEP_CPU_S = {"f32": 20e-6, "f64": 45e-6}
FAR_PAIR = 256  # see surface_pairs()
CHUNK_BITS = 3
CHUNK = 1 << CHUNK_BITS  # consecutive surface voxels per box of a scene's broad phase (see contacts())
PAIR_MARGIN = 0.04  # grid units by which a listed pair's boxes may miss when listed; see build_pair_lists()
PAIR_SLOTS = 8  # listed candidates per voxel that a thread-local entry has room for; see build_pair_lists()
PAIR_CODE_SHIFT = 16  # a listed candidate: surface index | pair_code() << PAIR_CODE_SHIFT
PAIR_INDEX_MASK = (1 << PAIR_CODE_SHIFT) - 1
CELL_SLACK = 1e-6  # cells; see contacts()
LIMIT_MARGIN = 1e-5  # relative, on squared lengths; see edge_limits()
MAX_RANGES = 8  # runs of point indices a thread-local scene integrates; see integrated_ranges()
RANGE_GAP = 8  # points not integrated that a run may take in to stay one run

# Rows of the point state; robot status and metric columns.
POS, VEL, VEL_TRUE, POS_LAST = range(4)
DONE, STEPS, UNSTABLE, GOAL = range(4)
COM_X, COM_X0, LAST_REWARD, REWARD_SUM = range(4)


@ti.func
def cross(u, v):
    return u[0] * v[1] - u[1] * v[0]


@ti.func
def negated(u):
    """-u, component by component: Taichi's LLVM code generator emits an integer negation for a
    whole float vector when it keeps vectors unscalarised (backend.use_backend). In that mode a
    comparison of whole vectors is wrong too (`v <= t` of an 8-vector read back as 1 in lane 0 and
    0 elsewhere, whatever v held; Taichi 1.7.4): compare component by component."""
    return ti.Vector([-u[0], -u[1]])


@ti.func
def rot90(u):
    return ti.Vector([-u[1], u[0]])


@ti.func
def squared_length(u):
    return u[0] * u[0] + u[1] * u[1]


@ti.func
def length(u):
    return ti.sqrt(squared_length(u))


@ti.func
def normalize(u):
    n = length(u)
    out = u
    if n > 0:
        out = u / n
    return out


@ti.func
def row(m: tmpl, i):
    return ti.Vector([m[i, 0], m[i, 1]])


@ti.func
def point(m: tmpl, i):
    """Point i of a flat per-point array (x0, y0, x1, y1, ...)."""
    return ti.Vector([m[2 * i], m[2 * i + 1]])


@ti.func
def set_point(m: tmpl, i, v):
    m[2 * i] = v[0]
    m[2 * i + 1] = v[1]


@ti.func
def coordinate(L: tmpl, k, listed: tmpl):
    """The k-th coordinate of the integrated points: 2 L[k // 2] + k % 2 where they are `listed`
    (L: the entry's Topology.points), k itself where every point is integrated."""
    j = k
    if ti.static(listed):
        j = 2 * L[k >> 1] + (k & 1)
    return j


@ti.func
def integrated_ranges(ranges: tmpl, L: tmpl, n_int):
    """The integrated points L[0] < ... < L[n_int - 1] as at most MAX_RANGES runs of consecutive
    indices (ranges[0] runs, run r from ranges[1 + 2r] to ranges[2 + 2r]), so that a thread-local
    entry's point loops run over contiguous coordinates, which vectorise. A run takes in gaps of up
    to RANGE_GAP points, and the last run whatever follows it: integrating a fixed point deeper in
    gives the bits of leaving it (mesh.integrated_points), so only the time differs. The first run
    starts at point 0 (a scene's robot, always integrated, comes first), which over_coordinates()
    takes in vector groups."""
    count = 0
    hi = 0
    for k in range(n_int):
        i = L[k]
        if count == 0 or (i - hi > RANGE_GAP and count < MAX_RANGES):
            ranges[1 + 2 * count] = ti.select(count == 0, 0, i)
            count += 1
        hi = i + 1
        ranges[2 * count] = hi
    ranges[0] = count


def ranged(ranges) -> bool:
    """Whether the point loops run over integrated_ranges() (a thread-local scene's `ranges`)."""
    return ranges is not None and ranges.n > 1


@ti.func
def range_count(ranges: tmpl):
    """How many runs of coordinates the point loops take (coordinate_span): integrated_ranges()'
    count in a thread-local scene (ranged), else one."""
    count = 1
    if ti.static(ranged(ranges)):
        count = ranges[0]
    return count


@ti.func
def coordinate_span(ranges: tmpl, r, n_int):
    """Run r's coordinates k_lo ... k_hi - 1 as coordinate() reads them: the r-th of
    integrated_ranges(), or (not ranged) all 2 n_int at once."""
    lo, hi = 0, 2 * n_int
    if ti.static(ranged(ranges)):
        lo, hi = 2 * ranges[1 + 2 * r], 2 * ranges[2 + 2 * r]
    return lo, hi


SCALAR = 0  # lanes() and the point loops' bodies: a scalar, not a vector of lanes


@ti.func
def lanes(A: tmpl, j, w: ti.template()):
    """A[j] ... A[j + w - 1] as one vector of w lanes; A[j] itself for w = SCALAR."""
    if ti.static(w == SCALAR):
        return A[j]
    else:
        v = ti.Vector.zero(float, w)
        for k in ti.static(range(w)):
            v[k] = A[j + k]
        return v


@ti.func
def set_lanes(A: tmpl, j, v, w: ti.template()):
    if ti.static(w == SCALAR):
        A[j] = v
    else:
        for k in ti.static(range(w)):
            A[j + k] = v[k]


@ti.func
def lane_indices(j, w: ti.template()):
    """j ... j + w - 1 (as lanes() reads them)."""
    if ti.static(w == SCALAR):
        return j
    else:
        return ti.Vector([j + k for k in ti.static(range(w))])


def point_width(listed) -> int:
    """Coordinates per group of the point loops (over_coordinates): on the CPU's contiguous
    thread-local arrays a vector of SPRING_LANES; elsewhere (listed points, GPUs) one."""
    return SPRING_LANES if not listed and spring_width() == SPRING_LANES else 1


@ti.func
def over_coordinates(ranges: tmpl, L: tmpl, n_int, listed: tmpl, body: ti.template(), args: ti.template()):
    """body(j, w, *args) on the integrated coordinates, w lanes from j (SCALAR: j alone). On the
    CPU's thread-local arrays the first run (from coordinate 0: the robot's points come first)
    goes in groups of point_width(), indexed from the loop's own counter so that LLVM sees their
    lanes contiguous (its vectoriser took the coordinate loop two at a time, with the RK4 stage's
    branches inside), and its last few coordinates as one-lane vectors, a loop LLVM leaves as it
    is (its vectorised form costs more for so few). The other runs of coordinate_span() go one
    scalar coordinate at a time, as LLVM vectorises them. The bodies are elementwise, so each lane
    computes what the scalar loop did."""
    r_from = 0
    if ti.static(point_width(listed) > 1):
        w = ti.static(point_width(listed))
        lo, hi = coordinate_span(ranges, 0, n_int)  # lo == 0 (integrated_ranges)
        for g in range(hi // w):
            body(g * w, w, *args)
        for k in range(hi // w * w, hi):
            body(k, 1, *args)
        r_from = 1
    if ti.static(ranged(ranges) or point_width(listed) == 1):  # else the first run was all
        for r in range(r_from, range_count(ranges)):
            k_lo, k_hi = coordinate_span(ranges, r, n_int)
            for k in range(k_lo, k_hi):
                body(coordinate(L, k, listed), SCALAR, *args)


@ti.func
def segments_intersect(a1, b1, a2, b2):
    d1 = b1 - a1
    d2 = b2 - a2
    w = a2 - a1
    det = d2[0] * d1[1] - d1[0] * d2[1]
    hit = False
    if ti.abs(det) >= 1e-4:
        t = (d2[0] * w[1] - d2[1] * w[0]) / det
        s = (d1[0] * w[1] - d1[1] * w[0]) / det
        hit = 0 <= t and t <= 1 and 0 <= s and s <= 1
    return hit


@ti.func
def inside(p, c: tmpl):
    """EvoGym's point-in-voxel test against corners c (rows TL, TR, BR, BL); boundary is inside."""
    tl = row(c, 0) - p
    tr = row(c, 1) - p
    br = row(c, 2) - p
    bl = row(c, 3) - p
    alpha = cross(tl, tr)
    beta = cross(tr, br)
    gamma = cross(br, tl)
    result = gamma * alpha >= 0 and gamma * beta >= 0
    if not result:
        result = gamma * cross(tl, bl) >= 0 and gamma * cross(bl, br) >= 0
    return result


@ti.func
def side_slots(flags: tmpl, s):
    """Corner slots (a, b) of side s in its stored orientation; the outward cycle is s -> s+1."""
    a = s
    e = (s + 1) % 4
    if flags[s] & 2:
        a, e = e, a
    return a, e


@ti.func
def ground_voxel(g):
    """Corners (TL, TR, BR, BL) and side flags of Walker-v0's terrain voxel g (world x = g)."""
    xl = ti.cast(g, float) * H
    xr = ti.cast(g + 1, float) * H
    top = 0 * H + 1 * H  # built as y0*h + rows*h - r*h with y0 = 0, rows = 1
    bottom = top - 1 * H
    c = ti.Matrix([[xl, top], [xr, top], [xr, bottom], [xl, bottom]])
    # Top and bottom are surface; only the track's ends have surface left/right sides.
    # An inner left side keeps its build orientation TL->BL, against the outward cycle.
    left = 2
    if g == 0:
        left = 1
    right = 0
    if g == GROUND_VOXELS - 1:
        right = 1
    return c, ti.Vector([1, right, 1, left])


@ti.func
def robot_voxel(v, P: tmpl, U: tmpl, VP: tmpl, VF: tmpl):
    c = ti.Matrix.zero(float, 4, 2)
    u = ti.Matrix.zero(float, 4, 2)
    ids = ti.Vector([0, 0, 0, 0])
    flags = ti.Vector([0, 0, 0, 0])
    for j in ti.static(range(4)):
        i = VP[v, j]
        ids[j] = i
        flags[j] = VF[v, j]
        c[j, 0], c[j, 1] = P[2 * i], P[2 * i + 1]
        u[j, 0], u[j, 1] = U[2 * i], U[2 * i + 1]
    return c, u, ids, flags


@ti.func
def add_contact(C: tmpl, i, f, times):
    if i >= 0:
        for _ in range(times):
            C[2 * i] += f[0]
            C[2 * i + 1] += f[1]


@ti.func
def penetrate(C: tmpl, times, mc: tmpl, mu: tmpl, mids: tmpl, mflags: tmpl, fc: tmpl, fu: tmpl,
              fids: tmpl, fflags: tmpl, f_lo, f_hi, shared):
    """R(M->F), its forces added `times` times: push M's corners that lie inside voxel F (box
    f_lo..f_hi) out through F's nearest surface side. Bit j of `shared` marks M's corner j as a
    corner of F too; EvoGym skips those.

    Ids < 0 mark terrain points: they take no force and have zero velocity."""
    for j in range(4):  # corners TL, TR, BR, BL
        p = row(mc, j)
        pid = mids[j]
        # Taichi's `and` evaluates both sides, so the cheap rejections are nested ifs: a shared
        # corner is skipped, and inside() can only hold within F's box or on F's TL-BR line
        # (gamma = 0).
        candidate = (shared >> j) & 1 == 0
        if candidate:
            candidate = f_lo[0] <= p[0] and p[0] <= f_hi[0] and f_lo[1] <= p[1] and p[1] <= f_hi[1]
            if not candidate:
                candidate = cross(row(fc, 2) - p, row(fc, 0) - p) == 0
        if candidate:
            candidate = inside(p, fc)
        if candidate:
            # The corner's two incident sides in M: side j starts at corner j, side j-1 ends there.
            s1a, s1b = side_slots(mflags, j)
            s2a, s2b = side_slots(mflags, (j + 3) % 4)
            e1a, e1b, e2a, e2b = row(mc, s1a), row(mc, s1b), row(mc, s2a), row(mc, s2b)
            best = -1
            best_dist = 0.0
            for s in range(4):  # F's sides: top, right, bottom, left
                if fflags[s] & 1:
                    sa, se = side_slots(fflags, s)
                    a, e = row(fc, sa), row(fc, se)
                    if segments_intersect(e1a, e1b, a, e) or segments_intersect(e2a, e2b, a, e):
                        ab = e - a
                        dist = 1000.0
                        n_ab = length(ab)
                        if n_ab >= 1e-6:
                            dist = ti.abs(cross(ab, p - a)) / n_ab
                        if best < 0 or dist < best_dist:
                            best = s
                            best_dist = dist
            if best >= 0:
                sa, se = side_slots(fflags, best)
                a, e = row(fc, sa), row(fc, se)
                ua, ue, up = row(fu, sa), row(fu, se), row(mu, j)
                n = normalize(rot90(e - a))
                normal = n * K_CONTACT * (CONTACT_OFFSET + best_dist)
                nh = normalize(n)
                damp_p = nh * (-1.0) * nh.dot(up) * CONTACT_DAMPING
                damp_a = nh * nh.dot(ua) * CONTACT_DAMPING
                damp_e = nh * nh.dot(ue) * CONTACT_DAMPING
                tau = rot90(nh)
                q = tau.dot(up)
                if q < 0:
                    q = -q
                    tau = negated(tau)
                n_len = length(normal)
                friction = tau * FRICTION_GAIN * (-1.0) * DYNAMIC_FRICTION * n_len * fmath.tanh(
                    q / (DYNAMIC_FRICTION * n_len))
                add_contact(C, pid, normal + damp_p, times)
                add_contact(C, fids[sa], negated(normal / 2 + damp_a / 2), times)
                add_contact(C, fids[se], negated(normal / 2 + damp_e / 2), times)
                add_contact(C, pid, friction, times)
                add_contact(C, fids[sa], negated(friction / 2), times)
                add_contact(C, fids[se], negated(friction / 2), times)


@ti.func
def pair_topology(x, y, VP: tmpl, VRC: tmpl):
    """What the topology says about voxels X and Y of one body: bits 0-3 X's corners that are Y's
    too, bits 4-7 Y's corners that are X's, FAR_PAIR when the two are not neighbours (touching
    them is the self-collision EvoGym counts, spec §4)."""
    bits = 0
    for j in ti.static(range(4)):
        for m in ti.static(range(4)):
            if VP[x, j] == VP[y, m]:
                bits |= (1 << j) | (1 << (4 + m))
    if ti.abs(VRC[x, 0] - VRC[y, 0]) > 1 or ti.abs(VRC[x, 1] - VRC[y, 1]) > 1:
        bits |= FAR_PAIR
    return bits


@ti.func
def surface_pairs(pair_bits: tmpl, surface: tmpl, n_surf, VP: tmpl, VRC: tmpl):
    """pair_topology() of every pair of surface voxels X < Y, in contacts()' order."""
    k = 0
    for ix in range(n_surf):
        for iy in range(ix + 1, n_surf):
            pair_bits[k] = pair_topology(surface[ix], surface[iy], VP, VRC)
            k += 1


@ti.func
def surface_boxes(P: tmpl, box: tmpl, surface: tmpl, first, last, VP: tmpl):
    """box[ix] = (x_lo, y_lo, x_hi, y_hi) of surface voxel surface[ix], for first <= ix < last."""
    for ix in range(first, last):
        v = surface[ix]
        lo = ti.Vector([1e30, 1e30])
        hi = ti.Vector([-1e30, -1e30])
        for j in ti.static(range(4)):
            p = point(P, VP[v, j])
            lo = ti.min(lo, p)
            hi = ti.max(hi, p)
        box[ix, 0], box[ix, 1], box[ix, 2], box[ix, 3] = lo[0], lo[1], hi[0], hi[1]


@ti.func
def chunk_boxes(box: tmpl, nv, first, last, n_surf):
    """The boxes of chunks first <= c < last of the surface list (CHUNK voxels each), in box rows nv + c."""
    for c in range(first, last):
        lo = ti.Vector([1e30, 1e30])
        hi = ti.Vector([-1e30, -1e30])
        for iy in range(c * CHUNK, ti.min(c * CHUNK + CHUNK, n_surf)):
            lo = ti.min(lo, ti.Vector([box[iy, 0], box[iy, 1]]))
            hi = ti.max(hi, ti.Vector([box[iy, 2], box[iy, 3]]))
        box[nv + c, 0], box[nv + c, 1], box[nv + c, 2], box[nv + c, 3] = lo[0], lo[1], hi[0], hi[1]


@ti.func
def pinned_boxes(P: tmpl, box: tmpl, surface: tmpl, n_move, n_surf, nv, VP: tmpl):
    """The boxes of the pinned surface voxels (after the first n_move) and of the chunks that hold
    only them, once per call: their corners are fixed points, which nothing moves (no world has a
    rigid voxel on a fixed point, whose ±3 % projection would: test_worlds.py), so these are the
    values every substep computed."""
    surface_boxes(P, box, surface, n_move, n_surf, VP)
    chunk_boxes(box, nv, (n_move + CHUNK - 1) // CHUNK, (n_surf + CHUNK - 1) // CHUNK, n_surf)


@ti.func
def terrain_top(walker: tmpl, ter_geom: tmpl):
    """The highest top (box y_hi) of the task's terrain voxels, once per call: a box whose bottom
    lies above it meets none of them (terrain_range)."""
    top = -1e30
    if ti.static(not walker):
        for t in range(ter_geom.shape[0]):
            top = ti.max(top, ter_geom[t, 11])
    return top


@ti.func
def terrain_range(x_lo, x_hi, walker: tmpl, ter_cells: tmpl, ter_top):
    """The terrain voxels that can touch the box x_lo..x_hi: a conservative index range, which
    contacts() then tests box by box. Returns g_lo (first column), r_lo (first row), n_rows and
    the count of candidates (0 where the cells' prefix sums show no terrain voxel in the range,
    and without any cell arithmetic where the box's bottom lies above ter_top, terrain_top():
    most of a robot's voxels, and most loose blocks, are above every terrain voxel, and the box
    test that the scan would make, y_lo <= top, fails for all of them).

    Index ranges are clamped as floats before the cast to integers: a box that has run off to
    huge, infinite or NaN coordinates then gives an empty range, not an integer overflow (a range
    of 2^31 voxels) or reads outside the terrain tables."""
    g_lo = 0
    n_terrain = 0
    r_lo = 0
    n_rows = 0
    if ti.static(walker):
        track = ti.min(ti.max(ti.Vector([x_lo[0], x_hi[0]]) / H, -2.0), GROUND_VOXELS + 2.0)
        g_lo = ti.max(ti.cast(ti.floor(track[0]), ti.i32) - 1, 0)
        g_hi = ti.min(ti.cast(ti.floor(track[1]), ti.i32) + 1, GROUND_VOXELS - 1)
        if x_lo[1] <= H:
            n_terrain = ti.max(g_hi - g_lo + 1, 0)
    elif x_lo[1] <= ter_top:
        # Cell (r, c) spans [c h, (c + 1) h] x [r h, (r + 1) h] up to round-off, so only cells
        # with x_lo / h - 1 <= c <= x_hi / h can touch the box; CELL_SLACK covers the round-off.
        grid = ti.Vector([ter_cells.shape[2] + 2.0, ter_cells.shape[1] + 2.0])
        lo = ti.min(ti.max(x_lo / H - (1.0 + CELL_SLACK), -2.0), grid)
        hi = ti.min(ti.max(x_hi / H + CELL_SLACK, -2.0), grid)
        g_lo = ti.max(ti.cast(ti.ceil(lo[0]), ti.i32), 0)
        g_hi = ti.min(ti.cast(ti.floor(hi[0]), ti.i32), ter_cells.shape[2] - 2)
        r_lo = ti.max(ti.cast(ti.ceil(lo[1]), ti.i32), 0)
        r_hi = ti.min(ti.cast(ti.floor(hi[1]), ti.i32), ter_cells.shape[1] - 2)
        n_rows = ti.max(r_hi - r_lo + 1, 0)
        n_terrain = ti.max(g_hi - g_lo + 1, 0) * n_rows
        if n_terrain > 0:  # most voxels have no terrain voxel in those cells: skip the scan
            found = (ter_cells[1, r_hi + 1, g_hi + 1] - ter_cells[1, r_lo, g_hi + 1]
                     - ter_cells[1, r_hi + 1, g_lo] + ter_cells[1, r_lo, g_lo])
            if found == 0:
                n_terrain = 0
    return g_lo, r_lo, n_rows, n_terrain


@ti.func
def box_meets(box: tmpl, r, x_lo, x_hi):
    """Box row r meets x_lo..x_hi (every comparison evaluated: Taichi's `and` does not short-circuit)."""
    return box[r, 0] <= x_hi[0] and x_lo[0] <= box[r, 2] and box[r, 1] <= x_hi[1] and x_lo[1] <= box[r, 3]


@ti.func
def chunk_candidates(box: tmpl, cand: tmpl, base, ix, n_surf, nv, x_lo, x_hi):
    """A scene's broad phase for surface voxel ix: the surface voxels iy > ix whose boxes meet
    x_lo..x_hi, into `cand` from `base` in index order (so forces add up in the same order as over every iy),
    skipping whole each chunk whose box misses (box rows nv + c); the chunk that holds ix + 1 is
    tested voxel by voxel unless ix + 1 begins it. Chunk by chunk with shifts (indices are never
    negative, where Taichi's // and % pay for floor semantics), each voxel's hit appended without a
    branch. Returns their count."""
    n_cand = 0
    first = ix + 1
    for c in range(first >> CHUNK_BITS, (n_surf + CHUNK - 1) >> CHUNK_BITS):
        start = c << CHUNK_BITS
        lo = ti.max(start, first)
        if lo > start or box_meets(box, nv + c, x_lo, x_hi):
            for iy in range(lo, ti.min(start + CHUNK, n_surf)):
                cand[base + n_cand] = iy
                n_cand += ti.select(box_meets(box, iy, x_lo, x_hi), 1, 0)
    return n_cand


@ti.func
def list_room(cand: tmpl, starts: tmpl):
    """Where a thread-local entry's pair lists end in `cand` and a voxel's own scan begins: the
    last max_voxels slots hold the scan (starts: max_voxels + 2)."""
    return ti.static(cand.n - (starts.n - 2))


@ti.func
def built_row(box: tmpl, starts: tmpl, ix):
    """The row of `box` that keeps movable surface voxel ix's box as it was when the pair lists were
    built: the last max_voxels rows of a thread-local entry's box array (starts: max_voxels + 2)."""
    return ti.static(box.n - (starts.n - 2)) + ix


@ti.func
def lists_hold(box: tmpl, starts: tmpl, n_move):
    """The pair lists are built and no movable box has moved by more than PAIR_MARGIN / 4 on any
    side since (a NaN counts as moved)."""
    moved = 0
    if starts[0] == 1:
        for ix in range(n_move):
            r = built_row(box, starts, ix)
            for k in ti.static(range(4)):
                moved |= ti.select(ti.abs(box[ix, k] - box[r, k]) <= PAIR_MARGIN / 4, 0, 1)
    return starts[0] == 1 and moved == 0


@ti.func
def pair_code(x, y, VP: tmpl, VRC: tmpl, VB: tmpl):
    """What a pair of surface voxels X, Y needs in the contact pass, found once per pair list (on
    the spot for a scan's candidates): 1 | 2 if both are of one body | pair_topology() << 2
    (FAR_PAIR cleared outside the robot)."""
    code = 1
    if VB[x] == VB[y]:
        bits = pair_topology(x, y, VP, VRC)
        if VB[x] != 0:
            bits &= ~FAR_PAIR
        code |= 2 | (bits << 2)
    return code


@ti.func
def build_pair_lists(box: tmpl, cand: tmpl, starts: tmpl, n_move, n_surf, nv, surface: tmpl, VP: tmpl, VRC: tmpl,
                     VB: tmpl):
    """Each movable surface voxel X's candidates for the substeps to come: the voxels Y > X whose
    boxes meet X's widened by PAIR_MARGIN, in index order, list after list in `cand` (X's from
    starts[1 + ix] to starts[2 + ix]), and every movable box as it is now in its built row. While
    no movable box moves by more than PAIR_MARGIN / 4 on a side (lists_hold), two boxes that meet
    were within PAIR_MARGIN / 2 of each other when listed, so every meeting pair is in its list,
    and the contact pass tests each listed pair's boxes as they are: the same pairs in the same
    order as a scan in every substep, so the same bits. Each listed candidate carries its
    pair_code() (above its index, PAIR_CODE_SHIFT), which the contact pass would otherwise find for
    every touching pair in every substep. Lists that would outgrow the room
    (PAIR_SLOTS per voxel) are not built (starts[0] = 2), and every substep of the call scans.
    Reads the chunks' boxes of this substep (scene_broad_phase)."""
    room = list_room(cand, starts)
    widen = ti.Vector([PAIR_MARGIN, PAIR_MARGIN])
    total = 0
    state = 1
    for ix in range(n_move):
        starts[1 + ix] = total
        r = built_row(box, starts, ix)
        for k in ti.static(range(4)):
            box[r, k] = box[ix, k]
        if state == 1:
            if total + n_surf - ix - 1 > room:
                state = 2
            else:
                x_lo = ti.Vector([box[ix, 0], box[ix, 1]]) - widen
                x_hi = ti.Vector([box[ix, 2], box[ix, 3]]) + widen
                found = chunk_candidates(box, cand, total, ix, n_surf, nv, x_lo, x_hi)
                x = surface[ix]
                for k in range(total, total + found):
                    cand[k] |= pair_code(x, surface[cand[k]], VP, VRC, VB) << PAIR_CODE_SHIFT
                total += found
    starts[1 + n_move] = total
    starts[0] = state


@ti.func
def scene_broad_phase(box: tmpl, cand: tmpl, starts: tmpl, n_move, n_surf, nv, listed: tmpl, surface: tmpl,
                      VP: tmpl, VRC: tmpl, VB: tmpl):
    """A scene's broad phase at the start of a substep's contact pass: with `listed` (thread-local
    entries) the pair lists, rebuilt when they no longer hold; otherwise, or where they outgrew
    their room, the movable chunks' boxes for a scan per voxel (scene_candidates)."""
    rebuild = False
    scans = True
    if ti.static(listed):
        rebuild = starts[0] != 2 and not lists_hold(box, starts, n_move)
        scans = rebuild or starts[0] == 2
    if scans:
        chunk_boxes(box, nv, 0, (n_move + CHUNK - 1) // CHUNK, n_surf)
    if ti.static(listed):
        if rebuild:
            build_pair_lists(box, cand, starts, n_move, n_surf, nv, surface, VP, VRC, VB)


@ti.func
def scene_candidates(box: tmpl, cand: tmpl, starts: tmpl, ix, n_surf, nv, x_lo, x_hi, listed: tmpl):
    """Where surface voxel ix's candidates lie in `cand`, and how many: its pair list, or a scan
    of the chunks (chunk_candidates) into the room after the lists."""
    first = 0
    count = 0
    if ti.static(listed):
        if starts[0] == 1:
            first = starts[1 + ix]
            count = starts[2 + ix] - first
        else:
            first = list_room(cand, starts)
            count = chunk_candidates(box, cand, first, ix, n_surf, nv, x_lo, x_hi)
    else:
        count = chunk_candidates(box, cand, 0, ix, n_surf, nv, x_lo, x_hi)
    return first, count


@ti.func
def contacts(P: tmpl, U: tmpl, C: tmpl, box: tmpl, surface: tmpl, n_surf, n_move, n, nv, VP: tmpl, VF: tmpl,
             VRC: tmpl, VB: tmpl, pair_bits: tmpl, cand: tmpl, starts: tmpl, walker: tmpl, scene: tmpl,
             listed: tmpl, ter_geom: tmpl, ter_flags: tmpl, ter_cells: tmpl, ter_top, x_from, x_to, zero):
    """Contact forces C from P and vel_true U; returns the instability count (spec §3.6, §4).
    Surface voxels X = x_from ... x_to - 1 of the n_move movable ones, C zeroed first where `zero`
    (all of them at once on the CPU; a few launches' shares on Vulkan, advance_entry's `parts`).

    As in EvoGym, a touching pair of robot surface voxels contributes R(X->Y) and R(Y->X) twice
    (EvoGym visits both ordered pairs; here X < Y computes each once and adds it twice), and a
    touching robot-terrain pair once each way. Only the summation order differs from EvoGym's tree
    traversal (spec §4), which matters at the level of round-off. `box` row ix is the bounding box
    (x_lo, y_lo, x_hi, y_hi) of surface voxel `surface[ix]`; `pair_bits` describes every pair of
    surface voxels (see surface_pairs).

    The terrain is Walker-v0's ground row, computed in place, when `walker` is set; otherwise the
    task's surface terrain voxels (worlds.TerrainArrays), found through their cell grid: the cells
    around X's box, column by column, each row bottom to top (on a one-row ground the same pairs
    in the same order as Walker-v0's).

    With `scene` set the entry holds several bodies (VB: each voxel's body). A touching pair within
    one body counts twice, as the robot's own pairs do (its shared corners, pair_code(), found when
    its pair list is built, or on the spot where the candidates come from a scan; pair_bits is not
    used); a pair of two bodies once each way, as a body and the terrain; only the
    robot's own pairs count for the instability check. The first `n_move` surface voxels have a
    corner that can move; the others are pinned by fixed voxels (all four corners fixed), and a
    pair of two pinned voxels moves nothing, so X runs over the first n_move only. A scene's broad
    phase: the surface list is cut into chunks of CHUNK consecutive voxels (a body's voxels are
    stored row by row, so a chunk is a compact strip), each chunk's box is kept in `box` rows nv
    ..., and a chunk whose box misses X's is skipped whole; the pairs found are visited in the same
    order as without it, so the forces are the same bits. With `listed` the scan runs only when
    the pair lists kept from an earlier substep no longer hold (build_pair_lists).
    """
    if zero:
        for j in range(2 * n):
            C[j] = 0.0
    surface_boxes(P, box, surface, 0, n_move, VP)  # the pinned voxels' boxes never change (pinned_boxes)
    if ti.static(scene):
        scene_broad_phase(box, cand, starts, n_move, n_surf, nv, listed, surface, VP, VRC, VB)
    overlaps = 0
    k = 0  # pair index, in the loops' order (outside a scene, where X runs over them all)
    for ix in range(x_from, x_to):
        x = surface[ix]
        xc, xu, xids, xflags = robot_voxel(x, P, U, VP, VF)
        yc = ti.Matrix.zero(float, 4, 2)
        yu = ti.Matrix.zero(float, 4, 2)
        yids = ti.Vector([-1, -1, -1, -1])
        yflags = ti.Vector([0, 0, 0, 0])
        x_lo = ti.Vector([box[ix, 0], box[ix, 1]])
        x_hi = ti.Vector([box[ix, 2], box[ix, 3]])
        g_lo, r_lo, n_rows, n_terrain = terrain_range(x_lo, x_hi, walker, ter_cells, ter_top)
        # Robot pairs once (X < Y), then terrain; one loop keeps one inlined copy of penetrate().
        # In a scene the pairs are the candidates Y > X whose boxes meet X's (chunk_candidates).
        first_it = ix + 1
        end_it = n_surf + n_terrain
        c_from, n_cand = 0, 0
        if ti.static(scene):
            c_from, n_cand = scene_candidates(box, cand, starts, ix, n_surf, nv, x_lo, x_hi, listed)
            first_it = 0
            end_it = n_cand + n_terrain
        for it in range(first_it, end_it):
            iy = it
            code = 0  # a listed pair's pair_code(); 0: found here
            if ti.static(scene):
                iy = n_surf + it - n_cand
                if it < n_cand:
                    listed_y = cand[c_from + it]
                    iy = listed_y & PAIR_INDEX_MASK
                    code = listed_y >> PAIR_CODE_SHIFT
            touching = False
            times = 1
            shared_x = 0
            shared_y = 0
            y_lo = ti.Vector([0.0, 0.0])
            y_hi = ti.Vector([H, H])
            if iy < n_surf:
                if box_meets(box, iy, x_lo, x_hi):
                    touching = True
                    bits = 0
                    if ti.static(scene):
                        if code == 0:
                            code = pair_code(x, surface[iy], VP, VRC, VB)
                        if code & 2:
                            times = 2
                            bits = code >> 2
                    else:
                        times = 2  # EvoGym visits both (X, Y) and (Y, X); each runs R both ways
                        bits = pair_bits[k]
                    shared_x, shared_y = bits & 15, (bits >> 4) & 15
                    if bits & FAR_PAIR:
                        overlaps += 2  # the check counts ordered pairs
                    y_lo = ti.Vector([box[iy, 0], box[iy, 1]])
                    y_hi = ti.Vector([box[iy, 2], box[iy, 3]])
                    yc, yu, yids, yflags = robot_voxel(surface[iy], P, U, VP, VF)
                k += 1
            elif ti.static(walker):
                g = g_lo + iy - n_surf
                if (ti.cast(g, float) * H <= x_hi[0] and x_lo[0] <= ti.cast(g + 1, float) * H
                        and 0.0 <= x_hi[1] and x_lo[1] <= H):
                    touching = True
                    yc, yflags = ground_voxel(g)
                    yu = ti.Matrix.zero(float, 4, 2)
                    yids = ti.Vector([-1, -1, -1, -1])
                    y_lo = ti.Vector([yc[0, 0], yc[2, 1]])
                    y_hi = ti.Vector([yc[1, 0], yc[0, 1]])
            else:
                cell = iy - n_surf
                t = ter_cells[0, r_lo + cell % n_rows, g_lo + cell // n_rows]
                if t >= 0:
                    y_lo = ti.Vector([ter_geom[t, 8], ter_geom[t, 9]])
                    y_hi = ti.Vector([ter_geom[t, 10], ter_geom[t, 11]])
                    if y_lo[0] <= x_hi[0] and x_lo[0] <= y_hi[0] and y_lo[1] <= x_hi[1] and x_lo[1] <= y_hi[1]:
                        touching = True
                        for j in ti.static(range(4)):
                            yc[j, 0], yc[j, 1] = ter_geom[t, 2 * j], ter_geom[t, 2 * j + 1]
                            yflags[j] = ter_flags[t, j]
                        yu = ti.Matrix.zero(float, 4, 2)
                        yids = ti.Vector([-1, -1, -1, -1])
            if touching:
                penetrate(C, times, xc, xu, xids, xflags, yc, yu, yids, yflags, y_lo, y_hi, shared_x)
                penetrate(C, times, yc, yu, yids, yflags, xc, xu, xids, xflags, x_lo, x_hi, shared_y)
    return overlaps


SPRING_GROUP = 4  # edges per group of a spilled entry's scatters (and its springs off the CPU)
SPRING_LANES = 8  # edges per group of the springs on the CPU: one AVX-512 vector of float64


def spring_width():
    """Edges per group of spring_groups(): on the CPU, where Taichi keeps vectors whole
    (backend.use_backend), a group's square roots and divisions are one vector instruction each."""
    return SPRING_LANES if impl.current_cfg().arch in (ti.x64, ti.arm64) else SPRING_GROUP


@ti.func
def rest_towards(d, goal):
    """A rest length moved from the edge's length d towards its actuator goal (spec §3.3)."""
    return d + (goal - d) * REST_CONVERGENCE


@ti.func
def spring_scale(d, rest, k):
    """The spring force along an edge of length d, per unit of the edge vector."""
    return (d - rest) * k / d


@ti.func
def spring_groups(SP: tmpl, SX: tmpl, SY: tmpl, ne, EA: tmpl, EB: tmpl, EK: tmpl, rest: tmpl, goal: tmpl, first,
                  width: ti.template(), F: tmpl, fused: ti.template()):
    """stage_forces' spring loop, `width` edges at a time: every read of a group, then its
    arithmetic as vector operations, then its writes. On the CPU a group's square roots and
    divisions are packed (a scalar loop is bound by them: a square root and a division per edge
    and stage, which bit-identity keeps); on global rows LLVM can moreover not tell a write from
    the rows it reads, and per edge it reloaded every row's address and shape after each write.
    Lane by lane the arithmetic is the scalar loop's. With `fused` each group's forces are also
    added to their first ends' F, lane by lane in edge order (stage_forces' first scatter).
    Returns the first edge not done (the rest: stage_forces' own loop)."""
    groups = ne // width
    for g in range(groups):
        e0 = g * width
        ux = ti.Vector.zero(float, width)
        uy = ti.Vector.zero(float, width)
        ia = ti.Vector.zero(ti.i32, width)
        gl = ti.Vector.zero(float, width)
        rs = ti.Vector.zero(float, width)
        ks = ti.Vector.zero(float, width)
        for k in ti.static(range(width)):
            ia[k] = EA[e0 + k]
            ib = EB[e0 + k]
            ux[k] = SP[2 * ia[k]] - SP[2 * ib]
            uy[k] = SP[2 * ia[k] + 1] - SP[2 * ib + 1]
            gl[k] = goal[e0 + k]
            rs[k] = rest[e0 + k]
            ks[k] = EK[e0 + k]
        d = ti.sqrt(ux * ux + uy * uy)
        r = ti.select(first, rest_towards(d, gl), rs)
        s = spring_scale(d, r, ks)
        fx = s * ux
        fy = s * uy
        for k in ti.static(range(width)):
            rest[e0 + k] = r[k]
            SX[e0 + k] = fx[k]
            SY[e0 + k] = fy[k]
        if ti.static(fused):
            for k in ti.static(range(width)):
                F[2 * ia[k]] += -fx[k]
                F[2 * ia[k] + 1] += -fy[k]
    return groups * width


@ti.func
def scatter_groups(F: tmpl, SX: tmpl, SY: tmpl, ne, E: tmpl, sign: ti.template()):
    """stage_forces' scatter of one end's spring forces (sign -1: first ends, 1: second ends) on
    global rows, SPRING_GROUP edges at a time: a group's indices and forces are read before its
    additions, which keep their order. Returns the first edge not done."""
    groups = ne // SPRING_GROUP
    for g in range(groups):
        e0 = g * SPRING_GROUP
        i = ti.Vector.zero(ti.i32, SPRING_GROUP)
        fx = ti.Vector.zero(float, SPRING_GROUP)
        fy = ti.Vector.zero(float, SPRING_GROUP)
        for k in ti.static(range(SPRING_GROUP)):
            i[k] = E[e0 + k]
            fx[k] = SX[e0 + k]
            fy[k] = SY[e0 + k]
        for k in ti.static(range(SPRING_GROUP)):
            if ti.static(sign < 0):
                F[2 * i[k]] += -fx[k]
                F[2 * i[k] + 1] += -fy[k]
            else:
                F[2 * i[k]] += fx[k]
                F[2 * i[k] + 1] += fy[k]
    return groups * SPRING_GROUP


@ti.func
def force_sum(j, w: ti.template(), F: tmpl, SV: tmpl, C: tmpl):
    """F of coordinates j ... j + w - 1: springs, drag, gravity on the y coordinates, contacts."""
    f = lanes(F, j, w) + lanes(SV, j, w) * (-DRAG)
    odd = lane_indices(j, w) & 1  # (j % 2 pays for floor semantics)
    f = ti.select(odd == 1, f + 1.0 * (-GRAVITY), f)
    set_lanes(F, j, f + lanes(C, j, w), w)


@ti.func
def stage_forces(SP: tmpl, SV: tmpl, F: tmpl, C: tmpl, SX: tmpl, SY: tmpl, n, ne, EA: tmpl, EB: tmpl,
                 EK: tmpl, rest: tmpl, goal: tmpl, first, L: tmpl, n_int, listed: tmpl, ranges: tmpl):
    """F(stage P, stage V) in EvoGym's order: springs (every edge's first end, then every
    edge's second end), drag, gravity, contacts, the y<0 plane.

    The spring loop writes its x and y parts to separate arrays (SX, SY); on the CPU, and on the
    global rows of a spilled entry (`listed`), spring_groups() does the edges a vector at a time
    and the loop below the last few. On thread-local arrays the loop also adds each spring's force
    to its first end (the first scatter, in edge order), which saves that
    scatter's reads; the second ends' scatter follows. On global rows both scatters follow the
    loop (scatter_groups(), reads before writes). In the first RK4 stage the stage
    positions are the substep's positions, so the same edge lengths also move the rest lengths
    towards the actuator goals (spec §3.3) before the springs use them. F is complete for the
    n_int integrated points (coordinate()); the others' is never read."""
    fused = ti.static(not listed)  # the first scatter in the spring loop
    for j in range(2 * n):
        F[j] = 0.0
    e_from = 0
    if ti.static(listed or spring_width() == SPRING_LANES):
        e_from = spring_groups(SP, SX, SY, ne, EA, EB, EK, rest, goal, first, ti.static(spring_width()), F, fused)
    for e in range(e_from, ne):
        u = point(SP, EA[e]) - point(SP, EB[e])
        d = length(u)
        if first:
            rest[e] = rest_towards(d, goal[e])
        su = spring_scale(d, rest[e], EK[e]) * u
        SX[e] = su[0]
        SY[e] = su[1]
        if ti.static(fused):
            F[2 * EA[e]] += -su[0]
            F[2 * EA[e] + 1] += -su[1]
    if ti.static(not fused):
        e_from = scatter_groups(F, SX, SY, ne, EA, -1.0)
        for e in range(e_from, ne):
            ia = EA[e]
            F[2 * ia] += -SX[e]
            F[2 * ia + 1] += -SY[e]
    e_from = 0
    if ti.static(listed):
        e_from = scatter_groups(F, SX, SY, ne, EB, 1.0)
    for e in range(e_from, ne):
        ib = EB[e]
        F[2 * ib] += SX[e]
        F[2 * ib + 1] += SY[e]
    over_coordinates(ranges, L, n_int, listed, force_sum, (F, SV, C))
    for r in range(range_count(ranges)):
        k_lo, k_hi = coordinate_span(ranges, r, n_int)
        for k in range(k_lo // 2, k_hi // 2):  # the y < 0 plane beyond the track (its tanh would stop the loop above vectorising)
            i = k
            if ti.static(listed):
                i = L[k]
            if SP[2 * i + 1] < 0:
                normal = SP[2 * i + 1] * (-K_GROUND_PLANE)
                F[2 * i + 1] += normal
                F[2 * i] += -2.0 * (normal * fmath.tanh((SV[2 * i] * normal) * 0.2))


@ti.func
def limit_correction(P: tmpl, ia, ib, l0, lo: ti.template(), hi: ti.template(), strict: ti.template()):
    """Half the move that brings edge ia-ib back to lo..hi times its build length l0; EvoGym tests
    the +-25 % limit strictly and the rigid +-3 % limit inclusively."""
    u = point(P, ia) - point(P, ib)
    d = length(u)
    r = d / l0
    c = ti.Vector([0.0, 0.0])
    if (r > hi) if ti.static(strict) else (r >= hi):
        c = u * ((d - hi * l0) / (d * 2.0))
    elif (r < lo) if ti.static(strict) else (r <= lo):
        c = u * ((d - lo * l0) / (d * 2.0))
    return c


@ti.func
def limit_candidate_groups(P: tmpl, hits: tmpl, ne, EA: tmpl, EB: tmpl, lo2: tmpl, hi2: tmpl):
    """edge_limits' squared-length test SPRING_LANES edges at a time on the CPU, as vector
    operations (the edge-by-edge loop branched on every test); a group lists its edges that
    may be out in edge order, and most groups have none. Returns the first edge not done and
    the count listed."""
    w = ti.static(SPRING_LANES)
    n_hits = 0
    for g in range(ne // w):
        e0 = g * w
        ux = ti.Vector.zero(float, w)
        uy = ti.Vector.zero(float, w)
        for k in ti.static(range(w)):
            ia, ib = EA[e0 + k], EB[e0 + k]
            ux[k] = P[2 * ia] - P[2 * ib]
            uy[k] = P[2 * ia + 1] - P[2 * ib + 1]
        q = ux * ux + uy * uy
        out = ti.select((q > lanes(hi2, e0, w)) | (q < lanes(lo2, e0, w)), 1, 0)
        if out.sum() > 0:
            for k in ti.static(range(w)):
                hits[n_hits] = e0 + k
                n_hits += out[k]
    return ne // w * w, n_hits


@ti.func
def edge_limits(P: tmpl, CX: tmpl, CY: tmpl, hits: tmpl, ne, EA: tmpl, EB: tmpl, EL0: tmpl, lo2: tmpl,
                hi2: tmpl, rigid: tmpl, n_rigid, scene: tmpl, FX: tmpl):
    """Position projection (spec §3.5): +-25 % on all edges (Jacobi), then +-3 % on the rigid
    voxels' sides (Gauss-Seidel, voxel by voxel, sides top, right, bottom, left).

    Only a few edges per robot are at their +-25 % limit at a time. The others' corrections are
    exactly zero, and adding a zero leaves a position as it is (x + 0.0 differs from x only for
    x = -0.0, and no position is -0.0: a sum is -0.0 only if both its terms are). So a test of
    the squared length against bounds widened by LIMIT_MARGIN, far beyond the test's round-off in
    either precision (lo2, hi2), lists the edges that may be out, in edge order, and only those
    pay the square root and divisions and move their points. The rigid sides take the same test
    one by one, in their order (a side's test sees the moves of the sides before it): a world of
    rigid blocks (Traverser-v0: 620 sides) no longer pays a chain of dependent square roots and
    divisions for sides that stay inside +-3 %. In a `scene`, the +-25 % correction leaves fixed
    points (FX) where they are, as EvoGym's does."""
    n_hits = 0
    e_from = 0
    if ti.static(spring_width() == SPRING_LANES):
        e_from, n_hits = limit_candidate_groups(P, hits, ne, EA, EB, lo2, hi2)
    for e in range(e_from, ne):
        q = squared_length(point(P, EA[e]) - point(P, EB[e]))
        hits[n_hits] = e
        n_hits += ti.select(q > hi2[e] or q < lo2[e], 1, 0)
    for k in range(n_hits):
        e = hits[k]
        c = limit_correction(P, EA[e], EB[e], EL0[e], 0.75, 1.25, True)
        CX[k] = c[0]
        CY[k] = c[1]
    for k in range(n_hits):
        ia = EA[hits[k]]
        if ti.static(scene):
            P[2 * ia] -= ti.select(FX[2 * ia] == 1, 0.0, CX[k] * 0.8)
            P[2 * ia + 1] -= ti.select(FX[2 * ia] == 1, 0.0, CY[k] * 0.8)
        else:
            P[2 * ia] -= CX[k] * 0.8
            P[2 * ia + 1] -= CY[k] * 0.8
    for k in range(n_hits):
        ib = EB[hits[k]]
        if ti.static(scene):
            P[2 * ib] += ti.select(FX[2 * ib] == 1, 0.0, CX[k] * 0.8)
            P[2 * ib + 1] += ti.select(FX[2 * ib] == 1, 0.0, CY[k] * 0.8)
        else:
            P[2 * ib] += CX[k] * 0.8
            P[2 * ib + 1] += CY[k] * 0.8
    for j in range(n_rigid):
        e = rigid[j]
        ia, ib = EA[e], EB[e]
        l0 = EL0[e]
        q = squared_length(point(P, ia) - point(P, ib))
        if q > l0 * l0 * (1.03 * 1.03 * (1.0 - LIMIT_MARGIN)) or q < l0 * l0 * (0.97 * 0.97 * (1.0 + LIMIT_MARGIN)):
            c = limit_correction(P, ia, ib, l0, 0.97, 1.03, False)
            set_point(P, ia, point(P, ia) - c * 0.5)
            set_point(P, ib, point(P, ib) + c * 0.5)


@ti.func
def pinned(v, VP: tmpl, FX: tmpl):
    """Voxel v has all four corners fixed (always False outside a scene: FX is all zero)."""
    return FX[2 * VP[v, 0]] & FX[2 * VP[v, 1]] & FX[2 * VP[v, 2]] & FX[2 * VP[v, 3]] == 1


@ti.func
def com_x(P: tmpl, n):
    total = 0.0
    for i in range(n):
        total += P[2 * i]
    return total / n


class EntryView:
    """Entry b's part of a global batch array, subscripted the way advance_entry() subscripts its
    thread-local arrays. A compile-time object: each subscript becomes the global access
    `array[*lead, *index (its last shifted by shift), *tail]`, so the same physics functions run on
    registers or on global memory."""

    def __init__(self, array, lead: tuple, tail: tuple = (), shift: int = 0):
        self.array, self.lead, self.tail, self.shift = array, lead, tail, shift

    def __getitem__(self, index):
        index = index if isinstance(index, tuple) else (index,)
        if self.shift:
            index = index[:-1] + (index[-1] + self.shift,)
        return impl.subscript(None, self.array, *self.lead, *index, *self.tail)


class FlatView:
    """A row of a flat global scratch array from `start` (row-major rows of `stride` for 2-D
    subscripts), subscripted as the thread-local arrays are: one add per access, where a 3-D
    ndarray subscript multiplies by the array's runtime shape."""

    def __init__(self, array, start, stride: int = 0):
        self.array, self.start, self.stride = array, start, stride

    def __getitem__(self, index):
        if isinstance(index, tuple):
            index = index[0] * self.stride + index[1]
        return impl.subscript(None, self.array, self.start + index)


# Rows of advance()'s flat scratch arrays (spilled entries), each entry's rows after one another:
# reals of max(2 NP, NE) entries, ints of max(4 NV, 2 NP, NE), box rows of 4 per voxel and chunk.
SPILL_REALS = ("LO2", "HI2", "P", "V", "U", "Q", "P0", "V0", "SP", "SV", "AP", "AV", "F", "C", "goal", "rest",
               "EX", "EY")
SPILL_INTS = ("rigid", "surface", "hits", "FX", "pair_bits", "cand", "carry")


def spilled_arrays(b, edges, voxels, edge_params, reals, real_row, ints, int_row, box, box_row):
    """advance_entry()'s arrays for entry b in global memory: the topology read where it lies, the
    working state in the entry's scratch rows (row lengths real_row, int_row, box_row)."""
    scratch = {name: FlatView(reals, (b * len(SPILL_REALS) + r) * real_row) for r, name in enumerate(SPILL_REALS)}
    scratch.update({name: FlatView(ints, (b * len(SPILL_INTS) + r) * int_row) for r, name in enumerate(SPILL_INTS)})
    topology = (EntryView(edges, (b,), (0,)), EntryView(edges, (b,), (1,)), EntryView(edge_params, (b,), (0,)),
                EntryView(edge_params, (b,), (1,)), EntryView(voxels, (b,), shift=VOX_POINTS),
                EntryView(voxels, (b,), shift=VOX_FLAGS), EntryView(voxels, (b,), shift=VOX_INFO),
                EntryView(voxels, (b,), (VOX_BODY,)))
    return topology + tuple(scratch[name] for name in LOCAL_ORDER) + (
        FlatView(box, b * box_row, 4), scratch["carry"], None)  # starts: unused (not listed); every point in L


# advance_entry()'s working arrays after the topology (EA, EB, EK, EL0, VP, VF, VRC, VB).
LOCAL_ORDER = ("rigid", "surface", "LO2", "HI2", "hits", "FX", "pair_bits", "cand", "carry", "P", "V", "U", "Q", "P0",
               "V0", "SP", "SV", "AP", "AV", "F", "C", "goal", "rest", "EX", "EY")


@ti.kernel
def advance(n_steps: ti.i32, first: ti.i32, parts: ti.template(), part: ti.i32, substeps: ti.template(),
            spread: ti.template(), serial: ti.template(),
            threads: ti.template(), max_points: ti.template(), max_edges: ti.template(), max_voxels: ti.template(),
            walker: ti.template(), scene: ti.template(), spilled: ti.template(), actions: arr, state: arr,
            status: arr, metrics: arr, counts: arr, edges: arr, edge_params: arr, voxels: arr, points: arr,
            ter_geom: arr, ter_flags: arr, ter_cells: arr, reals: arr, ints: arr, box: arr):
    """Advance every unfinished robot by up to n_steps env steps with its held `actions`
    (advance_entry); `spilled` keeps each entry's working state in the flat global scratch arrays
    `reals` (B x 18 rows of max(2 NP, NE)), `ints` (B x 7 rows of max(4 NV, 2 NP, NE)) and `box`
    (B rows of 4 x (NV + NV / 8 + 1)) instead of thread-local arrays sized max_points, max_edges,
    max_voxels, off the CPU: lavapipe compiles a world with other bodies in thread-local arrays for
    minutes, and a CUDA thread's registers would not hold a world of hundreds of points (a soft
    bridge, a pipe, a field of loose blocks). Elsewhere the scratch arrays are not read (one
    element each will do)."""
    # Taichi's CPU backend hands each thread at least 512 consecutive iterations, which would put
    # a batch of up to 512 robots on one core. With spread = CPU_SPREAD robot b owns iterations
    # b * spread ... and the others are skipped (a few ns each, against ~1e5 cycles per
    # robot-step), so every core gets robots. On CUDA spread = 1: one thread per robot. A small
    # batch runs `serial` on the calling thread (threads.py), with spread = 1.
    # On SPIR-V a loop of runtime length launches 65,536 invocations (Taichi's grid-stride loop),
    # each of which lavapipe sets up at ~1.4 us however little it does: 0.09 s per launch. There
    # `threads` (the batch size rounded up to a power of two) fixes the count at compile time, and
    # the threads past the batch do nothing. 0: the runtime count.
    ti.loop_config(serialize=serial)
    for task in range(threads if ti.static(threads) else status.shape[0] * spread):
        b = task // spread
        if ti.static(threads):
            if b >= status.shape[0]:
                continue
        if task % spread == 0 and status[b, DONE] == 0:
            if ti.static(spilled):
                n_entries = status.shape[0]
                real_row = reals.shape[0] // (n_entries * ti.static(len(SPILL_REALS)))
                int_row = ints.shape[0] // (n_entries * ti.static(len(SPILL_INTS)))
                box_row = box.shape[0] // n_entries
                advance_entry(b, n_steps, first, parts, part, substeps, walker, scene, True, actions, state, status,
                              metrics, counts, edges, edge_params, voxels, ter_geom, ter_flags, ter_cells,
                              *ti.static((EntryView(points, (b,)),) + spilled_arrays(
                                  b, edges, voxels, edge_params, reals, real_row, ints, int_row, box, box_row)))
            else:
                # The entry's topology, copied once per call so the substep loops index local arrays.
                EA = ti.Vector.zero(ti.i32, max_edges)
                EB = ti.Vector.zero(ti.i32, max_edges)
                EK = ti.Vector.zero(float, max_edges)
                EL0 = ti.Vector.zero(float, max_edges)
                VP = ti.Matrix.zero(ti.i32, max_voxels, 4)
                VF = ti.Matrix.zero(ti.i32, max_voxels, 4)
                VRC = ti.Matrix.zero(ti.i32, max_voxels, 2)
                VB = ti.Vector.zero(ti.i32, max_voxels)  # each voxel's body (scene only)
                rigid = ti.Vector.zero(ti.i32, 4 * max_voxels)  # rigid voxels' sides, in projection order
                surface = ti.Vector.zero(ti.i32, max_voxels)  # indices of the surface voxels
                LO2 = ti.Vector.zero(float, max_edges)  # squared-length bounds, see edge_limits
                HI2 = ti.Vector.zero(float, max_edges)
                hits = ti.Vector.zero(ti.i32, max_edges)
                FX = ti.Vector.zero(ti.i32, 2 * max_points)  # 1 at both coordinates of a fixed point (scene only)
                pair_bits = ti.Vector.zero(ti.i32, 1 if ti.static(scene) else max_voxels * (max_voxels - 1) // 2)
                # a scene's pair lists and a scan's room after them; the lists' bounds (see build_pair_lists)
                cand = ti.Vector.zero(ti.i32, (PAIR_SLOTS + 1) * max_voxels if ti.static(scene) else 1)
                starts = ti.Vector.zero(ti.i32, max_voxels + 2 if ti.static(scene) else 1)
                carry = ti.Vector.zero(ti.i32, 1)  # between a substep's parts (Vulkan, spilled only)
                P = ti.Vector.zero(float, 2 * max_points)
                V = ti.Vector.zero(float, 2 * max_points)
                U = ti.Vector.zero(float, 2 * max_points)
                Q = ti.Vector.zero(float, 2 * max_points)
                P0 = ti.Vector.zero(float, 2 * max_points)
                V0 = ti.Vector.zero(float, 2 * max_points)
                SP = ti.Vector.zero(float, 2 * max_points)
                SV = ti.Vector.zero(float, 2 * max_points)
                AP = ti.Vector.zero(float, 2 * max_points)
                AV = ti.Vector.zero(float, 2 * max_points)
                F = ti.Vector.zero(float, 2 * max_points)
                C = ti.Vector.zero(float, 2 * max_points)
                goal = ti.Vector.zero(float, max_edges)
                rest = ti.Vector.zero(float, max_edges)
                EX = ti.Vector.zero(float, max_edges)  # per-edge spring force or limit correction
                EY = ti.Vector.zero(float, max_edges)
                # a scene's integrated_ranges(); one element (unused) where every point is integrated
                ranges = ti.Vector.zero(ti.i32, 1 + 2 * MAX_RANGES if ti.static(scene) else 1)
                # voxel boxes; in a scene then chunk boxes and the boxes the pair lists were built on
                box_local = ti.Matrix.zero(float, max_voxels + (max_voxels // CHUNK + 1 + max_voxels if ti.static(scene)
                                                                else 0), 4)
                advance_entry(b, n_steps, first, parts, part, substeps, walker, scene, False, actions, state, status,
                              metrics, counts, edges, edge_params, voxels, ter_geom, ter_flags, ter_cells,
                              *ti.static((EntryView(points, (b,)),)), EA, EB, EK, EL0, VP, VF, VRC, VB, rigid, surface,
                              LO2, HI2, hits, FX, pair_bits, cand, carry, P, V, U, Q, P0, V0, SP, SV, AP, AV, F, C, goal,
                              rest, EX, EY, box_local, starts, ranges)


@ti.func
def advance_entry(b, n_steps, first, parts: tmpl, part, substeps: tmpl, walker: tmpl, scene: tmpl, spilled: tmpl,
                  actions: tmpl, state: tmpl, status: tmpl, metrics: tmpl, counts: tmpl, edges: tmpl,
                  edge_params: tmpl, voxels: tmpl, ter_geom: tmpl, ter_flags: tmpl, ter_cells: tmpl, L: tmpl, EA: tmpl,
                  EB: tmpl, EK: tmpl, EL0: tmpl, VP: tmpl, VF: tmpl, VRC: tmpl, VB: tmpl, rigid: tmpl, surface: tmpl,
                  LO2: tmpl, HI2: tmpl, hits: tmpl, FX: tmpl, pair_bits: tmpl, cand: tmpl, carry: tmpl, P: tmpl,
                  V: tmpl, U: tmpl, Q: tmpl, P0: tmpl, V0: tmpl, SP: tmpl, SV: tmpl, AP: tmpl, AV: tmpl, F: tmpl,
                  C: tmpl, goal: tmpl, rest: tmpl, EX: tmpl, EY: tmpl, box: tmpl, starts: tmpl, ranges: tmpl):
    """Entry b's n_steps env steps (advance()), on its arrays, thread-local or `spilled` views.

    With `walker` set the terrain is Walker-v0's ground and the kernel ends an episode at its goal;
    otherwise the terrain is the task's (`ter_*`, see contacts) and only instability ends one here
    (the task's own goals are judged after each step, tasks.py). With `scene` set each entry holds
    the world's other bodies after the robot (scene.py): COM and instability are the robot's, and
    fixed points (FX, the corners of fixed voxels) never move.

    `substeps` = SUBSTEPS (first = 0): whole env steps. Otherwise (Vulkan, SPIRV_SUBSTEPS) one call
    runs substeps first ... first + substeps - 1 of a single env step (n_steps = 1) and writes the
    point state back; the call that ends the step counts it and its reward, with the step's starting
    COM taken from metrics (the previous step's COM, or the reset's, summed in the same order). A
    robot that turns unstable is ended at once with EvoGym's penalty, and the caller puts back the
    state it had at the start of the step (BatchSim.step). `parts` (Vulkan, a world with other
    bodies: SCENE_PARTS) cuts each substep into that many launches, of which this is `part`; 0:
    whole substeps."""
    n, ne, nv, n_robot = counts[b, 0], counts[b, 6], counts[b, 2], counts[b, 4]  # ne: the live edges (batch.pack)
    # A world with other bodies integrates its moving points and the fixed points beside them only
    # (L, the first n_int of Topology.points; on thread-local arrays as the runs of `ranges`); a
    # fixed point deeper in keeps its position, velocities 0.
    n_int = counts[b, 7] if ti.static(spilled or scene) else n
    n_surf, n_move, n_rigid, n_robot_surf = load_entry(b, n, ne, nv, scene, spilled, edges, edge_params, voxels, EA,
                                                       EB, EK, EL0, VP, VF, VRC, VB, rigid, surface, LO2, HI2, FX,
                                                       pair_bits)
    load_state(b, n, ti.static(spilled or scene), state, P, V, U, Q, SP, part == 0)
    if ti.static(ranged(ranges)):
        integrated_ranges(ranges, L, n_int)
    if ti.static(scene):
        pinned_boxes(P, box, surface, n_move, n_surf, nv, VP)
    actuator_goals(b, ne, actions, edges, EL0, goal)
    ter_top = terrain_top(walker, ter_geom)
    for _ in range(n_steps):
        if status[b, DONE] == 0:
            before = com_x(P, n_robot)
            unstable = False
            for _s in range(substeps):
                if not unstable:
                    # One launch does the substep's work on the CPU; on Vulkan a scene's substep is
                    # cut into `parts` launches (contacts in CONTACT_PARTS shares of the movable
                    # surface voxels, RK4's first two stages, its last two, the edge limits), each
                    # under lavapipe's loop cap; the scratch rows carry the work between them.
                    x_from, x_to, stage_from, stage_to, limits = 0, n_move, 0, 4, True
                    if ti.static(parts):
                        x_from = ti.min(part, CONTACT_PARTS) * n_move // CONTACT_PARTS
                        x_to = ti.min(part + 1, CONTACT_PARTS) * n_move // CONTACT_PARTS
                        stage_from = ti.min(ti.max(part - CONTACT_PARTS, 0), 2) * 2
                        stage_to = ti.select(part == CONTACT_PARTS, 2, ti.select(part == CONTACT_PARTS + 1, 4, 0))
                        limits = part == CONTACT_PARTS + 2
                    overlaps = 0
                    if x_to > x_from or not ti.static(parts):
                        overlaps = contacts(P, U, C, box, surface, n_surf, n_move, n, nv, VP, VF, VRC, VB, pair_bits,
                                            cand, starts, walker, scene, ti.static(scene and not spilled), ter_geom,
                                            ter_flags, ter_cells, ter_top, x_from, x_to, x_from == 0)
                    if ti.static(parts):  # the overlaps counted so far in this substep
                        overlaps += ti.select(part == 0, 0, carry[0])
                        carry[0] = overlaps
                    if stage_to > stage_from:
                        integrate(P, V, P0, V0, SP, SV, AP, AV, F, C, EX, EY, n, ne, EA, EB, EK, rest, goal, L, n_int,
                                  scene, spilled, FX, stage_from, stage_to, ranges)
                    if limits:
                        edge_limits(P, EX, EY, hits, ne, EA, EB, EL0, LO2, HI2, rigid, n_rigid, scene, FX)
                        over_coordinates(ranges, L, n_int, spilled, true_velocities, (P, U, Q))
                        unstable = overlaps > n_robot_surf
            last = True
            if ti.static(parts):
                last = part == parts - 1
            if last:
                finish_step(b, first, substeps, walker, unstable, before, n, n_robot, state, status, metrics, P, V,
                            U, Q)


@ti.func
def true_velocities(j, w: ti.template(), P: tmpl, U: tmpl, Q: tmpl):
    """After the limits: coordinates j ... j + w - 1's velocity over the substep, and its position kept."""
    p = lanes(P, j, w)
    set_lanes(U, j, (p - lanes(Q, j, w)) / DT, w)
    set_lanes(Q, j, p, w)


@ti.func
def load_entry(b, n, ne, nv, scene: tmpl, spilled: tmpl, edges: tmpl, edge_params: tmpl, voxels: tmpl, EA: tmpl,
               EB: tmpl, EK: tmpl, EL0: tmpl, VP: tmpl, VF: tmpl, VRC: tmpl, VB: tmpl, rigid: tmpl, surface: tmpl,
               LO2: tmpl, HI2: tmpl, FX: tmpl, pair_bits: tmpl):
    """Entry b's topology into advance_entry()'s arrays (thread-local copies, or the fields the
    spilled views cannot read in place), and the lists the substeps walk: fixed points (FX), edge
    limit bounds, surface voxels (the movable first, then the pinned), rigid voxels' sides.
    Returns n_surf, n_move (movable surface voxels), n_rigid, n_robot_surf (the instability
    check's threshold: the robot's surface voxels)."""
    if ti.static(spilled):  # scratch rows hold the last call's values
        for j in range(2 * n):
            FX[j] = 0
    if ti.static(scene):
        for v in range(nv):
            if ti.static(not spilled):
                VB[v] = voxels[b, v, VOX_BODY]
            if voxels[b, v, VOX_INFO + 2] == FIXED:
                for j in ti.static(range(4)):
                    i = voxels[b, v, VOX_POINTS + j]
                    FX[2 * i] = 1
                    FX[2 * i + 1] = 1
    for e in range(ne):
        if ti.static(not spilled):
            EA[e], EB[e] = edges[b, e, 0], edges[b, e, 1]
            EK[e], EL0[e] = edge_params[b, e, 0], edge_params[b, e, 1]
        LO2[e] = EL0[e] * EL0[e] * (0.75 * 0.75 * (1.0 + LIMIT_MARGIN))
        HI2[e] = EL0[e] * EL0[e] * (1.25 * 1.25 * (1.0 - LIMIT_MARGIN))
    n_surf = 0
    n_rigid = 0
    for v in range(nv):
        if ti.static(not spilled):
            for j in ti.static(range(4)):
                VP[v, j] = voxels[b, v, VOX_POINTS + j]
                VF[v, j] = voxels[b, v, VOX_FLAGS + j]
            VRC[v, 0], VRC[v, 1] = voxels[b, v, VOX_INFO], voxels[b, v, VOX_INFO + 1]
        if (VF[v, 0] | VF[v, 1] | VF[v, 2] | VF[v, 3]) & 1 and not pinned(v, VP, FX):
            surface[n_surf] = v
            n_surf += 1
        if voxels[b, v, VOX_INFO + 2] == RIGID:
            for s in ti.static(range(4)):
                rigid[n_rigid] = voxels[b, v, VOX_EDGES + s]
                n_rigid += 1
    n_move = n_surf  # surface voxels that can move, then the pinned ones
    n_robot_surf = n_surf
    if ti.static(scene):
        for v in range(nv):
            if (VF[v, 0] | VF[v, 1] | VF[v, 2] | VF[v, 3]) & 1 and pinned(v, VP, FX):
                surface[n_surf] = v
                n_surf += 1
        n_robot_surf = 0
        for ix in range(n_move):
            n_robot_surf += ti.select(VB[surface[ix]] == 0, 1, 0)
    if ti.static(not scene):
        surface_pairs(pair_bits, surface, n_surf, VP, VRC)
    return n_surf, n_move, n_rigid, n_robot_surf


@ti.func
def load_state(b, n, partial: tmpl, state: tmpl, P: tmpl, V: tmpl, U: tmpl, Q: tmpl, SP: tmpl, starts_substep):
    """Entry b's point state into the working arrays where a launch starts a substep (one that
    goes on with it, a Vulkan part, finds them in its scratch rows). `partial`: some points are
    not integrated (a scene), and their stage positions stay at P."""
    if starts_substep:
        for i in range(n):
            for k in ti.static(range(2)):
                P[2 * i + k] = state[POS, b, i, k]
                V[2 * i + k] = state[VEL, b, i, k]
                U[2 * i + k] = state[VEL_TRUE, b, i, k]
                Q[2 * i + k] = state[POS_LAST, b, i, k]
        if ti.static(partial):
            for j in range(2 * n):
                SP[j] = P[j]


@ti.func
def actuator_goals(b, ne, actions: tmpl, edges: tmpl, EL0: tmpl, goal: tmpl):
    """Each edge's goal length from the held actions of its actuators (spec §3.3)."""
    for e in range(ne):
        a0 = edges[b, e, 2]
        g = EL0[e]
        if a0 >= 0:
            total = 0.0 + ti.min(ti.max(actions[b, a0], ACTION_MIN), ACTION_MAX)
            count = 1
            a1 = edges[b, e, 3]
            if a1 >= 0:
                total += ti.min(ti.max(actions[b, a1], ACTION_MIN), ACTION_MAX)
                count = 2
            g = total * (EL0[e] / count)
        goal[e] = g


@ti.func
def stage_start(j, w: ti.template(), P: tmpl, V: tmpl, P0: tmpl, V0: tmpl, SP: tmpl, SV: tmpl):
    """A substep's start of coordinates j ... j + w - 1: P0, V0 and the first stage's SP, SV."""
    p = lanes(P, j, w)
    v = lanes(V, j, w)
    set_lanes(P0, j, p, w)
    set_lanes(V0, j, v, w)
    set_lanes(SP, j, p, w)
    set_lanes(SV, j, v, w)


@ti.func
def stage_sums(j, w: ti.template(), P0: tmpl, V0: tmpl, SP: tmpl, SV: tmpl, AP: tmpl, AV: tmpl, F: tmpl, stage,
               weight, half):
    """RK4 stage `stage` of coordinates j ... j + w - 1: its terms into the sums AP, AV and the
    next stage's SP, SV."""
    kp = lanes(SV, j, w) * DT
    kv = lanes(F, j, w) / 1.0 * DT
    # Stage 0 starts the sums (0 + 1 * k would turn -0.0 into 0.0).
    set_lanes(AP, j, ti.select(stage == 0, kp, lanes(AP, j, w) + weight * kp), w)
    set_lanes(AV, j, ti.select(stage == 0, kv, lanes(AV, j, w) + weight * kv), w)
    set_lanes(SP, j, lanes(P0, j, w) + kp * half, w)
    set_lanes(SV, j, lanes(V0, j, w) + kv * half, w)


@ti.func
def integrate(P: tmpl, V: tmpl, P0: tmpl, V0: tmpl, SP: tmpl, SV: tmpl, AP: tmpl, AV: tmpl, F: tmpl, C: tmpl,
              EX: tmpl, EY: tmpl, n, ne, EA: tmpl, EB: tmpl, EK: tmpl, rest: tmpl, goal: tmpl, L: tmpl, n_int,
              scene: tmpl, listed: tmpl, FX: tmpl, stage_from, stage_to, ranges: tmpl):
    """RK4 stages stage_from ... stage_to - 1 of a substep of the integrated points (spec §3.4;
    all four on the CPU), contacts C held through them; the last stage updates P and V, in a
    `scene` with the update of fixed points zeroed, as EvoGym's is."""
    if stage_from == 0:
        over_coordinates(ranges, L, n_int, listed, stage_start, (P, V, P0, V0, SP, SV))
    for stage in range(stage_from, stage_to):  # a runtime loop keeps one copy of the forces
        stage_forces(SP, SV, F, C, EX, EY, n, ne, EA, EB, EK, rest, goal, stage == 0, L, n_int, listed, ranges)
        half = 0.5
        if stage == 2:
            half = 1.0
        weight = 2.0
        if stage == 0 or stage == 3:
            weight = 1.0
        over_coordinates(ranges, L, n_int, listed, stage_sums, (P0, V0, SP, SV, AP, AV, F, stage, weight, half))
    if stage_to == 4:
        over_coordinates(ranges, L, n_int, listed, rk4_update, (P, V, P0, V0, AP, AV, scene, FX))


@ti.func
def rk4_update(j, w: ti.template(), P: tmpl, V: tmpl, P0: tmpl, V0: tmpl, AP: tmpl, AV: tmpl, scene: tmpl,
               FX: tmpl):
    """The substep's RK4 update of coordinates j ... j + w - 1 from their sums of stages AP, AV
    (in a `scene` none for fixed points)."""
    dp = lanes(AP, j, w) / 6.0
    dv = lanes(AV, j, w) / 6.0
    if ti.static(scene):
        fixed = lanes(FX, j, w)  # FX's 0 / 1 as reals: the same mask
        dp = ti.select(fixed == 1, 0.0, dp)
        dv = ti.select(fixed == 1, 0.0, dv)
    set_lanes(P, j, lanes(P0, j, w) + dp, w)
    set_lanes(V, j, lanes(V0, j, w) + dv, w)


@ti.func
def finish_step(b, first, substeps: tmpl, walker: tmpl, unstable, before, n, n_robot, state: tmpl, status: tmpl,
                metrics: tmpl, P: tmpl, V: tmpl, U: tmpl, Q: tmpl):
    """After a step's substeps (or a Vulkan call's share of them): write the point state back, or
    end an unstable robot with EvoGym's penalty keeping its last state; count a whole step and
    its reward (COM x gained; Walker-v0's goal bonus and end)."""
    start_com = before
    if ti.static(substeps != SUBSTEPS):  # the step's starting COM, from the call that began it
        start_com = metrics[b, COM_X]
    ends_step = first + substeps == SUBSTEPS
    reward = 0.0
    if unstable:  # EvoGym keeps the last snapshot and ends the episode with -3
        reward -= UNSTABLE_PENALTY
        status[b, DONE] = 1
        status[b, UNSTABLE] = 1
    else:
        for i in range(n):
            for k in ti.static(range(2)):
                state[POS, b, i, k] = P[2 * i + k]
                state[VEL, b, i, k] = V[2 * i + k]
                state[VEL_TRUE, b, i, k] = U[2 * i + k]
                state[POS_LAST, b, i, k] = Q[2 * i + k]
        if ends_step:
            status[b, STEPS] += 1
            after = com_x(P, n_robot)
            reward = after - start_com
            metrics[b, COM_X] = after
            if ti.static(walker):
                if after > GOAL_X:
                    reward += GOAL_BONUS
                    status[b, DONE] = 1
                    status[b, GOAL] = 1
    if unstable or ends_step:
        metrics[b, LAST_REWARD] = reward
        metrics[b, REWARD_SUM] += reward


@ti.kernel
def measure_start(pos: arr, counts: arr, metrics: arr):
    """The robot's COM x at reset, summed in the same order as every later step's COM."""
    for b in range(pos.shape[0]):
        total = 0.0
        n = counts[b, 4]
        for i in range(n):
            total += pos[b, i, 0]
        metrics[b, COM_X] = total / n
        metrics[b, COM_X0] = total / n
