"""The reading classes of a tactile reading (the whole-reading information gain's
outcomes): the normal's direction bin (:data:`NORMAL_BINS` Fibonacci directions), and on a
curved side the contact's position bin on the hand's face (:data:`READING_BIN`), packed
into one integer code per first contact; and the reading at a lattice line's entry into
the object (numpy reference of the compiled :func:`nbt_envs.model._kernels.entry_reading`).
"""

from __future__ import annotations

import numpy as np

from nbt_envs.model._kernels import entry_reading
from nbt_envs.model.primitives import G, local_sdf

CURVED_COS = 0.7
"""A surface counts as curved along a face axis at this |cos| to its generator or less."""


def entry_reading_of(rays, owner, pu, pv, t, e, a):
    """:func:`_entry_reading_reference` compiled (:func:`nbt_envs.model._kernels.entry_reading`),
    the primitives packed (:func:`_ray_primitives`)."""
    n = len(owner)
    nbin = np.empty(n, dtype=np.int64)
    curved = np.empty(n, dtype=np.int64)
    entry_reading(*rays, np.ascontiguousarray(owner, dtype=np.int64), np.ascontiguousarray(pu),
                  np.ascontiguousarray(pv), np.ascontiguousarray(t, dtype=float),
                  np.ascontiguousarray(e), np.ascontiguousarray(a), NORMAL_DIRECTIONS,
                  CURVED_COS, nbin, curved)
    return nbin, curved


def _entry_reading_reference(prims, owner, pu, pv, t, e, a):
    """At lattice points (pu, pv) whose line enters primitive ``owner`` at ``t``: the
    :func:`normal_bin` of the outward normal there and whether the surface is curved
    along ``e[0]`` (bit 1) and ``e[1]`` (bit 2) (-1 and 0 where no line enters). The
    numpy reference of :func:`nbt_envs.model._kernels.entry_reading`."""
    nbin = np.full(len(owner), -1, dtype=np.int64)
    curved = np.zeros(len(owner), dtype=np.int64)
    for g in np.unique(owner[(owner >= 0) & np.isfinite(t)]):
        prim = prims[g]
        sel = (owner == g) & np.isfinite(t)
        world = pu[sel, None] * e[0] + pv[sel, None] * e[1] + t[sel, None] * a
        local = (world - prim.pos) @ prim.rot
        _, grad = local_sdf(prim.kind, local, prim.size)
        nbin[sel] = normal_bin(grad @ prim.rot.T)
        k = prim.kind
        if k not in (G.mjGEOM_CYLINDER, G.mjGEOM_CAPSULE, G.mjGEOM_SPHERE):
            continue                               # flat faces: no position told
        if k == G.mjGEOM_CAPSULE:
            side = np.abs(local[:, 2]) <= prim.size[1]
        else:
            side = np.abs(grad[:, 2]) < 0.5        # a cylinder's side, not a flat cap
        cap = ~side if k == G.mjGEOM_CAPSULE else np.zeros(len(side), dtype=bool)
        flags = np.zeros(len(side), dtype=np.int64)
        for bit, ax in ((1, e[0]), (2, e[1])):
            across = abs(float(ax @ prim.rot[:, 2])) <= CURVED_COS
            flags |= np.where((k == G.mjGEOM_SPHERE) | (side & across) | cap, bit, 0)
        curved[sel] = flags
    return nbin, curved


NORMAL_BINS = 64
"""Directions the reading's normal is told apart by (about 25 degrees apart)."""


def _fibonacci_directions(n: int) -> np.ndarray:
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + 5 ** 0.5) * k
    r = np.sqrt(1.0 - z * z)
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


NORMAL_DIRECTIONS = _fibonacci_directions(NORMAL_BINS)
"""(NORMAL_BINS, 3): the unit directions of the normal bins (a Fibonacci sphere)."""


READING_BIN = 0.006
"""Width (m) of the contact position bins along a face of the hand (about 5 sigma_p)."""


_POS_CODES = 64                 # position bins per axis in a code (+/- 31, and "none")


PART_CODES = NORMAL_BINS * _POS_CODES * _POS_CODES


def normal_bin(normals) -> np.ndarray:
    """The :data:`NORMAL_DIRECTIONS` bin of unit normals (N, 3): the nearest direction."""
    return np.argmax(np.asarray(normals, dtype=float).reshape(-1, 3) @ NORMAL_DIRECTIONS.T,
                     axis=1)


def reading_code(nbin, du, dv, told_u, told_v) -> np.ndarray:
    """One int64 per contact: normal bin ``nbin`` and the position bins ``du``, ``dv``
    (clipped to +/-31) along the face's two axes where ``told_u`` / ``told_v`` (else the
    reading does not tell them). The part index is added as a multiple of the codes of
    one part (:func:`decode_reading` inverts it)."""
    pu = np.where(told_u, np.clip(du, -31, 31) + 32, 0)
    pv = np.where(told_v, np.clip(dv, -31, 31) + 32, 0)
    return (np.asarray(nbin, dtype=np.int64) * _POS_CODES + pu) * _POS_CODES + pv


def strip_position(code) -> np.ndarray:
    """:func:`reading_code` values (with their part) with the position bins left out."""
    c = np.asarray(code, dtype=np.int64)
    return c - c % (_POS_CODES * _POS_CODES)


def decode_reading(code) -> tuple:
    """(part, normal bin, du, dv) of a :func:`first_contact_reading` code (du, dv: None
    where not told)."""
    part, rest = divmod(int(code), PART_CODES)
    nb, rest = divmod(rest, _POS_CODES * _POS_CODES)
    du, dv = divmod(rest, _POS_CODES)
    return part, nb, (du - 32 if du else None), (dv - 32 if dv else None)
