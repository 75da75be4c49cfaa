"""Per-robot measures that are sequential within a robot, one Taichi thread per robot: the mean
point, EvoGym's orientation estimate and the convex-hull area.

Orientation (the reward or termination of the stepping, traversal, flipping and balancing tasks):
EvoGym's estimate compares each point's offset from the centre now and at reset. Its clamp of unit
dot products above 1 to 0.99999 makes one-ulp differences visible (an angle of 0.0045 instead of
1e-8), so the arithmetic follows Eigen's: centres summed like Eigen's vectorised row-wise
reduction of a 2 x n matrix (the first column, then (n - 1) // 4 blocks of four columns added as
(c0 + c1) + (c2 + c3), then the rest one by one), the three final sums like its vectorised full
reduction on 2-wide packets (two packet accumulators over blocks of four, the packets combined,
one more packet if two or three values are left, the two lanes, then an odd last value), and
correctly rounded square roots.

Hull area (the shape tasks' reward): Andrew's monotone chain on the robot's points: sort by (x, y), drop repeats, build the lower and
upper chains, dropping points that do not turn left (collinear hull points do not change the
area), then the shoelace sum. A robot has at most a few dozen points, so the sort is an insertion
sort in thread-local arrays. EvoGym's Jarvis march finds the same hull; its area differs from this
one only by the summation order.
"""

import taichi as ti

from voxtai.sim import fmath

arr = ti.types.ndarray()

ORIENTATION_PI = 3.1415926  # the constant EvoGym's orientation uses for its 2 pi flip
TINY_MAGNITUDE = 1e-7
NEAR_ONE = 0.99999


@ti.kernel
def mean_point_kernel(serial: ti.template(), pos: arr, n_points: arr, out: arr):
    """Plain mean of each robot's first n points, summed point by point over the padded width
    with the padding multiplied by zero: the torch expression sum_i p_i [i < n] / n evaluated in
    index order, to the bit, without a Python loop over points. `serial`: on the calling thread,
    for batches too small to pay for Taichi's thread pool (threads.py), as in the kernels below."""
    ti.loop_config(serialize=serial)
    for b in range(pos.shape[0]):
        n = n_points[b]
        for k in ti.static(range(2)):
            total = pos[b, 0, k] * ti.select(0 < n, 1.0, 0.0)
            for i in range(1, pos.shape[1]):
                total += pos[b, i, k] * ti.select(i < n, 1.0, 0.0)
            out[b, k] = total / ti.cast(n, float)


@ti.func
def centre(m: ti.template(), b, n):
    """Eigen's row-wise sum of points 0..n-1 of robot b, divided by n."""
    total = ti.Vector([m[b, 0, 0], m[b, 0, 1]])
    blocks = (n - 1) // 4
    for k in range(blocks):
        i = 1 + 4 * k
        total += ((ti.Vector([m[b, i, 0], m[b, i, 1]]) + ti.Vector([m[b, i + 1, 0], m[b, i + 1, 1]]))
                  + (ti.Vector([m[b, i + 2, 0], m[b, i + 2, 1]]) + ti.Vector([m[b, i + 3, 0], m[b, i + 3, 1]])))
    for i in range(1 + 4 * blocks, n):
        total += ti.Vector([m[b, i, 0], m[b, i, 1]])
    return total / ti.cast(n, float)


@ti.func
def packet_sum(v: ti.template(), n):
    """Eigen's vectorised full sum of v[0..n-1]."""
    end = (n // 4) * 4
    acc0 = ti.Vector([0.0, 0.0])
    acc1 = ti.Vector([0.0, 0.0])
    for k in range(end // 4):
        acc0 += ti.Vector([v[4 * k], v[4 * k + 1]])
        acc1 += ti.Vector([v[4 * k + 2], v[4 * k + 3]])
    acc0 = acc0 + acc1
    if n % 4 >= 2:
        acc0 += ti.Vector([v[end], v[end + 1]])
    res = acc0[0] + acc0[1]
    if n % 2 == 1:
        res += v[n - 1]
    return res


@ti.func
def offset(m: ti.template(), b, i, c):
    """Point i's offset from centre c, its length and its unit vector (zero stays zero)."""
    d = ti.Vector([m[b, i, 0], m[b, i, 1]]) - c
    mag = ti.sqrt(d[0] * d[0] + d[1] * d[1])
    unit = d
    if mag > 0:
        unit = d / mag
    return mag, unit


@ti.kernel
def orientation_kernel(serial: ti.template(), max_points: ti.template(), pos: arr, start: arr, n_points: arr, out: arr):
    ti.loop_config(serialize=serial)
    for b in range(pos.shape[0]):
        n = n_points[b]
        c_new = centre(pos, b, n)
        c_old = centre(start, b, n)
        weighted = ti.Vector.zero(float, max_points)
        weights = ti.Vector.zero(float, max_points)
        crosses = ti.Vector.zero(float, max_points)
        for i in range(n):
            mag_new, u = offset(pos, b, i, c_new)
            mag_old, v = offset(start, b, i, c_old)
            dot = u[0] * v[0] + u[1] * v[1]
            if mag_new * mag_old < TINY_MAGNITUDE or dot > 1.0:
                dot = NEAR_ONE
            if dot < -1.0:
                dot = -NEAR_ONE
            weighted[i] = fmath.acos(dot) * mag_old
            weights[i] = mag_old
            crosses[i] = u[0] * v[1] - u[1] * v[0]
        angle = packet_sum(weighted, n) / packet_sum(weights, n)
        if packet_sum(crosses, n) > 0:
            angle = 2 * ORIENTATION_PI - angle
        out[b] = angle


@ti.func
def turn(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


@ti.kernel
def hull_area_kernel(serial: ti.template(), max_points: ti.template(), pos: arr, n_points: arr, area: arr):
    ti.loop_config(serialize=serial)
    for b in range(pos.shape[0]):
        xs = ti.Vector.zero(float, max_points)
        ys = ti.Vector.zero(float, max_points)
        n = n_points[b]
        for i in range(n):  # insertion sort by (x, y)
            x, y = pos[b, i, 0], pos[b, i, 1]
            j = i
            while j > 0 and (xs[j - 1] > x or (xs[j - 1] == x and ys[j - 1] > y)):
                xs[j], ys[j] = xs[j - 1], ys[j - 1]
                j -= 1
            xs[j], ys[j] = x, y
        m = 0
        for i in range(n):  # drop repeated points (two distinct points at one corner)
            if m == 0 or xs[i] != xs[m - 1] or ys[i] != ys[m - 1]:
                xs[m], ys[m] = xs[i], ys[i]
                m += 1
        hx = ti.Vector.zero(float, 2 * max_points)
        hy = ti.Vector.zero(float, 2 * max_points)
        k = 0
        for i in range(m):  # lower chain
            p = ti.Vector([xs[i], ys[i]])
            while k >= 2 and turn(ti.Vector([hx[k - 2], hy[k - 2]]), ti.Vector([hx[k - 1], hy[k - 1]]), p) <= 0:
                k -= 1
            hx[k], hy[k] = p[0], p[1]
            k += 1
        lower = k + 1
        for r in range(m - 1):  # upper chain, right to left
            i = m - 2 - r
            p = ti.Vector([xs[i], ys[i]])
            while k >= lower and turn(ti.Vector([hx[k - 2], hy[k - 2]]), ti.Vector([hx[k - 1], hy[k - 1]]), p) <= 0:
                k -= 1
            hx[k], hy[k] = p[0], p[1]
            k += 1
        twice = 0.0
        for i in range(k - 1):  # the chain ends where it started
            twice += hx[i] * hy[i + 1] - hx[i + 1] * hy[i]
        area[b] = 0.5 * twice
