"""Compiled loops of the first-contact tables: the primitives' signed distance and ray
casts, where the lines of a plane's lattice first enter a union of primitives and the
reading class there, and the ranks of the reading codes (:mod:`nbt_envs.model.geometry`
and :mod:`nbt_envs.model.tables` call them; the numpy references are listed in
:mod:`nbt_envs.model._kernels`)."""

from __future__ import annotations

import math

import numpy as np

from nbt_envs._jit import njit

_BOX, _CYL, _CAP, _SPH, _PLANE = 0, 1, 2, 3, 4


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
    :func:`nbt_envs.model.primitives.projected_extent`."""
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
