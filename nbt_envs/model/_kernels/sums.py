"""Compiled loops of sums over the belief: entropy and gain terms, the belief's mass on
re-aimed tables' runs (start and path masks), shifted histograms and moments (the
information gains' and the planner's statistics), and the KL of a posterior (the
sampled information gain)."""

from __future__ import annotations

import math

import numpy as np

from nbt_envs._jit import njit

SKIPPED_MASS = 1e-15
"""The passes over re-aimed tables skip the z-rows of the belief that together hold less
than this mass (of 1): after a few touches most of the grid holds almost none."""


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
