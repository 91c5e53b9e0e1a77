"""Compiled (numba) inner loops of the belief update.

Each kernel has a plain numpy reference in the module that owns the concept, and
``tests/test_kernels.py`` holds each pair equal:

* :func:`_sdf`: :func:`nbt_envs.model.geometry.signed_distance` (closed forms per primitive);
* :func:`entry_lattice`: ``nbt_envs.model.geometry._entry_lattice_reference`` (where the lines
  of a plane's lattice first enter a union of primitives, by
  :func:`nbt_envs.model.geometry.ray_interval`);
* :func:`entry_reading`: ``nbt_envs.model.geometry._entry_reading_reference`` (the normal bin
  and the curvature where a line enters);
* :func:`_density`: :func:`nbt_envs.model.sensing.tactile_log_density` (Eqs. 10-11);
* :func:`_block_bounds`: :func:`nbt_envs.model.geometry.near_blocks`;
* :func:`_alignment`: :func:`nbt_envs.model.geometry.surface_alignment`;
* :func:`tactile_factor_all`: :func:`nbt_envs.model.geometry.surface_terms` then
  :func:`nbt_envs.model.sensing.tactile_log_density`;
* :func:`bayes_update`: :func:`nbt_envs.model.belief.bayes_reference`;
* :func:`touch_update_q`: :meth:`nbt_envs.model.inference.InferenceModel.log_likelihood` (Eq. 9
  integrated over each cell, :func:`nbt_envs.model.sensing.cell_contact_log_likelihood`) and
  :func:`nbt_envs.model.belief.bayes_reference`;
* :func:`entropy_nats`: the direct sum :func:`nbt_envs.model.belief.entropy_reference`;
* :func:`gain_terms`: the masked numpy expression of ``tests/test_kernels.py``;
* :func:`smooth_axis`: ``scipy.ndimage.convolve1d`` (the diffusion of Eq. 1);
* :func:`shifted_run_sums`: :func:`nbt_envs.model.inference.blocked_mass_reference` over the
  re-aimed tables, and :func:`run_sums_below` its decision against a limit;
* :func:`summed_volume`: cumulative sums along the three axes (numpy's ``cumsum``);
* :func:`code_ranks`: the ranks among the sorted distinct codes (``numpy.unique``);
* :func:`posterior_kl`: ``nbt_envs.model.sampled._kl`` (the KL of a posterior, by its
  definition).

One pass over the cells each, instead of a few dozen numpy passes.
"""

from __future__ import annotations

import math

import numpy as np

from nbt_envs._jit import njit

_BOX, _CYL, _CAP, _SPH, _PLANE = 0, 1, 2, 3, 4
SKIPPED_MASS = 1e-15
"""The passes over re-aimed tables skip the z-rows of the belief that together hold less
than this mass (of 1): after a few touches most of the grid holds almost none."""


@njit(nogil=True, error_model="numpy")
def _sdf(kind, px, py, pz, s0, s1, s2):
    """Signed distance and outward gradient (local frame) of one primitive."""
    if kind == _BOX:
        qx, qy, qz = abs(px) - s0, abs(py) - s1, abs(pz) - s2
        ox, oy, oz = max(qx, 0.0), max(qy, 0.0), max(qz, 0.0)
        inner = max(qx, max(qy, qz))
        if inner > 0:
            n = math.sqrt(ox * ox + oy * oy + oz * oz)
            gx, gy, gz = ox / max(n, 1e-12), oy / max(n, 1e-12), oz / max(n, 1e-12)
            d = n
        else:
            d = inner
            gx = gy = gz = 0.0
            if qx >= qy and qx >= qz:
                gx = 1.0
            elif qy >= qz:
                gy = 1.0
            else:
                gz = 1.0
        return (d, gx if px >= 0 else -gx, gy if py >= 0 else -gy, gz if pz >= 0 else -gz)
    if kind == _CYL:
        rho = math.sqrt(px * px + py * py)
        rx, ry = px / max(rho, 1e-12), py / max(rho, 1e-12)
        q0, q1 = rho - s0, abs(pz) - s1
        o0, o1 = max(q0, 0.0), max(q1, 0.0)
        inner = max(q0, q1)
        if inner > 0:
            n = math.sqrt(o0 * o0 + o1 * o1)
            w0, w1 = o0 / max(n, 1e-12), o1 / max(n, 1e-12)
            d = n
        else:
            d = inner
            w0, w1 = (1.0, 0.0) if q0 >= q1 else (0.0, 1.0)
        sz = -1.0 if pz < 0 else 1.0
        return d, rx * w0, ry * w0, w1 * sz
    if kind == _SPH:
        r = math.sqrt(px * px + py * py + pz * pz)
        r1 = max(r, 1e-12)
        return r - s0, px / r1, py / r1, pz / r1
    if kind == _CAP:
        a = min(max(pz, -s1), s1)
        vz = pz - a
        r = math.sqrt(px * px + py * py + vz * vz)
        r1 = max(r, 1e-12)
        return r - s0, px / r1, py / r1, vz / r1
    return pz, 0.0, 0.0, 1.0


_RAY_EPS = 1e-12
_INF = math.inf


@njit(nogil=True, error_model="numpy")
def _slab(p, d, h):
    """Interval of t with |p + t d| <= h."""
    if abs(d) > _RAY_EPS:
        t1 = (-h - p) / d
        t2 = (h - p) / d
        return min(t1, t2), max(t1, t2)
    if abs(p) <= h:
        return -_INF, _INF
    return _INF, -_INF


@njit(nogil=True, error_model="numpy")
def _disc(px, py, dx, dy, r):
    """Interval of t with |(px, py) + t (dx, dy)| <= r."""
    A = dx * dx + dy * dy
    C = px * px + py * py - r * r
    if A > _RAY_EPS:
        B = 2.0 * (px * dx + py * dy)
        disc = B * B - 4.0 * A * C
        if disc < 0:
            return _INF, -_INF
        sq = math.sqrt(disc)
        return (-B - sq) / (2 * A), (-B + sq) / (2 * A)
    if C <= 0:
        return -_INF, _INF
    return _INF, -_INF


@njit(nogil=True, error_model="numpy")
def _ball(px, py, pz, dx, dy, dz, r):
    """Interval of t with |p + t d| <= r (d a unit vector)."""
    B = 2.0 * (px * dx + py * dy + pz * dz)
    C = px * px + py * py + pz * pz - r * r
    disc = B * B - 4.0 * C
    if disc < 0:
        return _INF, -_INF
    sq = math.sqrt(disc)
    return 0.5 * (-B - sq), 0.5 * (-B + sq)


@njit(nogil=True, error_model="numpy")
def _ray(kind, px, py, pz, dx, dy, dz, s0, s1, s2):
    """(t_in, t_out) of the line p + t d through one primitive (local frame)."""
    if kind == _BOX:
        a0, b0 = _slab(px, dx, s0)
        a1, b1 = _slab(py, dy, s1)
        a2, b2 = _slab(pz, dz, s2)
        return max(a0, max(a1, a2)), min(b0, min(b1, b2))
    if kind == _CYL or kind == _CAP:
        rlo, rhi = _disc(px, py, dx, dy, s0)
        zlo, zhi = _slab(pz, dz, s1)
        lo, hi = max(rlo, zlo), min(rhi, zhi)
        if kind == _CYL:
            return lo, hi
        if lo > hi:
            lo, hi = _INF, -_INF
        blo, bhi = _ball(px, py, pz + s1, dx, dy, dz, s0)
        lo, hi = min(lo, blo), max(hi, bhi)
        blo, bhi = _ball(px, py, pz - s1, dx, dy, dz, s0)
        return min(lo, blo), max(hi, bhi)
    if kind == _SPH:
        return _ball(px, py, pz, dx, dy, dz, s0)
    # Plane: the half-space z <= 0.
    if dz < -_RAY_EPS:
        return -pz / dz, _INF
    if dz > _RAY_EPS:
        return -_INF, -pz / dz
    if pz <= 0:
        return -_INF, _INF
    return _INF, -_INF


@njit(nogil=True, error_model="numpy")
def _plane_extent(kind, R, size, ex, ey, ez):
    """Half-extent of a bounded primitive (rotation R) along the unit vector (ex, ey, ez):
    :func:`nbt_envs.model.geometry.projected_extent`."""
    c0 = abs(ex * R[0, 0] + ey * R[1, 0] + ez * R[2, 0])
    c1 = abs(ex * R[0, 1] + ey * R[1, 1] + ez * R[2, 1])
    c2 = abs(ex * R[0, 2] + ey * R[1, 2] + ez * R[2, 2])
    if kind == _BOX:
        return c0 * size[0] + c1 * size[1] + c2 * size[2]
    if kind == _SPH:
        return size[0]
    side = math.sqrt(max(0.0, 1.0 - c2 * c2))
    if kind == _CYL:
        return c2 * size[1] + side * size[0]
    return c2 * size[1] + size[0]


@njit(nogil=True, error_model="numpy")
def entry_lattice(kinds, pos, rot, size, e, a, k0, k1, res, behind, entry, owner):
    """The first entry of the lines (k0 + i) res e[0] + (k1 + j) res e[1] + t a into the
    union of the primitives: entry[i, j] the least t_in over them (:func:`_ray`; inf
    where every line misses or leaves before ``behind``), owner[i, j] the primitive it
    belongs to (the first of equals; -1 where none). Each bounded primitive is cast only
    over the lattice block its shadow covers (one lattice point of margin)."""
    n0, n1 = entry.shape
    for i in range(n0):
        for j in range(n1):
            entry[i, j] = _INF
            owner[i, j] = -1
    for g in range(kinds.shape[0]):
        k = kinds[g]
        R = rot[g]
        i0, i1, j0, j1 = 0, n0, 0, n1
        if k != _PLANE:
            c0 = pos[g, 0] * e[0, 0] + pos[g, 1] * e[0, 1] + pos[g, 2] * e[0, 2]
            c1 = pos[g, 0] * e[1, 0] + pos[g, 1] * e[1, 1] + pos[g, 2] * e[1, 2]
            r0 = _plane_extent(k, R, size[g], e[0, 0], e[0, 1], e[0, 2]) + res
            r1 = _plane_extent(k, R, size[g], e[1, 0], e[1, 1], e[1, 2]) + res
            i0 = max(0, math.floor((c0 - r0) / res) - k0 - 1)
            i1 = min(n0, math.ceil((c0 + r0) / res) - k0 + 2)
            j0 = max(0, math.floor((c1 - r1) / res) - k1 - 1)
            j1 = min(n1, math.ceil((c1 + r1) / res) - k1 + 2)
        d0 = R[0, 0] * a[0] + R[1, 0] * a[1] + R[2, 0] * a[2]
        d1 = R[0, 1] * a[0] + R[1, 1] * a[1] + R[2, 1] * a[2]
        d2 = R[0, 2] * a[0] + R[1, 2] * a[1] + R[2, 2] * a[2]
        for i in range(i0, i1):
            u = (k0 + i) * res
            for j in range(j0, j1):
                v = (k1 + j) * res
                ox = u * e[0, 0] + v * e[1, 0] - pos[g, 0]
                oy = u * e[0, 1] + v * e[1, 1] - pos[g, 1]
                oz = u * e[0, 2] + v * e[1, 2] - pos[g, 2]
                px = ox * R[0, 0] + oy * R[1, 0] + oz * R[2, 0]
                py = ox * R[0, 1] + oy * R[1, 1] + oz * R[2, 1]
                pz = ox * R[0, 2] + oy * R[1, 2] + oz * R[2, 2]
                lo, hi = _ray(k, px, py, pz, d0, d1, d2, size[g, 0], size[g, 1], size[g, 2])
                if lo <= hi and hi >= behind and lo < entry[i, j]:
                    entry[i, j] = lo
                    owner[i, j] = g


@njit(nogil=True, error_model="numpy")
def entry_reading(kinds, pos, rot, size, owner, pu, pv, t, e, a, dirs, curved_cos, nbin,
                  curved):
    """At the lattice points (pu[q], pv[q]) whose line enters primitive ``owner[q]`` at
    ``t[q]``: nbin[q] the direction of ``dirs`` nearest the outward normal there (the first
    of equals), curved[q] whether the surface is curved along ``e[0]`` (bit 1) and ``e[1]``
    (bit 2); -1 and 0 where no line enters."""
    for q in range(owner.shape[0]):
        g = owner[q]
        if g < 0 or not math.isfinite(t[q]):
            nbin[q] = -1
            curved[q] = 0
            continue
        k = kinds[g]
        wx = pu[q] * e[0, 0] + pv[q] * e[1, 0] + t[q] * a[0] - pos[g, 0]
        wy = pu[q] * e[0, 1] + pv[q] * e[1, 1] + t[q] * a[1] - pos[g, 1]
        wz = pu[q] * e[0, 2] + pv[q] * e[1, 2] + t[q] * a[2] - pos[g, 2]
        R = rot[g]
        px = wx * R[0, 0] + wy * R[1, 0] + wz * R[2, 0]
        py = wx * R[0, 1] + wy * R[1, 1] + wz * R[2, 1]
        pz = wx * R[0, 2] + wy * R[1, 2] + wz * R[2, 2]
        _, gx, gy, gz = _sdf(k, px, py, pz, size[g, 0], size[g, 1], size[g, 2])
        nx = R[0, 0] * gx + R[0, 1] * gy + R[0, 2] * gz
        ny = R[1, 0] * gx + R[1, 1] * gy + R[1, 2] * gz
        nz = R[2, 0] * gx + R[2, 1] * gy + R[2, 2] * gz
        best, arg = -_INF, 0
        for b in range(dirs.shape[0]):
            c = nx * dirs[b, 0] + ny * dirs[b, 1] + nz * dirs[b, 2]
            if c > best:
                best, arg = c, b
        nbin[q] = arg
        flags = 0
        if k == _CYL or k == _CAP or k == _SPH:
            if k == _CAP:
                side = abs(pz) <= size[g, 1]
            else:
                side = abs(gz) < 0.5
            cap = k == _CAP and not side
            for bit in range(2):
                across = abs(e[bit, 0] * R[0, 2] + e[bit, 1] * R[1, 2]
                             + e[bit, 2] * R[2, 2]) <= curved_cos
                if k == _SPH or (side and across) or cap:
                    flags |= bit + 1
        curved[q] = flags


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
def tactile_factor(best, nterm, cutoff, sp, sn, norm, floor, out):
    """out *= exp(Eqs. 10-11 log density) per cell, floored (the floor beyond the cutoff),
    for the surface distance ``best`` and the normal term ``nterm`` (|n_model - n|^2 of
    the best-aligned model normal) of each cell."""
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
def tactile_factor_all(kinds, pos, rot, size, ext, plane_axis, owner, z, n, ax0, ax1, ax2,
                       cutoff, sp, sn, norm, floor, reach, window, best, nterm, out):
    """:func:`tactile_factor` for every model at once (``owner[p]``: the model of primitive
    p), on each primitive's block of cells (:func:`_block_bounds`). Pass 1: the distance
    from ``z - x`` to each model's union of primitives. Pass 2: the normal term, from the
    primitives whose surface is within ``reach`` of the union's there (never a face
    buried in another primitive), each offering the normals of its faces, edges and curved
    sides near the point (:func:`_alignment`). ``best`` and ``nterm`` (M, nx, ny, nz) are
    scratch."""
    best[:] = np.inf
    nterm[:] = np.inf
    axes = (ax0, ax1, ax2)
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
    tactile_factor(best, nterm, cutoff, sp, sn, norm, floor, out)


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


@njit(nogil=True, error_model="numpy")
def gain_terms(p, log, before, out):
    """out[:n] = p * (log - before) over the cells with p > 0, in order; returns n (the
    terms of :meth:`nbt_envs.model.belief.Belief.gain_bits`, summed by numpy)."""
    n = 0
    for c in range(p.shape[0]):
        if p[c] > 0.0:
            out[n] = p[c] * (log[c] - before[c])
            n += 1
    return n


@njit(nogil=True, error_model="numpy")
def entropy_nats(p, log):
    """-sum p log p over the cells with p > 0 (``log`` = log p)."""
    h = 0.0
    for i in range(p.size):
        if p[i] > 0.0:
            h -= p[i] * log[i]
    return h


@njit(nogil=True, error_model="numpy")
def _z_prefix(p):
    """The z-prefix sums of ``p`` (models, nx, ny, nz) per z-row, (rows, nz + 1), and the
    rows that together hold more than SKIPPED_MASS (their (m, i, j), in order, and their
    number): what :func:`shifted_run_sums` reads."""
    M, nx, ny, nz = p.shape
    c = np.empty((M * nx * ny, nz + 1))
    live = np.empty((M * nx * ny, 3), dtype=np.int64)
    floor = SKIPPED_MASS / (M * nx * ny)
    n_live = 0
    for m in range(M):
        for i in range(nx):
            for j in range(ny):
                acc = 0.0
                t = n_live
                c[t, 0] = 0.0
                for k in range(nz):
                    acc += p[m, i, j, k]
                    c[t, k + 1] = acc
                if acc > floor:
                    live[t, 0] = m
                    live[t, 1] = i
                    live[t, 2] = j
                    n_live += 1
    return c, live, n_live


@njit(nogil=True, error_model="numpy")
def _run_sum(c, live, n_live, nz, X, Y, l0, l1, l2, base, row_ptr, z0s, z1s):
    """One template's term of :func:`shifted_run_sums`."""
    s = 0.0
    for t in range(n_live):
        r = base + (live[t, 0] * X + live[t, 1] + l0) * Y + live[t, 2] + l1
        for q in range(row_ptr[r], row_ptr[r + 1]):
            z0 = max(z0s[q] - l2, 0)
            z1 = min(z1s[q] - l2, nz)
            if z0 < z1:
                s += c[t, z1] - c[t, z0]
    return s


@njit(nogil=True, error_model="numpy")
def shifted_run_sums(p, dims, lo, row_base, row_ptr, z0s, z1s, out):
    """out[a] = the mass of ``p`` (models, nx, ny, nz) on the cells where template a,
    re-aimed, starts in contact. Its blocked cells are runs along z of its extended table
    (z-row r = row_base[a] + (m X + X') Y + Y' of the (models, X, Y, Z) = dims[a] table
    has the runs row_ptr[r]:row_ptr[r + 1] over [z0s, z1s)); the grid reads the table
    from offset ``lo[a]`` = extent - shift. Through one prefix sum of p along z: one
    subtraction per run inside the window, and none for the z-rows of the belief that
    together hold less than SKIPPED_MASS (the cost follows the belief's support).
    Differs from a direct sum by at most SKIPPED_MASS plus about nz * eps * sum(p)."""
    nz = p.shape[3]
    c, live, n_live = _z_prefix(p)
    for a in range(out.size):
        out[a] = _run_sum(c, live, n_live, nz, dims[a, 0], dims[a, 1], lo[a, 0], lo[a, 1],
                          lo[a, 2], row_base[a], row_ptr, z0s, z1s)


BOUND_MARGIN = 1e-12
""":func:`run_sums_below` decides a template by its box bound only when the bound is this
far below the limit: far more than the rounding of either sum (about nz * eps)."""


@njit(nogil=True, error_model="numpy")
def blocked_boxes(dims, n_models, row_base, row_ptr, z0s, z1s, boxes):
    """boxes[a, m] = (x0, x1, y0, y1, z0, z1): the bounding box (half-open, in the
    coordinates of template a's extended table) of its blocked runs for model m, from
    the z-runs of :func:`shifted_run_sums`; x0 >= x1 where the model has none."""
    for a in range(dims.shape[0]):
        X, Y = dims[a, 0], dims[a, 1]
        for m in range(n_models):
            boxes[a, m, 0] = X
            boxes[a, m, 1] = 0
            boxes[a, m, 2] = Y
            boxes[a, m, 3] = 0
            boxes[a, m, 4] = dims[a, 2]
            boxes[a, m, 5] = 0
            for x in range(X):
                for y in range(Y):
                    r = row_base[a] + (m * X + x) * Y + y
                    for q in range(row_ptr[r], row_ptr[r + 1]):
                        boxes[a, m, 0] = min(boxes[a, m, 0], x)
                        boxes[a, m, 1] = max(boxes[a, m, 1], x + 1)
                        boxes[a, m, 2] = min(boxes[a, m, 2], y)
                        boxes[a, m, 3] = max(boxes[a, m, 3], y + 1)
                        boxes[a, m, 4] = min(boxes[a, m, 4], z0s[q])
                        boxes[a, m, 5] = max(boxes[a, m, 5], z1s[q])


@njit(nogil=True, error_model="numpy")
def summed_volume(p, S):
    """S[m, i, j, k] = the sum of p[m, :i, :j, :k] (S: (models, nx + 1, ny + 1, nz + 1))."""
    M, nx, ny, nz = p.shape
    for m in range(M):
        for i in range(nx + 1):
            for j in range(ny + 1):
                S[m, i, j, 0] = 0.0
        for j in range(ny + 1):
            for k in range(nz + 1):
                S[m, 0, j, k] = 0.0
        for i in range(nx + 1):
            for k in range(nz + 1):
                S[m, i, 0, k] = 0.0
        for i in range(nx):
            for j in range(ny):
                acc = 0.0
                for k in range(nz):
                    acc += p[m, i, j, k]
                    S[m, i + 1, j + 1, k + 1] = (acc + S[m, i, j + 1, k + 1]
                                                 + S[m, i + 1, j, k + 1] - S[m, i, j, k + 1])


@njit(nogil=True, error_model="numpy")
def run_sums_below(p, dims, lo, row_base, row_ptr, z0s, z1s, boxes, limit, S, out):
    """out[a] = (:func:`shifted_run_sums`' mass of template a) <= ``limit``, the same
    decision for every template. A template whose blocked boxes (:func:`blocked_boxes`,
    re-aimed and clipped to the grid) hold at most ``limit - BOUND_MARGIN`` of ``p``
    (from its summed volume, ``S`` scratch) is below without its runs being summed; the
    others are summed exactly as there."""
    M, nx, ny, nz = p.shape
    summed_volume(p, S)
    need = np.zeros(out.size, dtype=np.bool_)
    for a in range(out.size):
        bound = 0.0
        for m in range(M):
            x0 = max(boxes[a, m, 0] - lo[a, 0], 0)
            x1 = min(boxes[a, m, 1] - lo[a, 0], nx)
            y0 = max(boxes[a, m, 2] - lo[a, 1], 0)
            y1 = min(boxes[a, m, 3] - lo[a, 1], ny)
            z0 = max(boxes[a, m, 4] - lo[a, 2], 0)
            z1 = min(boxes[a, m, 5] - lo[a, 2], nz)
            if x0 < x1 and y0 < y1 and z0 < z1:
                bound += (S[m, x1, y1, z1] - S[m, x0, y1, z1] - S[m, x1, y0, z1]
                          - S[m, x1, y1, z0] + S[m, x0, y0, z1] + S[m, x0, y1, z0]
                          + S[m, x1, y0, z0] - S[m, x0, y0, z0])
        if bound <= limit - BOUND_MARGIN:
            out[a] = True
        else:
            need[a] = True
    if not need.any():
        return
    c, live, n_live = _z_prefix(p)
    for a in range(out.size):
        if need[a]:
            s = _run_sum(c, live, n_live, nz, dims[a, 0], dims[a, 1], lo[a, 0], lo[a, 1],
                         lo[a, 2], row_base[a], row_ptr, z0s, z1s)
            out[a] = s <= limit


_WAYS = 8
"""Interleaved sub-histograms: neighbouring cells often share a bin, and one accumulator
per cell of a group of eight avoids waiting on the previous add."""


@njit(nogil=True)
def shifted_histogram(flat, start, X, Y, Z, l0, l1, l2, q_lo, p, live, tmp, row):
    """row[q - q_lo] = the mass of ``p`` (models, nx, ny, nz) per quantized travel of one
    re-aimed template, read from its extended table (``flat[start:]``, (models, X, Y, Z))
    at offset (l0, l1, l2): the same as a histogram over the sliced table. ``live``
    (models, nx, ny) marks the z-rows holding mass (the others are skipped); ``tmp``
    (_WAYS, bins) is scratch."""
    M, nx, ny, nz = p.shape
    tmp[:] = 0.0
    for m in range(M):
        for i in range(nx):
            for j in range(ny):
                if live[m, i, j] == 0:
                    continue
                o = start + ((m * X + i + l0) * Y + j + l1) * Z + l2
                k = 0
                while k + _WAYS <= nz:
                    for w in range(_WAYS):
                        tmp[w, flat[o + k + w] - q_lo] += p[m, i, j, k + w]
                    k += _WAYS
                while k < nz:
                    tmp[0, flat[o + k] - q_lo] += p[m, i, j, k]
                    k += 1
    for b in range(row.shape[0]):
        acc = 0.0
        for w in range(_WAYS):
            acc += tmp[w, b]
        row[b] = acc


@njit(nogil=True)
def shifted_moments(flat, start, X, Y, Z, l0, l1, l2, q_lo, p, live, ax, ay, az, out):
    """Per quantized travel of one re-aimed template (read like :func:`shifted_histogram`),
    the belief's sufficient statistics: out[q - q_lo] = (mass, the sums of p x, p y, p z,
    p xx, p xy, p xz, p yy, p yz, p zz, then the mass of each model), with (x, y, z) the
    cell's offsets ``ax[i], ay[j], az[k]``. A posterior that reweights the cells by a
    function of their travel has its mean, covariance and model masses as a weighted sum
    of these rows. ``live`` as in :func:`shifted_histogram`; ``out`` (bins, 10 + models)."""
    M, nx, ny, nz = p.shape
    out[:] = 0.0
    for m in range(M):
        for i in range(nx):
            x = ax[i]
            for j in range(ny):
                if live[m, i, j] == 0:
                    continue
                y = ay[j]
                o = start + ((m * X + i + l0) * Y + j + l1) * Z + l2
                for k in range(nz):
                    w = p[m, i, j, k]
                    if w == 0.0:
                        continue
                    z = az[k]
                    r = flat[o + k] - q_lo
                    out[r, 0] += w
                    wx, wy, wz = w * x, w * y, w * z
                    out[r, 1] += wx
                    out[r, 2] += wy
                    out[r, 3] += wz
                    out[r, 4] += wx * x
                    out[r, 5] += wx * y
                    out[r, 6] += wx * z
                    out[r, 7] += wy * y
                    out[r, 8] += wy * z
                    out[r, 9] += wz * z
                    out[r, 10 + m] += w


@njit(nogil=True)
def shifted_moments_many(flat, starts, dims, lo, which, q_lo, p, live, ax, ay, az, out):
    """:func:`shifted_moments` of the templates ``which`` (read from offsets ``lo``, (K,
    3)) into ``out[n]`` for the n-th of them: one call for a node of a search."""
    for n in range(which.shape[0]):
        a = which[n]
        shifted_moments(flat, starts[a], dims[a, 0], dims[a, 1], dims[a, 2], lo[a, 0],
                        lo[a, 1], lo[a, 2], q_lo, p, live, ax, ay, az, out[n])


@njit(nogil=True)
def _window_argmin(entry, r0, r1, iu, iv, ia, ja, val):
    """:func:`window_argmin`: monotone deques along the rows (over the columns the queries
    need, storing the queried columns only), then along those columns."""
    n0, n1 = entry.shape
    nq = iu.shape[0]
    if nq == 0:
        return
    i_lo, i_hi, j_lo, j_hi = n0, 0, n1, 0
    for q in range(nq):
        i_lo, i_hi = min(i_lo, iu[q]), max(i_hi, iu[q])
        j_lo, j_hi = min(j_lo, iv[q]), max(j_hi, iv[q])
    i_lo, i_hi = max(0, i_lo - r0), min(n0, i_hi + r0 + 1)
    j_lo, j_hi = max(0, j_lo - r1), min(n1, j_hi + r1 + 1)
    col = np.full(n1, -1, dtype=np.int64)          # queried column -> its slot
    nc = 0
    for q in range(nq):
        if col[iv[q]] < 0:
            col[iv[q]] = nc
            nc += 1
    rows = i_hi - i_lo
    m1 = np.empty((nc, rows))                       # row minimum over each queried column's
    a1 = np.empty((nc, rows), dtype=np.int64)       # window, and the first column holding it
    dq = np.empty(max(j_hi - j_lo, rows), dtype=np.int64)
    for i in range(i_lo, i_hi):
        row = entry[i]
        head, tail, nxt = 0, 0, j_lo
        for j in range(j_lo, j_hi):
            hi = min(j_hi - 1, j + r1)
            while nxt <= hi:
                x = row[nxt]
                while tail > head and row[dq[tail - 1]] > x:
                    tail -= 1
                dq[tail] = nxt
                tail += 1
                nxt += 1
            while dq[head] < j - r1:
                head += 1
            c = col[j]
            if c >= 0:
                m1[c, i - i_lo] = row[dq[head]]
                a1[c, i - i_lo] = dq[head]
    best = np.empty((nc, rows), dtype=np.int64)     # per queried column: the first row
    for c in range(nc):                             # holding the window's minimum
        m = m1[c]
        head, tail, nxt = 0, 0, 0
        for r in range(rows):
            hi = min(rows - 1, r + r0)
            while nxt <= hi:
                x = m[nxt]
                while tail > head and m[dq[tail - 1]] > x:
                    tail -= 1
                dq[tail] = nxt
                tail += 1
                nxt += 1
            while dq[head] < r - r0:
                head += 1
            best[c, r] = dq[head]
    for q in range(nq):
        c = col[iv[q]]
        b = best[c, iu[q] - i_lo]
        ia[q] = b + i_lo
        ja[q] = a1[c, b]
        val[q] = m1[c, b]


@njit(nogil=True)
def distinct_points(iu, iv, n1, mark, at, first):
    """The distinct lattice points among (iu[q], iv[q]) of a lattice with ``n1`` columns,
    in order of first appearance: returns their number d, ``first[:d]`` the query that
    first names each, ``at[q]`` the index of query q's point among them. ``mark`` (the
    lattice's size, all -1) is scratch, left as it was."""
    d = 0
    for q in range(iu.shape[0]):
        key = iu[q] * n1 + iv[q]
        k = mark[key]
        if k < 0:
            mark[key] = d
            first[d] = q
            k = d
            d += 1
        at[q] = k
    for s in range(d):
        q = first[s]
        mark[iu[q] * n1 + iv[q]] = -1
    return d


def window_argmin(entry: np.ndarray, r0: int, r1: int, iu, iv):
    """Per query (iu[q], iv[q]): the lattice point where ``entry`` is least over the window
    [iu - r0, iu + r0] x [iv - r1, iv + r1] (clipped to the lattice; of the rows holding
    the minimum the first, in it the first point), as index arrays (ia, ja), and that
    minimum: ``scipy.ndimage.minimum_filter(entry, (2 r0 + 1, 2 r1 + 1))`` at the query.
    Monotone deques along rows and (for the queried columns) along columns: O(lattice)
    whatever the window."""
    iu = np.ascontiguousarray(iu, dtype=np.int64)
    iv = np.ascontiguousarray(iv, dtype=np.int64)
    ia, ja = np.empty_like(iu), np.empty_like(iv)
    val = np.empty(len(iu))
    _window_argmin(np.ascontiguousarray(entry, dtype=float), int(r0), int(r1), iu, iv, ia, ja,
                   val)
    return ia, ja, val


@njit(nogil=True)
def code_ranks(codes, most, ids):
    """The number of distinct non-negative ``codes``, and (when it is at most ``most``)
    ids[i] = the rank of codes[i] among them (0 where codes[i] < 0): a bitmap over
    0..max(codes), then one count along it. The ranks are left unwritten past ``most``
    (the caller codes again)."""
    top = -1
    for c in codes:
        top = max(top, c)
    present = np.zeros(top + 1, dtype=np.uint8)
    for c in codes:
        if c >= 0:
            present[c] = 1
    rank = np.empty(top + 1, dtype=np.int32)
    n = 0
    for k in range(top + 1):
        if present[k]:
            rank[k] = n
            n += 1
    if n > most:
        return n
    for i in range(codes.shape[0]):
        ids[i] = rank[codes[i]] if codes[i] >= 0 else 0
    return n


@njit(nogil=True)
def posterior_kl(p, q, a_col, b_col, R, floor, far, model_of, zm):
    """KL (nats) of the posterior p * L / Z from p, L = a_col[q] * R + b_col[q] * floor per
    cell (the update's likelihood of one stop and reading), in one pass: (1/Z) sum p L
    log L - log Z. The cells whose R is ``far`` (the tactile factor of a cell beyond the
    cutoff) have L per travel bin, its log taken once per bin. ``zm`` (models,) receives
    sum p L per model (``model_of``: each cell's). 0 when no cell has likelihood."""
    n_q = a_col.shape[0]
    lf = np.empty(n_q)
    lflog = np.empty(n_q)
    for k in range(n_q):
        v = a_col[k] * far + b_col[k] * floor
        lf[k] = v
        lflog[k] = v * math.log(v) if v > 0.0 else 0.0
    zm[:] = 0.0
    S = 0.0
    for i in range(p.shape[0]):
        w = p[i]
        if w <= 0.0:
            continue
        k = q[i]
        if R[i] == far:
            zm[model_of[i]] += w * lf[k]
            S += w * lflog[k]
            continue
        L = a_col[k] * R[i] + b_col[k] * floor
        if L > 0.0:
            zm[model_of[i]] += w * L
            S += w * L * math.log(L)
    Z = 0.0
    for m in range(zm.shape[0]):
        Z += zm[m]
    if Z <= 0.0:
        return 0.0
    return max(S / Z - math.log(Z), 0.0)
