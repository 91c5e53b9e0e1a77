"""The belief's own geometric model of the object and the hand (paper Eq. 7, Eqs. 10-11).

Inference never reads the ``MjData`` of the simulation it estimates. It reads
the geometry of the same MJCF once, from its own compiled copy of the scene:
the collision primitives of the object (and of the table it rests on, which
moves with it), at the nominal pose, and the hand's three rigid parts (palm and
two fingers, boxes in the palm frame). From that it answers two questions for
every hypothesis (a grid cell: the object displaced by ``x``):

* **First contact** (Eq. 7, the collision indicator C(x, tau) along an action):
  the first step ``k(x)`` at which the hand, moving along the action, touches
  the object. Each hand part is a box translating along one of its own axes
  (a poke or a cage moves the whole hand along the palm normal; a pinch moves
  each finger along the hand's x axis), so a part first meets the object with
  its leading face. For a face sweeping along ``a`` the first contact
  displacement is

      s*(x) = x . a - front + min over the face's footprint of t_in(q - x_perp)

  where ``t_in(q)`` is where the line through ``q`` (in the plane normal to
  ``a``) enters the object at its nominal pose. ``t_in`` is computed in closed
  form (ray against box, cylinder, capsule, sphere, half-space) on a fine lattice
  of that plane, and the minimum over the rectangular footprint is a separable
  minimum filter, so the cost is one pass over the lattice per action, shared by
  every cell; each cell then reads one lattice value. The only discretisation is
  the lattice pitch (default 0.5 mm) in the plane of the face.
* **Surface distance and normal** (Eqs. 10-11): the distance of a measured
  contact point to the object's surface under hypothesis x, and the outward
  normal there, from the primitives' signed distance functions
  (:mod:`nbt_envs.model.primitives`; the reading classes are
  :mod:`nbt_envs.model.readings`'). Their public names are importable from here too.

The leading faces of the hand in those motions are all sensing surfaces (palm
face, fingertips, finger inner faces in a pinch), so a predicted first contact
is a contact the detector can see.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from nbt_envs.model._kernels import distinct_points, entry_lattice, window_argmin
from nbt_envs.model.primitives import (
    KERNEL_KIND,
    G,
    PackedPrimitives,
    Primitive,
    local_sdf,
    near_blocks,
    near_surface_distance,
    object_primitives,
    plane_axis,
    projected_extent,
    ray_interval,
    signed_distance,
    surface_alignment,
    surface_terms,
)
from nbt_envs.model.readings import (
    PART_CODES,
    READING_BIN,
    entry_reading_of,
    normal_bin,
    reading_code,
    strip_position,
)
from nbt_envs.model.sensing import step_index
from nbt_envs.world.actions import TouchAction
from nbt_envs.world.hand import PARTS, HandModel

__all__ = [
    "PARTS",
    "HandModel",
    "PackedPrimitives",
    "PartMotion",
    "Primitive",
    "first_contact_points",
    "first_contact_reading",
    "first_contact_steps",
    "first_contact_travel",
    "leading_clearance",
    "near_blocks",
    "near_surface_distance",
    "normal_bin",
    "object_primitives",
    "plane_axis",
    "projected_extent",
    "ray_interval",
    "reading_code",
    "signed_distance",
    "steps_from_travel",
    "strip_position",
    "surface_alignment",
    "surface_terms",
]


def _leading_axis(vec_hand: np.ndarray, name: str) -> tuple[int, float]:
    i = int(np.argmax(np.abs(vec_hand)))
    n = float(np.linalg.norm(vec_hand))
    if abs(abs(vec_hand[i]) - n) > 1e-9 * max(n, 1.0):
        raise ValueError(f"action {name!r}: every hand part must move along one of the hand's "
                         "axes (the palm normal for a poke or cage, the finger axis in a pinch)")
    return i, float(np.sign(vec_hand[i]))


def first_contact_steps(prims: list[Primitive], hand: HandModel, action: TouchAction,
                        offsets: np.ndarray, resolution: float = 5e-4) -> np.ndarray:
    """First step ``k(x)`` at which ``action`` touches the object displaced by each offset.

    ``offsets`` (N, 3): hypotheses (m) relative to the pose of ``prims``. Returns
    int16 (N,): 0 if the hand starts in contact, ``action.T`` if it never touches.
    See :func:`first_contact_travel` for the continuous version.
    """
    return steps_from_travel(first_contact_travel(prims, hand, action, offsets, resolution),
                             action.T)


def steps_from_travel(u: np.ndarray, T: int) -> np.ndarray:
    """The step index of a continuous first-contact position ``u`` (in steps), int16
    (:func:`nbt_envs.model.sensing.step_index`)."""
    return step_index(u, T).astype(np.int16)


@dataclass(frozen=True)
class PartMotion:
    """How the hand's parts move along an action: ``R`` the hand orientation (3, 3),
    ``start`` / ``disp`` the part centres at tau = 0 and their displacement over the
    action (3 parts, 3), ``sweeps`` {(hand axis, sign): moving parts}, ``static`` the
    parts at rest."""

    R: np.ndarray
    start: np.ndarray
    disp: np.ndarray
    sweeps: dict
    static: tuple

    @classmethod
    def of(cls, hand: HandModel, action: TouchAction) -> "PartMotion":
        R = np.empty(9)
        mujoco.mju_quat2Mat(R, action.quat)
        R = R.reshape(3, 3)
        start = action.positions[0] + hand.centres(float(action.openings[0])) @ R.T
        end = action.positions[-1] + hand.centres(float(action.openings[-1])) @ R.T
        disp = end - start
        sweeps: dict[tuple[int, float], list[int]] = {}
        static = []
        for j in range(len(PARTS)):
            if np.linalg.norm(disp[j]) < 1e-9:
                static.append(j)
            else:
                sweeps.setdefault(_leading_axis(R.T @ disp[j], action.name), []).append(j)
        return cls(R, start, disp, sweeps, tuple(static))

    @property
    def lengths(self) -> np.ndarray:
        """Distance (m) each part travels over the action."""
        return np.linalg.norm(self.disp, axis=1)


def first_contact_travel(prims: list[Primitive], hand: HandModel, action: TouchAction,
                         offsets: np.ndarray, resolution: float = 5e-4) -> np.ndarray:
    """Where along ``action`` (in steps, continuous: step k is reached at k) the hand
    first touches the object displaced by each offset: <= 0 if it starts in contact,
    ``inf`` if it never does. float64 (N,).

    Each part is a box moving along one of its axes (or not at all: then only a
    contact at the start counts). The action must keep the hand's orientation
    (one quat) and change the opening only where the palm stands still.

    """
    return _first_contact(prims, hand, action, offsets, resolution, False)[0]


def first_contact_reading(prims: list[Primitive], hand: HandModel, action: TouchAction,
                          offsets: np.ndarray, resolution: float = 5e-4
                          ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`first_contact_travel` and what the tactile reading of that first contact
    tells, per offset: ``(travel, code)``, ``code`` an int64 :func:`reading_code` of the
    touching part, the direction bin of the object's normal at the contact
    (:data:`NORMAL_DIRECTIONS`) and, along each axis of the part's face over which the
    object's surface there is curved, the contact's offset from the face's centre in
    :data:`READING_BIN` bins (-1 where the hand never touches). On a flat patch the whole
    overlap touches at once, so the reading does not tell where on it: no position bin."""
    u, code = _first_contact(prims, hand, action, offsets, resolution, True)
    return u, code


PART_TIE = 1e-9
"""Steps within which two hand parts count as touching together (the reading is the first
part's)."""


def _first_contact(prims, hand, action, offsets, resolution, readings):
    u, win, readers = _winners(prims, hand, action, offsets, resolution, readings)
    if not readings:
        return u, None
    code = np.full(len(u), -1, dtype=np.int64)
    for k, (reader, j) in enumerate(readers):
        which = np.flatnonzero(win == k)
        if len(which):
            code[which] = reader.codes(which) + j * PART_CODES
    return u, code


def first_contact_points(prims: list[Primitive], hand: HandModel, action: TouchAction,
                         offsets: np.ndarray, resolution: float = 5e-4
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`first_contact_travel` and where that first contact is, per offset:
    ``(travel, points, normals)``, the point (world, m) on the displaced object's surface
    where the touching part first meets it (the first lattice point of the footprint's
    minimum, as :func:`first_contact_reading` reads) and the object's outward unit normal
    there, (N, 3) each, NaN where the hand never touches. The readings a touch of that
    hypothesis would give before the sensor's noise (Eqs. 10-11)."""
    x = np.asarray(offsets, dtype=float).reshape(-1, 3)
    u, win, readers = _winners(prims, hand, action, x, resolution, True)
    points = np.full((len(u), 3), np.nan)
    normals = np.full((len(u), 3), np.nan)
    for k, (reader, _) in enumerate(readers):
        which = np.flatnonzero(win == k)
        if len(which):
            points[which], normals[which] = reader.contacts(prims, which)
    points += x
    return u, points, normals


def _winners(prims, hand, action, offsets, resolution, readings):
    """(travel, win, readers) of :func:`_first_contact`: with ``readings``, per offset the
    index into ``readers`` ((:class:`_Reader`, part) pairs) of the part whose contact it
    reads (-1: none); else None and []."""
    x = np.asarray(offsets, dtype=float).reshape(-1, 3)
    if not (isinstance(resolution, (int, float)) and 0 < resolution <= 0.005):
        raise ValueError(f"resolution must be in (0, 0.005] m, got {resolution!r}")
    T = action.T
    # Every part must move on a straight line at a speed proportional to tau.
    P, o = action.positions, action.openings
    tau = action.tau[:, None]
    if not (np.allclose(P, P[0] + tau * (P[-1] - P[0]), atol=1e-9)
            and np.allclose(o, o[0] + tau[:, 0] * (o[-1] - o[0]), atol=1e-9)):
        raise ValueError(f"action {action.name!r}: the geometry model needs a straight line "
                         "at constant speed (positions and openings linear in tau)")
    mo = PartMotion.of(hand, action)
    lengths = mo.lengths
    rays = _ray_primitives(prims)
    u = np.full(len(x), np.inf)
    # Which part's contact each hypothesis reads (an index into ``readers``, -1: none);
    # the codes are computed once the winners are known, for them only.
    win = np.full(len(x), -1, dtype=np.int64) if readings else None
    readers: list = []
    for (i, sign), parts in mo.sweeps.items():
        s, got = _leading_displacement(prims, rays, hand, mo.R, i, sign, parts, mo.start, x,
                                       resolution, readings)
        for p, j in enumerate(parts):
            uj = s[p] / float(lengths[j]) * (T - 1)
            if readings:
                # Parts that touch together (both fingertips on a flat face) read as the
                # first of them, however the rounding of their travel falls.
                better = uj < u - PART_TIE
                win = np.where(better, len(readers), win)
                readers.append((got[p], j))
            u = np.minimum(u, uj)
    for j in mo.static:
        # A part at rest (the palm during a pinch) touches only if it starts in contact:
        # probe along the palm normal whether the object enters the box's depth.
        s, got = _leading_displacement(prims, rays, hand, mo.R, 2, -1.0, [j], mo.start, x,
                                       resolution, readings)
        depth = 2.0 * hand.half[j, 2]
        hit = (s[0] <= 0) & (s[0] >= -depth)
        if readings:
            win = np.where(hit & (0.0 < u), len(readers), win)
            readers.append((got[0], j))
        u = np.where(hit, np.minimum(u, 0.0), u)
    if readings:
        win = np.where(np.isfinite(u), win, -1)
    return u, win, readers


def leading_clearance(prims: list[Primitive], hand: HandModel, action: TouchAction,
                      offsets: np.ndarray, resolution: float = 1e-3) -> float:
    """The smallest displacement (m) at which a moving hand part of ``action`` meets the
    object over ``offsets``: negative if the start pose already overlaps it for some."""
    x = np.asarray(offsets, dtype=float).reshape(-1, 3)
    mo = PartMotion.of(hand, action)
    rays = _ray_primitives(prims)
    best = np.inf
    for (i, sign), parts in mo.sweeps.items():
        s = _leading_displacement(prims, rays, hand, mo.R, i, sign, parts, mo.start, x,
                                  resolution)[0]
        best = min(best, float(s.min()))
    return best


def _ray_primitives(prims):
    """(kinds, pos, rot, size) of ``prims`` as the compiled kernels take them."""
    return (np.array([KERNEL_KIND[p.kind] for p in prims], dtype=np.int64),
            np.array([p.pos for p in prims], dtype=float).reshape(-1, 3),
            np.array([p.rot for p in prims], dtype=float).reshape(-1, 3, 3),
            np.array([p.size for p in prims], dtype=float).reshape(-1, 3))


def _leading_displacement(prims, rays, hand, R, i, sign, parts, start, x, resolution,
                          readings=False):
    """Per part in ``parts``: displacement along hand axis ``sign * e_i`` at which its
    leading face first meets the object displaced by each of ``x``, (len(parts), N), and
    (``readings``) the :func:`reading_code` of that contact without its part (else None).
    ``rays``: ``prims`` packed (:func:`_ray_primitives`)."""
    a = sign * R[:, i]
    others = [ax for ax in range(3) if ax != i]
    e = R[:, others].T                                  # (2, 3)
    xp = e @ x.T                                        # (2, N) offsets in the plane
    xa = x @ a
    half_plane = hand.half[parts][:, others]           # (p, 2)
    centre = start[parts] @ e.T                          # (p, 2) footprint centres, x = 0
    front = start[parts] @ a + hand.half[parts, i]       # (p,)
    back = start[parts] @ a - hand.half[parts, i]
    # The plane's lattice is the global one, point k at k * resolution (integers, so that
    # a hypothesis reads the same lattice point, and the lattice the same rays, whatever
    # the other hypotheses of the call: a re-aimed template's table is its translation).
    # Each part's footprint centre, per hypothesis, as a lattice point.
    radius = np.rint(half_plane / resolution).astype(np.int64)          # (p, 2)
    lo_x, hi_x = xp.min(axis=1), xp.max(axis=1)
    k_lo = np.floor((centre.min(axis=0) - hi_x) / resolution).astype(np.int64) \
        - radius.max(axis=0) - 2
    k_hi = np.ceil((centre.max(axis=0) - lo_x) / resolution).astype(np.int64) \
        + radius.max(axis=0) + 2
    n = k_hi - k_lo + 1
    u = (k_lo[0] + np.arange(n[0])) * resolution
    v = (k_lo[1] + np.arange(n[1])) * resolution
    # An interval wholly behind every part's back face for every hypothesis cannot be
    # reached by the forward motion: drop it.
    behind = float(back.min() - xa.max())
    entry = np.empty((n[0], n[1]))
    owner = np.empty((n[0], n[1]), dtype=np.int64)      # the primitive entered first
    entry_lattice(*rays, np.ascontiguousarray(e),
                  np.ascontiguousarray(a), int(k_lo[0]), int(k_lo[1]), float(resolution),
                  behind, entry, owner)
    out = np.empty((len(parts), len(x)))
    readers = [] if readings else None
    mark = np.full(int(n[0]) * int(n[1]), -1, dtype=np.int64)
    first = np.empty(len(x), dtype=np.int64)
    for p in range(len(parts)):
        r = radius[p]
        iu = np.rint((centre[p, 0] - xp[0]) / resolution).astype(np.int64) - k_lo[0]
        iv = np.rint((centre[p, 1] - xp[1]) / resolution).astype(np.int64) - k_lo[1]
        # The hypotheses' footprints often share a lattice point (every cell along the
        # motion, for a grid-aligned one): the footprint's minimum once per point.
        at = np.empty(len(x), dtype=np.int64)
        d = distinct_points(iu, iv, int(n[1]), mark, at, first)
        qi, qj = iu[first[:d]], iv[first[:d]]
        # Where the contact is: the first point of the footprint's minimum.
        ia, ja, reach = window_argmin(entry, int(r[0]), int(r[1]), qi, qj)
        out[p] = reach[at] + xa - front[p]
        if readings:
            readers.append(_Reader(rays, owner, u, v, entry, e, a, resolution, ia, ja, qi,
                                   qj, at))
    return out, readers


@dataclass(frozen=True)
class _Reader:
    """The reading codes of one part's contacts (:func:`_leading_displacement`), computed
    for the hypotheses asked for only: its normal bin and curvature once per lattice
    point they touch at (:func:`entry_reading_of`)."""

    rays: tuple
    owner: np.ndarray
    u: np.ndarray
    v: np.ndarray
    entry: np.ndarray
    e: np.ndarray
    a: np.ndarray
    resolution: float
    ia: np.ndarray          # per distinct footprint point: where its minimum lies
    ja: np.ndarray
    qi: np.ndarray          # the footprint point
    qj: np.ndarray
    at: np.ndarray          # per hypothesis: its distinct point

    def codes(self, which: np.ndarray) -> np.ndarray:
        """The :func:`reading_code` (without the part) of hypotheses ``which``."""
        points, back = np.unique(self.at[which], return_inverse=True)
        ia, ja = self.ia[points], self.ja[points]
        nbin, curved = entry_reading_of(self.rays, self.owner[ia, ja], self.u[ia], self.v[ja],
                                      self.entry[ia, ja], self.e, self.a)
        du = np.rint((ia - self.qi[points]) * self.resolution / READING_BIN).astype(np.int64)
        dv = np.rint((ja - self.qj[points]) * self.resolution / READING_BIN).astype(np.int64)
        return reading_code(nbin, du, dv, (curved & 1) > 0, (curved & 2) > 0)[back]

    def contacts(self, prims, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hypotheses ``which``: the contact point on the object at its nominal pose (the
        lattice point's line where it enters) and the outward unit normal there, (n, 3)
        each (NaN where the line enters nothing)."""
        at = self.at[which]
        ia, ja = self.ia[at], self.ja[at]
        t = self.entry[ia, ja]
        points = (self.u[ia, None] * self.e[0] + self.v[ja, None] * self.e[1]
                  + t[:, None] * self.a)
        normals = np.full_like(points, np.nan)
        owner = self.owner[ia, ja]
        for g in np.unique(owner[(owner >= 0) & np.isfinite(t)]):
            sel = (owner == g) & np.isfinite(t)
            prim = prims[g]
            _, grad = local_sdf(prim.kind, (points[sel] - prim.pos) @ prim.rot, prim.size)
            n = grad @ prim.rot.T
            normals[sel] = n / np.linalg.norm(n, axis=1, keepdims=True)
        points[~np.isfinite(t)] = np.nan
        return points, normals


def _entry_block(prim, e, a, u, v, n, behind, resolution):
    """Where the lines ``q + t a`` (q on the lattice ``u`` x ``v`` of the plane spanned by
    ``e``) enter ``prim``: ((i0, i1, j0, j1), t_in over that block), or (None, None) if
    the primitive's shadow misses the lattice. Entries wholly behind ``behind`` are inf."""
    if prim.kind != G.mjGEOM_PLANE:
        c = prim.pos @ e.T
        r = projected_extent(prim, e) + resolution
        i0 = np.searchsorted(u, c[0] - r[0])
        i1 = np.searchsorted(u, c[0] + r[0], side="right")
        j0 = np.searchsorted(v, c[1] - r[1])
        j1 = np.searchsorted(v, c[1] + r[1], side="right")
        if i0 >= i1 or j0 >= j1:
            return None, None
    else:
        i0, i1, j0, j1 = 0, n[0], 0, n[1]
    uu, vv = np.meshgrid(u[i0:i1], v[j0:j1], indexing="ij")
    origins = uu.reshape(-1, 1) * e[0] + vv.reshape(-1, 1) * e[1]
    t_in, t_out = ray_interval(prim, origins, a)
    t_in = np.where((t_in <= t_out) & (t_out >= behind), t_in, np.inf)
    return (i0, i1, j0, j1), t_in.reshape(i1 - i0, j1 - j0)


def _entry_lattice_reference(prims, e, a, k_lo, n, behind, resolution):
    """Where the lines of the lattice (point (i, j) at (k_lo + (i, j)) x resolution in the
    plane spanned by ``e``) first enter the union of ``prims`` along ``a``, and which
    primitive that is (the first of equals; inf and -1 where none): the numpy reference of
    :func:`nbt_envs.model._kernels.entry_lattice`."""
    u = (k_lo[0] + np.arange(n[0])) * resolution
    v = (k_lo[1] + np.arange(n[1])) * resolution
    entry = np.full((n[0], n[1]), np.inf)
    owner = np.full((n[0], n[1]), -1, dtype=np.int64)
    for g, prim in enumerate(prims):
        hit = _entry_block(prim, e, a, u, v, n, behind, resolution)
        if hit[0] is None:
            continue
        (i0, i1, j0, j1), t_in = hit
        block = entry[i0:i1, j0:j1]
        owner[i0:i1, j0:j1][t_in < block] = g
        np.minimum(block, t_in, out=block)
    return entry, owner
