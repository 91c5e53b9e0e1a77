"""Compiled loops of the belief update: the tactile factor of Eqs. 10-11 over every
model's primitives (reading the sensor model as
:attr:`nbt_envs.model.sensing.MeasurementModel.kernel_params`), Bayes' rule on quantized
travel (Eqs. 2, 9), and Eq. 1's diffusion along an axis."""

from __future__ import annotations

import math

import numpy as np

from nbt_envs._jit import njit
from nbt_envs.model._kernels.shapes import _BOX, _CYL, _PLANE, _sdf


@njit(nogil=True, error_model="numpy")
def _arc(kind, s0, window):
    """The half-angle a curved surface of radius ``s0`` turns through over ``window`` (m)
    of arc (:func:`_alignment`'s ``theta``; 0 for flat primitives)."""
    if kind == _BOX or kind == _PLANE:
        return 0.0
    return math.asin(min(1.0, window / s0))


@njit(nogil=True, error_model="numpy")
def _alignment(kind, px, py, pz, s0, s1, s2, gx, gy, gz, nx, ny, nz, sdf, reach, theta):
    """The best alignment (cosine) of the measured normal (nx, ny, nz) with the normals of
    one primitive's surface near the local point (px, py, pz): the faces within
    ``|sdf| + reach`` of it and the edges between them (the cone of their normals), a
    curved side's normals over ``theta`` = :func:`_arc` of its window (m) of arc.
    (gx, gy, gz): the SDF gradient."""
    ad = abs(sdf) + reach
    if kind == _BOX:
        q = (px, py, pz)
        h = (s0, s1, s2)
        c = (nx, ny, nz)
        o0, o1, o2 = max(abs(px) - s0, 0.0), max(abs(py) - s1, 0.0), max(abs(pz) - s2, 0.0)
        oo = o0 * o0 + o1 * o1 + o2 * o2
        o = (o0, o1, o2)
        pos = 0.0
        mx = -2.0
        for i in range(3):
            best = -2.0
            for sign in (-1.0, 1.0):      # both faces: a thin part's far face may be near
                a = sign * q[i] - h[i]
                if math.sqrt(a * a + oo - o[i] * o[i]) <= ad:
                    best = max(best, sign * c[i])
            if best > -2.0:
                mx = max(mx, best)
                pos += max(best, 0.0) ** 2
        if mx == -2.0:
            return gx * nx + gy * ny + gz * nz
        return math.sqrt(pos) if pos > 0.0 else mx
    if kind == _CYL:
        rho = math.sqrt(px * px + py * py)
        side = math.sqrt((rho - s0) ** 2 + max(abs(pz) - s1, 0.0) ** 2) <= ad
        out = max(rho - s0, 0.0) ** 2
        cz = -2.0
        for sign in (-1.0, 1.0):          # both caps of a short cylinder may be near
            if math.sqrt((sign * pz - s1) ** 2 + out) <= ad:
                cz = max(cz, sign * nz)
        cap = cz > -2.0
        hn = math.sqrt(nx * nx + ny * ny)
        r = -2.0
        if side:
            if rho > 1e-12 and hn > 0.0:
                cphi = min(max((nx * px + ny * py) / (rho * hn), -1.0), 1.0)
                r = hn * math.cos(max(0.0, math.acos(cphi) - theta))
            else:
                r = hn
        if side and cap:
            if r > 0.0 or cz > 0.0:
                return math.sqrt(max(r, 0.0) ** 2 + max(cz, 0.0) ** 2)
            return max(r, cz)
        if side:
            return r
        if cap:
            return cz
        return gx * nx + gy * ny + gz * nz
    c = min(max(gx * nx + gy * ny + gz * nz, -1.0), 1.0)
    if kind == _PLANE:
        return c
    return math.cos(max(0.0, math.acos(c) - theta))  # sphere, capsule: over their radius


@njit(nogil=True, error_model="numpy")
def _density(d, nterm, sp, sn, norm):
    """Eqs. 10-11 log density of a measured contact for a surface at distance ``d`` whose
    best-aligned normal differs from the measured one by ``nterm`` (squared), before the
    floor."""
    return norm - 0.5 * (d / sp) ** 2 - 0.5 * nterm / (sn * sn)


@njit(nogil=True, error_model="numpy")
def _block_bounds(kind, plane_ax, pos, ext, z, axes, cutoff, lo, hi):
    """The block of cells (lo..hi, exclusive, per axis) where ``z - x`` is within
    ``cutoff`` of a primitive's world box (half-extents ``ext``), or, for a half-space
    (``plane_ax`` = +/-(1 + axis) of an axis-aligned normal, 0 if tilted), on its inner
    side up to ``cutoff`` out."""
    for i in range(3):
        c = z[i] - pos[i]
        a = axes[i]
        if kind == _PLANE:
            lo_x, hi_x = -np.inf, np.inf
            if plane_ax == i + 1:
                lo_x = c - cutoff
            elif plane_ax == -(i + 1):
                hi_x = c + cutoff
        else:
            lo_x, hi_x = c - ext[i] - cutoff, c + ext[i] + cutoff
        lo[i] = _bisect(a, lo_x, False)
        hi[i] = _bisect(a, hi_x, True)


@njit(nogil=True)
def _bisect(a, x, right):
    """``numpy.searchsorted(a, x, side="right" if right else "left")`` for a sorted 1-D
    ``a`` (NaN sorting last), by bisection: numba's own searchsorted takes seconds to
    compile, paid by a fresh install's first env."""
    lo, hi = 0, a.shape[0]
    if x != x:
        return hi
    while lo < hi:
        mid = (lo + hi) // 2
        if a[mid] < x or (right and a[mid] == x):
            lo = mid + 1
        else:
            hi = mid
    return lo


@njit(nogil=True, error_model="numpy")
def bayes_update(log, ll, new_log, p):
    """Eq. 2 in log space: new_log = normalised(log + ll), p = exp(new_log).
    Returns 0, or 1 if no cell has mass left, or 2 if ``ll`` holds NaN or +inf (the
    outputs are then meaningless)."""
    top = -np.inf
    for c in range(log.shape[0]):
        x = ll[c]
        if x != x or x == np.inf:
            return 2
        v = log[c] + x
        new_log[c] = v
        if v > top:
            top = v
    if not top > -np.inf:
        return 1
    total = 0.0
    for c in range(log.shape[0]):
        e = math.exp(new_log[c] - top)
        p[c] = e
        total += e
    lt = math.log(total)
    inv = 1.0 / total
    for c in range(log.shape[0]):
        new_log[c] = new_log[c] - top - lt
        p[c] *= inv
    return 0


@njit(nogil=True, error_model="numpy")
def tactile_factor(best, nterm, sensor, out):
    """out *= exp(Eqs. 10-11 log density) per cell, floored (the floor beyond the cutoff),
    for the surface distance ``best`` and the normal term ``nterm`` (|n_model - n|^2 of
    the best-aligned model normal) of each cell. ``sensor``: the tactile model
    (:attr:`nbt_envs.model.sensing.MeasurementModel.kernel_params`)."""
    cutoff, sp, sn, norm, floor = sensor[0], sensor[1], sensor[2], sensor[3], sensor[4]
    flat_b = best.reshape(-1)
    flat_n = nterm.reshape(-1)
    ef = math.exp(floor)
    # Two passes: the cells within the cutoff are listed first and scored after. In one
    # pass the compiler evaluates the exponential of every cell, taken or not (a select
    # in place of the branch), ten times the cost of the floor's pass.
    near = np.empty(flat_b.shape[0], dtype=np.int64)
    n_near = 0
    for c in range(flat_b.shape[0]):
        if abs(flat_b[c]) > cutoff:
            out[c] *= ef
        else:
            near[n_near] = c
            n_near += 1
    for t in range(n_near):
        c = near[t]
        out[c] *= math.exp(max(_density(flat_b[c], flat_n[c], sp, sn, norm), floor))


@njit(nogil=True, error_model="numpy")
def _distance_pass(kind, pos, R, size, z, ax0, ax1, ax2, lo, hi, best):
    """:func:`tactile_factor_all`'s first pass for one primitive: ``best`` (nx, ny, nz,
    one model's) lowered to the primitive's signed distance from ``z - x`` on its block."""
    for i in range(lo[0], hi[0]):
        for j in range(lo[1], hi[1]):
            for k in range(lo[2], hi[2]):
                wx = z[0] - ax0[i] - pos[0]
                wy = z[1] - ax1[j] - pos[1]
                wz = z[2] - ax2[k] - pos[2]
                px = wx * R[0, 0] + wy * R[1, 0] + wz * R[2, 0]
                py = wx * R[0, 1] + wy * R[1, 1] + wz * R[2, 1]
                pz = wx * R[0, 2] + wy * R[1, 2] + wz * R[2, 2]
                d = _sdf(kind, px, py, pz, size[0], size[1], size[2])[0]
                if d < best[i, j, k]:
                    best[i, j, k] = d


@njit(nogil=True, error_model="numpy")
def _normal_pass(kind, pos, R, size, z, n, ax0, ax1, ax2, lo, hi, cutoff, reach, window,
                 best, nterm):
    """:func:`tactile_factor_all`'s second pass for one primitive: ``nterm`` lowered to
    ``2 - 2 cos`` of the measured normal ``n`` with the primitive's best-aligned normal
    (:func:`_alignment`), on the cells of its block within ``cutoff`` whose union surface
    (``best``) is within ``reach`` of the primitive's."""
    # The measured normal in the primitive's frame.
    lnx = n[0] * R[0, 0] + n[1] * R[1, 0] + n[2] * R[2, 0]
    lny = n[0] * R[0, 1] + n[1] * R[1, 1] + n[2] * R[2, 1]
    lnz = n[0] * R[0, 2] + n[1] * R[1, 2] + n[2] * R[2, 2]
    theta = _arc(kind, size[0], window)
    for i in range(lo[0], hi[0]):
        for j in range(lo[1], hi[1]):
            for k in range(lo[2], hi[2]):
                if abs(best[i, j, k]) > cutoff:
                    continue          # at the floor whatever the normal
                wx = z[0] - ax0[i] - pos[0]
                wy = z[1] - ax1[j] - pos[1]
                wz = z[2] - ax2[k] - pos[2]
                px = wx * R[0, 0] + wy * R[1, 0] + wz * R[2, 0]
                py = wx * R[0, 1] + wy * R[1, 1] + wz * R[2, 1]
                pz = wx * R[0, 2] + wy * R[1, 2] + wz * R[2, 2]
                d, gx, gy, gz = _sdf(kind, px, py, pz, size[0], size[1], size[2])
                if d <= best[i, j, k] + reach:
                    c = _alignment(kind, px, py, pz, size[0], size[1], size[2], gx, gy, gz,
                                   lnx, lny, lnz, d, reach, theta)
                    t = max(2.0 - 2.0 * c, 0.0)
                    if t < nterm[i, j, k]:
                        nterm[i, j, k] = t


@njit(nogil=True, error_model="numpy")
def tactile_factor_all(prims, z, n, axes, sensor, best, nterm, out):
    """:func:`tactile_factor` for every model at once, on each primitive's block of cells
    (:func:`_block_bounds`), for the measured contact point ``z`` and unit normal ``n``.
    ``prims``: the packed primitives (:attr:`nbt_envs.model.primitives.PackedPrimitives.
    arrays`; ``owner[p]`` the model of primitive p); ``axes``: the grid's three axes;
    ``sensor``: the tactile model (:attr:`nbt_envs.model.sensing.MeasurementModel.
    kernel_params`). Pass 1: the distance from ``z - x`` to each model's union of
    primitives. Pass 2: the normal term, from the primitives whose surface is within the
    surface reach of the union's there (never a face buried in another primitive), each
    offering the normals of its faces, edges and curved sides near the point
    (:func:`_alignment`). ``best`` and ``nterm`` (M, nx, ny, nz) are scratch."""
    kinds, pos, rot, size, ext, plane_axis, owner = prims
    ax0, ax1, ax2 = axes
    cutoff, reach, window = sensor[0], sensor[5], sensor[6]
    best[:] = np.inf
    nterm[:] = np.inf
    lo = np.empty(3, np.int64)
    hi = np.empty(3, np.int64)
    # The two passes are separate loops, so that the first computes the distance alone
    # (the compiler drops the gradient it does not use); the same arithmetic either way.
    for p in range(kinds.shape[0]):
        _block_bounds(kinds[p], plane_axis[p], pos[p], ext[p], z, axes, cutoff, lo, hi)
        _distance_pass(kinds[p], pos[p], rot[p], size[p], z, ax0, ax1, ax2, lo, hi,
                       best[owner[p]])
    for p in range(kinds.shape[0]):
        _block_bounds(kinds[p], plane_axis[p], pos[p], ext[p], z, axes, cutoff, lo, hi)
        _normal_pass(kinds[p], pos[p], rot[p], size[p], z, n, ax0, ax1, ax2, lo, hi, cutoff,
                     reach, window, best[owner[p]], nterm[owner[p]])
    tactile_factor(best, nterm, sensor, out)


@njit(nogil=True, error_model="numpy")
def touch_update_q(log, p, q, q_lo, A, B, R, P, use_tactile, new_log, new_p):
    """The belief update of one touch in one pass over quantized travel: the contact
    term of cell c is the table value A[q_c - q_lo] (the window-averaged likelihood of
    the readings, see :func:`nbt_envs.model.sensing.step_weights`), times the tactile factor
    R[c], plus B[q_c - q_lo] times the phantom density P; then Eq. 2: new_p = p v / sum,
    new_log = log + log v - log sum (log space if the sum underflows). Returns 0, or 1 if
    no cell has mass left (outputs meaningless)."""
    total = 0.0
    top = -np.inf
    n = q.shape[0]
    # log v depends on the cell through (i, R[c]) only, and most cells share R[c] (those
    # beyond the tactile cutoff): each log is taken once per (i, R) met last at i.
    memo_r = np.full(A.shape[0], np.nan)
    memo_log = np.empty(A.shape[0])
    for c in range(n):
        i = q[c] - q_lo
        r = R[c] if use_tactile else 1.0
        v = A[i] * r + B[i] * P if use_tactile else A[i]
        if memo_r[i] == r:
            lv = memo_log[i]
        else:
            lv = math.log(v) if v > 0.0 else -np.inf
            memo_r[i] = r
            memo_log[i] = lv
        nl = log[c] + lv
        new_log[c] = nl
        if nl > top:
            top = nl
        w = p[c] * v
        new_p[c] = w
        total += w
    if not top > -np.inf:
        return 1
    if total > 0.0 and total < np.inf:
        lt = math.log(total)
        inv = 1.0 / total
        for c in range(n):
            new_log[c] -= lt
            new_p[c] *= inv
        return 0
    s = 0.0
    for c in range(n):
        e = math.exp(new_log[c] - top)
        new_p[c] = e
        s += e
    lt = math.log(s)
    for c in range(n):
        new_log[c] = new_log[c] - top - lt
        new_p[c] /= s
    return 0


@njit(nogil=True, error_model="numpy")
def smooth_axis(p, axis, share, out):
    """out = p convolved along axis ``axis`` + 1 of (models, nx, ny, nz) with [share,
    1 - 2 share, share], the edges reflected (``scipy.ndimage.convolve1d``, mode
    "nearest", whose arithmetic for a symmetric filter this repeats: equal bit for bit)."""
    M, X, Y, Z = p.shape
    w0 = 1.0 - 2.0 * share
    n = p.shape[axis + 1]
    for m in range(M):
        for i in range(X):
            for j in range(Y):
                for k in range(Z):
                    if axis == 0:
                        a, b = p[m, max(i - 1, 0), j, k], p[m, min(i + 1, n - 1), j, k]
                    elif axis == 1:
                        a, b = p[m, i, max(j - 1, 0), k], p[m, i, min(j + 1, n - 1), k]
                    else:
                        a, b = p[m, i, j, max(k - 1, 0)], p[m, i, j, min(k + 1, n - 1)]
                    out[m, i, j, k] = p[m, i, j, k] * w0 + (a + b) * share
