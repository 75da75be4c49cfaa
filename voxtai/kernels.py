"""Substep kernels: EvoGym's Walker-v0 physics for a whole batch of robots (physics spec §3-§5).

One Taichi thread advances one robot through all its substeps, so a robot's arithmetic happens
in exactly the order EvoGym uses (springs in edge order, constraints Jacobi then Gauss-Seidel,
collisions in voxel-index order) whatever else is in the batch. The state lives in torch
tensors passed in as ndarrays: no copies, the same device as the controller.

Array layout (B robots, padded to the batch's largest mesh; `n_*` say what is real):
  points  (B, NP, 2)   pos, vel (RK4 velocity), vel_true (finite difference), pos_last
  work    (B, NP, 10, 2) per-point scratch, slots named below
  edges   (B, NE, 2) i32 ends, (B, NE) k, l0, goal, rest; (B, NE, 2) scratch; (B, NE, 2) i32 actuators
  voxels  (B, NV, 4) i32 corners TL,TR,BR,BL and sides top,right,bottom,left; (B, NV, 4) i32 side
          flags (bit 0 surface, bit 1 stored against the outward cycle); (B, NV, 3) i32 row, col,
          material; (B, NV, 4) scratch bounding box
  robots  (B, 4) i32 status [done, steps, unstable, goal]; (B, 4) real metrics
          [com_x, com_x at reset, last reward, reward sum]; (B, NA) actions
"""



import taichi as ti

arr = ti.types.ndarray()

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
RIGID = 1

# Slots of the per-point scratch array.
P0, V0, ACC_P, ACC_V, STAGE_P, STAGE_V, FORCE, CONTACT, SNAP_P, SNAP_V = range(10)
# Robot status and metric columns.
DONE, STEPS, UNSTABLE, GOAL = range(4)
COM_X, COM_X0, LAST_REWARD, REWARD_SUM = range(4)


@ti.func
def cross(u, v):
    return u[0] * v[1] - u[1] * v[0]


@ti.func
def rot90(u):
    return ti.Vector([-u[1], u[0]])


@ti.func
def length(u):
    return ti.sqrt(u[0] * u[0] + u[1] * u[1])


@ti.func
def normalize(u):
    n = length(u)
    out = u
    if n > 0:
        out = u / n
    return out


@ti.func
def vec(a: ti.template(), b, i, slot):
    return ti.Vector([a[b, i, slot, 0], a[b, i, slot, 1]])


@ti.func
def put(a: ti.template(), b, i, slot, v):
    a[b, i, slot, 0] = v[0]
    a[b, i, slot, 1] = v[1]


@ti.func
def point(a: ti.template(), b, i):
    return ti.Vector([a[b, i, 0], a[b, i, 1]])


@ti.func
def set_point(a: ti.template(), b, i, v):
    a[b, i, 0] = v[0]
    a[b, i, 1] = v[1]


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
def inside(p, c: ti.template()):
    """EvoGym's point-in-voxel test against corners c (rows TL, TR, BR, BL); boundary is inside."""
    tl = ti.Vector([c[0, 0], c[0, 1]]) - p
    tr = ti.Vector([c[1, 0], c[1, 1]]) - p
    br = ti.Vector([c[2, 0], c[2, 1]]) - p
    bl = ti.Vector([c[3, 0], c[3, 1]]) - p
    alpha = cross(tl, tr)
    beta = cross(tr, br)
    gamma = cross(br, tl)
    result = gamma * alpha >= 0 and gamma * beta >= 0
    if not result:
        delta = cross(tl, bl)
        eps = cross(bl, br)
        result = gamma * delta >= 0 and gamma * eps >= 0
    return result


@ti.func
def side_ends(c: ti.template(), flags: ti.template(), s):
    """Endpoints (a, b) of side s of a voxel with corners c, in the edge's stored orientation."""
    a = ti.Vector([c[s, 0], c[s, 1]])
    e = ti.Vector([c[(s + 1) % 4, 0], c[(s + 1) % 4, 1]])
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
def robot_voxel(b, v, pos: ti.template(), vel_true: ti.template(), vox_points: ti.template(),
                vox_flags: ti.template()):
    c = ti.Matrix.zero(float, 4, 2)
    u = ti.Matrix.zero(float, 4, 2)
    ids = ti.Vector([0, 0, 0, 0])
    flags = ti.Vector([0, 0, 0, 0])
    for j in ti.static(range(4)):
        i = vox_points[b, v, j]
        ids[j] = i
        flags[j] = vox_flags[b, v, j]
        c[j, 0], c[j, 1] = pos[b, i, 0], pos[b, i, 1]
        u[j, 0], u[j, 1] = vel_true[b, i, 0], vel_true[b, i, 1]
    return c, u, ids, flags


@ti.func
def add_contact(work: ti.template(), b, i, f):
    if i >= 0:
        work[b, i, CONTACT, 0] += f[0]
        work[b, i, CONTACT, 1] += f[1]


@ti.func
def penetrate(b, work: ti.template(), mc, mu, mids, mflags, fc, fu, fids, fflags):
    """R(M->F): push M's corners that lie inside voxel F out through F's nearest surface side.

    Ids < 0 mark terrain points: they receive no force and have zero velocity.
    """
    for j in range(4):  # corners TL, TR, BR, BL
        p = ti.Vector([mc[j, 0], mc[j, 1]])
        pid = mids[j]
        shared = pid >= 0 and (pid == fids[0] or pid == fids[1] or pid == fids[2] or pid == fids[3])
        if not shared and inside(p, fc):
            # The corner's two incident sides in M: side j starts at corner j, side j-1 ends there.
            e1a, e1b = side_ends(mc, mflags, j)
            e2a, e2b = side_ends(mc, mflags, (j + 3) % 4)
            best = -1
            best_dist = 0.0
            for s in range(4):  # F's sides: top, right, bottom, left
                if fflags[s] & 1:
                    a, e = side_ends(fc, fflags, s)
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
                a, e = side_ends(fc, fflags, best)
                sa = best
                se = (best + 1) % 4
                if fflags[best] & 2:
                    sa, se = se, sa
                ia, ie = fids[sa], fids[se]
                ua = ti.Vector([fu[sa, 0], fu[sa, 1]])
                ue = ti.Vector([fu[se, 0], fu[se, 1]])
                up = ti.Vector([mu[j, 0], mu[j, 1]])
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
                    tau = -tau
                n_len = length(normal)
                friction = tau * FRICTION_GAIN * (-1.0) * DYNAMIC_FRICTION * n_len * ti.tanh(
                    q / (DYNAMIC_FRICTION * n_len))
                add_contact(work, b, pid, normal + damp_p)
                add_contact(work, b, ia, -(normal / 2 + damp_a / 2))
                add_contact(work, b, ie, -(normal / 2 + damp_e / 2))
                add_contact(work, b, pid, friction)
                add_contact(work, b, ia, -(friction / 2))
                add_contact(work, b, ie, -(friction / 2))


@ti.func
def boxes_overlap(box: ti.template(), b, x, lo, hi):
    """Closed-interval overlap of robot voxel x's box with the box [lo, hi]."""
    return (box[b, x, 0] <= hi[0] and lo[0] <= box[b, x, 2]
            and box[b, x, 1] <= hi[1] and lo[1] <= box[b, x, 3])


@ti.func
def is_surface(vox_flags: ti.template(), b, v):
    return (vox_flags[b, v, 0] | vox_flags[b, v, 1] | vox_flags[b, v, 2] | vox_flags[b, v, 3]) & 1


@ti.func
def contacts(b, pos: ti.template(), vel_true: ti.template(), work: ti.template(),
             box: ti.template(), n_points: ti.template(), n_voxels: ti.template(),
             vox_points: ti.template(), vox_flags: ti.template(), vox_info: ti.template()):
    """Contact forces C from P and vel_true; returns the instability count (spec §3.6, §4).

    Robot surface voxel X meets every other robot surface voxel Y, then the terrain voxels near
    the robot, in index order; each overlapping pair runs R(X->Y) then R(Y->X).
    """
    for i in range(n_points[b]):
        work[b, i, CONTACT, 0] = 0.0
        work[b, i, CONTACT, 1] = 0.0
    x_lo = 1e30
    x_hi = -1e30
    for v in range(n_voxels[b]):
        lo = ti.Vector([1e30, 1e30])
        hi = ti.Vector([-1e30, -1e30])
        for j in range(4):
            p = point(pos, b, vox_points[b, v, j])
            lo = ti.min(lo, p)
            hi = ti.max(hi, p)
        box[b, v, 0], box[b, v, 1], box[b, v, 2], box[b, v, 3] = lo[0], lo[1], hi[0], hi[1]
        x_lo = ti.min(x_lo, lo[0])
        x_hi = ti.max(x_hi, hi[0])
    g_lo = ti.max(ti.cast(ti.floor(x_lo / H), ti.i32) - 1, 0)
    g_hi = ti.min(ti.cast(ti.floor(x_hi / H), ti.i32) + 1, GROUND_VOXELS - 1)
    n_terrain = ti.max(g_hi - g_lo + 1, 0)
    overlaps = 0
    for x in range(n_voxels[b]):
        if is_surface(vox_flags, b, x):
            xc, xu, xids, xflags = robot_voxel(b, x, pos, vel_true, vox_points, vox_flags)
            for y in range(n_voxels[b] + n_terrain):
                yc = ti.Matrix.zero(float, 4, 2)
                yu = ti.Matrix.zero(float, 4, 2)
                yids = ti.Vector([-1, -1, -1, -1])
                yflags = ti.Vector([0, 0, 0, 0])
                touching = False
                if y < n_voxels[b]:
                    if y != x and is_surface(vox_flags, b, y):
                        lo = ti.Vector([box[b, y, 0], box[b, y, 1]])
                        hi = ti.Vector([box[b, y, 2], box[b, y, 3]])
                        touching = boxes_overlap(box, b, x, lo, hi)
                        if touching:
                            if (ti.abs(vox_info[b, x, 0] - vox_info[b, y, 0]) > 1
                                    or ti.abs(vox_info[b, x, 1] - vox_info[b, y, 1]) > 1):
                                overlaps += 1
                            yc, yu, yids, yflags = robot_voxel(b, y, pos, vel_true, vox_points, vox_flags)
                else:
                    yc, yflags = ground_voxel(g_lo + y - n_voxels[b])
                    lo = ti.Vector([yc[0, 0], yc[2, 1]])
                    hi = ti.Vector([yc[1, 0], yc[0, 1]])
                    touching = boxes_overlap(box, b, x, lo, hi)
                if touching:
                    for direction in range(2):  # one call site keeps the kernel small to compile
                        mc, mu, mids, mflags = xc, xu, xids, xflags
                        fc, fu, fids, fflags = yc, yu, yids, yflags
                        if direction == 1:
                            mc, mu, mids, mflags = yc, yu, yids, yflags
                            fc, fu, fids, fflags = xc, xu, xids, xflags
                        penetrate(b, work, mc, mu, mids, mflags, fc, fu, fids, fflags)
    return overlaps


@ti.func
def stage_forces(b, work: ti.template(), edge_scratch: ti.template(), n_points: ti.template(),
                 n_edges: ti.template(), edge_ends: ti.template(), edge_k: ti.template(),
                 edge_rest: ti.template()):
    """F(stage P, stage V) into the FORCE slot, in EvoGym's accumulation order (spec §3.4)."""
    for i in range(n_points[b]):
        work[b, i, FORCE, 0] = 0.0
        work[b, i, FORCE, 1] = 0.0
    for e in range(n_edges[b]):
        ia, ib = edge_ends[b, e, 0], edge_ends[b, e, 1]
        u = vec(work, b, ia, STAGE_P) - vec(work, b, ib, STAGE_P)
        d = length(u)
        s = (d - edge_rest[b, e]) * edge_k[b, e] / d
        su = s * u
        edge_scratch[b, e, 0] = su[0]
        edge_scratch[b, e, 1] = su[1]
        put(work, b, ia, FORCE, vec(work, b, ia, FORCE) + (-su))
    for e in range(n_edges[b]):
        ib = edge_ends[b, e, 1]
        su = ti.Vector([edge_scratch[b, e, 0], edge_scratch[b, e, 1]])
        put(work, b, ib, FORCE, vec(work, b, ib, FORCE) + su)
    for i in range(n_points[b]):
        f = vec(work, b, i, FORCE)
        pv = vec(work, b, i, STAGE_V)
        pp = vec(work, b, i, STAGE_P)
        f += pv * (-DRAG)
        f[1] += 1.0 * (-GRAVITY)
        f += vec(work, b, i, CONTACT)
        if pp[1] < 0:  # the y < 0 plane beyond the track
            normal = pp[1] * (-K_GROUND_PLANE)
            f[1] += normal
            f[0] += -2.0 * (normal * ti.tanh((pv[0] * normal) * 0.2))
        put(work, b, i, FORCE, f)


@ti.func
def substep(b, pos: ti.template(), vel: ti.template(), vel_true: ti.template(), pos_last: ti.template(),
            work: ti.template(), edge_scratch: ti.template(), box: ti.template(), n_points: ti.template(),
            n_edges: ti.template(), n_voxels: ti.template(), n_surface: ti.template(),
            edge_ends: ti.template(), edge_k: ti.template(), edge_l0: ti.template(),
            edge_goal: ti.template(), edge_rest: ti.template(), vox_points: ti.template(),
            vox_edges: ti.template(), vox_flags: ti.template(), vox_info: ti.template()):
    """One RK4 substep of robot b (spec §3.2); returns True when the robot went unstable."""
    overlaps = contacts(b, pos, vel_true, work, box, n_points, n_voxels, vox_points, vox_flags, vox_info)
    for e in range(n_edges[b]):
        d = length(point(pos, b, edge_ends[b, e, 0]) - point(pos, b, edge_ends[b, e, 1]))
        edge_rest[b, e] = d + (edge_goal[b, e] - d) * REST_CONVERGENCE
    for i in range(n_points[b]):
        p = point(pos, b, i)
        v = point(vel, b, i)
        put(work, b, i, P0, p)
        put(work, b, i, V0, v)
        put(work, b, i, STAGE_P, p)
        put(work, b, i, STAGE_V, v)
    for stage in range(4):  # k1..k4; a runtime loop keeps one copy of the force code
        stage_forces(b, work, edge_scratch, n_points, n_edges, edge_ends, edge_k, edge_rest)
        weight = 2.0
        if stage == 0 or stage == 3:
            weight = 1.0
        half = 0.5
        if stage == 2:
            half = 1.0
        for i in range(n_points[b]):
            kp = vec(work, b, i, STAGE_V) * DT
            kv = vec(work, b, i, FORCE) / 1.0 * DT
            if stage == 0:
                put(work, b, i, ACC_P, kp)
                put(work, b, i, ACC_V, kv)
            else:
                put(work, b, i, ACC_P, vec(work, b, i, ACC_P) + weight * kp)
                put(work, b, i, ACC_V, vec(work, b, i, ACC_V) + weight * kv)
            if stage < 3:
                put(work, b, i, STAGE_P, vec(work, b, i, P0) + kp * half)
                put(work, b, i, STAGE_V, vec(work, b, i, V0) + kv * half)
    for i in range(n_points[b]):
        set_point(pos, b, i, vec(work, b, i, P0) + vec(work, b, i, ACC_P) / 6.0)
        set_point(vel, b, i, vec(work, b, i, V0) + vec(work, b, i, ACC_V) / 6.0)
    # Edge constraints, (a) all edges Jacobi-style: every correction from the same positions.
    for e in range(n_edges[b]):
        u = point(pos, b, edge_ends[b, e, 0]) - point(pos, b, edge_ends[b, e, 1])
        d = length(u)
        l0 = edge_l0[b, e]
        r = d / l0
        c = ti.Vector([0.0, 0.0])
        if r > 1.25:
            c = u * ((d - 1.25 * l0) / (d * 2.0))
        elif r < 0.75:
            c = u * ((d - 0.75 * l0) / (d * 2.0))
        edge_scratch[b, e, 0] = c[0]
        edge_scratch[b, e, 1] = c[1]
    for e in range(n_edges[b]):
        ia = edge_ends[b, e, 0]
        c = ti.Vector([edge_scratch[b, e, 0], edge_scratch[b, e, 1]])
        set_point(pos, b, ia, point(pos, b, ia) - c * 0.8)
    for e in range(n_edges[b]):
        ib = edge_ends[b, e, 1]
        c = ti.Vector([edge_scratch[b, e, 0], edge_scratch[b, e, 1]])
        set_point(pos, b, ib, point(pos, b, ib) + c * 0.8)
    # (b) sides of rigid voxels, Gauss-Seidel in voxel order, sides top, right, bottom, left.
    for v in range(n_voxels[b]):
        if vox_info[b, v, 2] == RIGID:
            for s in ti.static(range(4)):
                e = vox_edges[b, v, s]
                ia, ib = edge_ends[b, e, 0], edge_ends[b, e, 1]
                u = point(pos, b, ia) - point(pos, b, ib)
                d = length(u)
                l0 = edge_l0[b, e]
                r = d / l0
                c = ti.Vector([0.0, 0.0])
                if r >= 1.03:
                    c = u * ((d - 1.03 * l0) / (d * 2.0))
                elif r <= 0.97:
                    c = u * ((d - 0.97 * l0) / (d * 2.0))
                set_point(pos, b, ia, point(pos, b, ia) - c * 0.5)
                set_point(pos, b, ib, point(pos, b, ib) + c * 0.5)
    for i in range(n_points[b]):
        p = point(pos, b, i)
        set_point(vel_true, b, i, (p - point(pos_last, b, i)) / DT)
        set_point(pos_last, b, i, p)
    return overlaps > n_surface[b]


@ti.func
def com_x(b, pos: ti.template(), n_points: ti.template()):
    total = 0.0
    for i in range(n_points[b]):
        total += pos[b, i, 0]
    return total / n_points[b]


@ti.kernel
def advance(n_steps: ti.i32, actions: arr, pos: arr, vel: arr, vel_true: arr, pos_last: arr,
            work: arr, edge_scratch: arr, box: arr, status: arr, metrics: arr,
            edge_goal: arr, edge_rest: arr, n_points: arr, n_edges: arr, n_voxels: arr,
            n_surface: arr, edge_ends: arr, edge_k: arr, edge_l0: arr, edge_act: arr,
            vox_points: arr, vox_edges: arr, vox_flags: arr, vox_info: arr):
    """Advance every unfinished robot by up to n_steps env steps with its held `actions`."""
    for b in range(pos.shape[0]):
        if status[b, DONE] == 0:
            for e in range(n_edges[b]):  # actuator goals (spec §3.3)
                a0 = edge_act[b, e, 0]
                goal = edge_l0[b, e]
                if a0 >= 0:
                    total = 0.0 + ti.min(ti.max(actions[b, a0], ACTION_MIN), ACTION_MAX)
                    count = 1
                    a1 = edge_act[b, e, 1]
                    if a1 >= 0:
                        total += ti.min(ti.max(actions[b, a1], ACTION_MIN), ACTION_MAX)
                        count = 2
                    goal = total * (edge_l0[b, e] / count)
                edge_goal[b, e] = goal
            for _ in range(n_steps):
                if status[b, DONE] == 0:
                    for i in range(n_points[b]):
                        put(work, b, i, SNAP_P, point(pos, b, i))
                        put(work, b, i, SNAP_V, point(vel, b, i))
                    before = com_x(b, pos, n_points)
                    unstable = False
                    for _s in range(SUBSTEPS):
                        if not unstable:
                            unstable = substep(b, pos, vel, vel_true, pos_last, work, edge_scratch, box,
                                               n_points, n_edges, n_voxels, n_surface, edge_ends, edge_k,
                                               edge_l0, edge_goal, edge_rest, vox_points, vox_edges,
                                               vox_flags, vox_info)
                    reward = 0.0
                    if unstable:  # EvoGym keeps the last snapshot and ends the episode with -3
                        for i in range(n_points[b]):
                            set_point(pos, b, i, vec(work, b, i, SNAP_P))
                            set_point(vel, b, i, vec(work, b, i, SNAP_V))
                        reward -= UNSTABLE_PENALTY
                        status[b, DONE] = 1
                        status[b, UNSTABLE] = 1
                    else:
                        status[b, STEPS] += 1
                        after = com_x(b, pos, n_points)
                        reward = after - before
                        metrics[b, COM_X] = after
                        if after > GOAL_X:
                            reward += GOAL_BONUS
                            status[b, DONE] = 1
                            status[b, GOAL] = 1
                    metrics[b, LAST_REWARD] = reward
                    metrics[b, REWARD_SUM] += reward
