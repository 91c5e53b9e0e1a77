"""Compiled loops of the exact information gains (:class:`nbt_envs.model.information.
InformationGain`, tested against its plain-loop reference): per candidate, the belief's
histogram over quantized travel (and reading class) at the current aim, through the
sparse step weights and the outcome matrices of the sensor model, to the entropy of the
outcome less the belief-weighted entropy given the travel."""

from __future__ import annotations

import math

import numpy as np

from nbt_envs._jit import njit
from nbt_envs.model._kernels.sums import _WAYS, SKIPPED_MASS, shifted_histogram


@njit(nogil=True)
def live_rows(p):
    """(models, nx, ny) uint8: the z-rows of the belief ``p`` that hold more than their
    share of SKIPPED_MASS (the scoring passes skip the others)."""
    Mm, nx, ny, nz = p.shape
    live = np.zeros((Mm, nx, ny), dtype=np.uint8)
    floor = SKIPPED_MASS / (Mm * nx * ny)
    for m in range(Mm):
        for i in range(nx):
            for j in range(ny):
                acc = 0.0
                for k in range(nz):
                    acc += p[m, i, j, k]
                live[m, i, j] = acc > floor
    return live


@njit(nogil=True)
def scores_contact(flat, starts, dims, lo, q_lo, p, k_lo, kw, M, H_rows, hist, out):
    """IG (nats) of every candidate: its q-histogram (read from its extended table at its
    current aim, :func:`nbt_envs.model._kernels.shifted_histogram`), the step histogram through
    the sparse step weights (k_lo[a, q] and kw[a, q, :]), p(o) through M, minus the
    belief-weighted outcome entropy H_rows[a, q]. The z-rows of the belief holding less than
    SKIPPED_MASS together are left out (the IG moves by about that much)."""
    K = starts.shape[0] - 1
    n_bins = hist.shape[1]
    T1 = M.shape[0]
    hk = np.empty(T1)
    live = live_rows(p)
    tmp = np.empty((_WAYS, n_bins))
    for a in range(K):
        row = hist[a]
        shifted_histogram(flat, starts[a], dims[a, 0], dims[a, 1], dims[a, 2], lo[a, 0],
                          lo[a, 1], lo[a, 2], q_lo, p, live, tmp, row)
        hk[:] = 0.0
        cond = 0.0
        for q in range(n_bins):
            h = row[q]
            if h == 0.0:
                continue
            cond += h * H_rows[a, q]
            base = k_lo[a, q]
            for j in range(kw.shape[2]):
                w = kw[a, q, j]
                if w != 0.0:
                    hk[base + j] += h * w
        H = 0.0
        for o in range(T1):
            po = 0.0
            for k in range(T1):
                po += hk[k] * M[k, o]
            if po > 0.0:
                H -= po * math.log(po)
        out[a] = max(H - cond, 0.0)


@njit(nogil=True)
def _joint_pairs(flat, rflat, start, dims, lo, q_lo, p, live, joint, pairs):
    """The belief's joint histogram over (quantized travel q, reading class f) of one
    candidate at its aim (its extended table from ``start``, ``dims`` and ``lo`` its row of
    the tables' dims and offsets), added into ``joint``; returns how many bins it touched,
    listed in ``pairs`` as q * F + f."""
    Fmax = joint.shape[1]
    Mm, nx, ny, nz = p.shape
    X, Y, Z = dims[0], dims[1], dims[2]
    l0, l1, l2 = lo[0], lo[1], lo[2]
    n_pairs = 0
    for m in range(Mm):
        for i in range(nx):
            for j in range(ny):
                if live[m, i, j] == 0:
                    continue
                o = start + ((m * X + i + l0) * Y + j + l1) * Z + l2
                for k in range(nz):
                    w = p[m, i, j, k]
                    if w == 0.0:
                        continue
                    q = flat[o + k] - q_lo
                    f = rflat[o + k]
                    if joint[q, f] == 0.0:
                        pairs[n_pairs] = q * Fmax + f
                        n_pairs += 1
                    joint[q, f] += w
    return n_pairs


@njit(nogil=True)
def _to_steps(k_lo, kw, H_rows, n_pairs, pairs, joint, hk, hq, hkf, active, seen):
    """The touched bins of :func:`_joint_pairs` (cleared from ``joint``) through one
    candidate's sparse step weights (its rows ``k_lo``, ``kw`` and ``H_rows``): the first-
    contact step histogram ``hk`` and per class ``hkf[f]``, the classes met listed in
    ``active``. Returns (the number of classes met, the lowest and highest step with
    weight, the belief-weighted entropy given the travel)."""
    Fmax = joint.shape[1]
    hk[:] = 0.0
    n_act = 0
    kmin = hk.shape[0]
    kmax = -1
    for t in range(n_pairs):
        q = pairs[t] // Fmax
        f = pairs[t] - q * Fmax
        h = joint[q, f]
        joint[q, f] = 0.0
        if seen[f] == 0:
            seen[f] = 1
            active[n_act] = f
            n_act += 1
            hkf[f, :] = 0.0
        hq[q] += h
        base = k_lo[q]
        for j in range(kw.shape[1]):
            w = kw[q, j]
            if w != 0.0:
                hkf[f, base + j] += h * w
                hk[base + j] += h * w
                if base + j < kmin:
                    kmin = base + j
                if base + j > kmax:
                    kmax = base + j
    cond = 0.0
    for t in range(n_pairs):
        q = pairs[t] // Fmax
        if hq[q] != 0.0:
            cond += hq[q] * H_rows[q]
            hq[q] = 0.0
    for t in range(n_act):
        seen[active[t]] = 0
    return n_act, kmin, kmax, cond


@njit(nogil=True)
def _reading_entropy(F, n_act, active, kmin, kmax, hk, hkf, M_in, M_out, M_end, band, xf):
    """Entropy (nats) of the whole outcome of one candidate with ``F`` reading classes:
    p(o, f) through the split outcome matrix (real contacts ``M_in`` within ``band`` steps
    of the diagonal, false positives ``M_out`` spread over the F classes, ``M_end`` the
    end reached); a class no real contact reaches has the false positives' share."""
    T = M_in.shape[0] - 1
    H = 0.0
    for o in range(T):
        b = 0.0
        for k in range(max(kmin, o + 1), kmax + 1):
            b += hk[k] * M_out[k, o]
        b /= F
        k0 = max(kmin, o - band)
        k1 = min(kmax, o)
        if k0 > k1:                       # no real contact can stop here
            if b > 0.0:
                H -= F * b * math.log(b)
            continue
        for t in range(n_act):
            xf[t] = b
        for k in range(k0, k1 + 1):
            mk = M_in[k, o]
            for t in range(n_act):
                xf[t] += hkf[active[t], k] * mk
        for t in range(n_act):
            x = xf[t]
            if x > 0.0:
                H -= x * math.log(x)
        if b > 0.0:
            H -= (F - n_act) * b * math.log(b)
    pe = 0.0
    for k in range(kmin, kmax + 1):
        pe += hk[k] * M_end[k]
    if pe > 0.0:
        H -= pe * math.log(pe)
    return H


@njit(nogil=True)
def scores_reading(flat, rflat, starts, dims, lo, q_lo, p, k_lo, kw, M_in, M_out, M_end,
                   n_read, band, H_rows, joint, pairs, hkf, out):
    """IG (nats) of every candidate's whole reading (stop step and reading class): the
    belief's joint histogram over (quantized travel, class) at the current aim
    (:func:`_joint_pairs`), through the sparse step weights into (class, first-contact
    step) (:func:`_to_steps`), the entropy of p(o, f) (:func:`_reading_entropy`; ``band``:
    steps of M_in below the diagonal that carry weight, beyond which beta ** band is below
    1e-18), minus the belief-weighted entropy H_rows[a, q]. Z-rows holding <
    SKIPPED_MASS are skipped."""
    K = starts.shape[0] - 1
    Fmax = joint.shape[1]
    T1 = M_in.shape[0]
    live = live_rows(p)
    hk = np.empty(T1)
    hq = np.zeros(joint.shape[0])
    xf = np.empty(Fmax)
    active = np.empty(Fmax, dtype=np.int64)
    seen = np.zeros(Fmax, dtype=np.uint8)
    for a in range(K):
        n_pairs = _joint_pairs(flat, rflat, starts[a], dims[a], lo[a], q_lo, p, live, joint,
                               pairs)
        n_act, kmin, kmax, cond = _to_steps(k_lo[a], kw[a], H_rows[a], n_pairs, pairs, joint,
                                            hk, hq, hkf, active, seen)
        H = _reading_entropy(n_read[a], n_act, active, kmin, kmax, hk, hkf, M_in, M_out,
                             M_end, band, xf)
        out[a] = max(H - cond, 0.0)
