"""Convex-hull area of every robot's points, one Taichi thread per robot (the shape tasks' reward).

Andrew's monotone chain on the robot's points: sort by (x, y), drop repeats, build the lower and
upper chains, dropping points that do not turn left (collinear hull points do not change the
area), then the shoelace sum. A robot has at most a few dozen points, so the sort is an insertion
sort in thread-local arrays. EvoGym's Jarvis march finds the same hull; its area differs from this
one only by the summation order.
"""

import taichi as ti

arr = ti.types.ndarray()


@ti.func
def turn(o, a, b):
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


@ti.kernel
def hull_area_kernel(max_points: ti.template(), pos: arr, n_points: arr, area: arr):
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
