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
  normal there, from the primitives' signed distance functions.

The leading faces of the hand in those motions are all sensing surfaces (palm
face, fingertips, finger inner faces in a pinch), so a predicted first contact
is a contact the detector can see.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from nbt_envs.model._kernels import distinct_points, entry_lattice, entry_reading, window_argmin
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

G = mujoco.mjtGeom
_SUPPORTED = (G.mjGEOM_PLANE, G.mjGEOM_SPHERE, G.mjGEOM_CAPSULE, G.mjGEOM_CYLINDER, G.mjGEOM_BOX)
_EPS = 1e-12


@dataclass(frozen=True)
class Primitive:
    """One collision geom of the object model at the nominal pose (world frame)."""

    name: str
    kind: int
    pos: np.ndarray
    rot: np.ndarray     # (3, 3): columns are the geom's axes in the world
    size: np.ndarray

    @property
    def bound(self) -> float:
        """Radius of a sphere about ``pos`` containing the primitive (inf for a plane)."""
        s = self.size
        if self.kind == G.mjGEOM_PLANE:
            return np.inf
        if self.kind == G.mjGEOM_SPHERE:
            return float(s[0])
        if self.kind == G.mjGEOM_CAPSULE:
            return float(s[0] + s[1])
        if self.kind == G.mjGEOM_CYLINDER:
            return float(np.hypot(s[0], s[1]))
        return float(np.linalg.norm(s[:3]))


def projected_extent(prim: Primitive, axes: np.ndarray) -> np.ndarray:
    """Half-extent of a (bounded) primitive along each unit vector in ``axes`` (n, 3)."""
    c = np.abs(np.asarray(axes) @ prim.rot)            # (n, 3): |axis . geom axis i|
    s = prim.size
    if prim.kind == G.mjGEOM_BOX:
        return c @ s[:3]
    if prim.kind == G.mjGEOM_SPHERE:
        return np.full(len(c), s[0])
    side = np.sqrt(np.maximum(0.0, 1.0 - c[:, 2] ** 2))
    if prim.kind == G.mjGEOM_CYLINDER:
        return c[:, 2] * s[1] + side * s[0]
    if prim.kind == G.mjGEOM_CAPSULE:
        return c[:, 2] * s[1] + s[0]
    return np.full(len(c), np.inf)


def _collides(model: mujoco.MjModel, g: int) -> bool:
    return bool(model.geom_contype[g] or model.geom_conaffinity[g])


def object_primitives(model: mujoco.MjModel, data: mujoco.MjData,
                      bodies=("object", "table")) -> list[Primitive]:
    """Collision primitives of the named bodies (those present) at the pose in ``data``.

    ``data`` must be the model's own copy (after ``mj_forward``), never the data of
    a simulation being estimated.
    """
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in bodies]
    ids = [i for i in ids if i >= 0]
    if not ids:
        raise ValueError(f"the model has none of the bodies {bodies}")
    prims = []
    for g in range(model.ngeom):
        if model.geom_bodyid[g] not in ids or not _collides(model, g):
            continue
        kind = int(model.geom_type[g])
        if kind not in _SUPPORTED:
            raise ValueError(f"geom {model.geom(g).name!r}: type {kind} is not supported "
                             "by the belief's geometry (plane, sphere, capsule, cylinder, box)")
        prims.append(Primitive(model.geom(g).name, kind, data.geom_xpos[g].copy(),
                               data.geom_xmat[g].reshape(3, 3).copy(),
                               model.geom_size[g].copy()))
    return prims


# --- rays: the interval of t where the line o + t a lies inside a primitive -------------

def _slab(p, d, h):
    """Interval of t with |p + t d| <= h (arrays over points; d scalar)."""
    if abs(d) > _EPS:
        t1 = (-h - p) / d
        t2 = (h - p) / d
        return np.minimum(t1, t2), np.maximum(t1, t2)
    inside = np.abs(p) <= h
    return np.where(inside, -np.inf, np.inf), np.where(inside, np.inf, -np.inf)


def _disc(px, py, dx, dy, r):
    """Interval of t with |(px, py) + t (dx, dy)| <= r."""
    A = dx * dx + dy * dy
    C = px * px + py * py - r * r
    if A > _EPS:
        B = 2.0 * (px * dx + py * dy)
        disc = B * B - 4.0 * A * C
        ok = disc >= 0
        sq = np.sqrt(np.where(ok, disc, 0.0))
        lo = np.where(ok, (-B - sq) / (2 * A), np.inf)
        hi = np.where(ok, (-B + sq) / (2 * A), -np.inf)
        return lo, hi
    inside = C <= 0
    return np.where(inside, -np.inf, np.inf), np.where(inside, np.inf, -np.inf)


def _ball(p, d, r):
    """Interval of t with |p + t d| <= r (d a unit vector)."""
    B = 2.0 * (p @ d)
    C = np.einsum("ij,ij->i", p, p) - r * r
    disc = B * B - 4.0 * C
    ok = disc >= 0
    sq = np.sqrt(np.where(ok, disc, 0.0))
    return np.where(ok, 0.5 * (-B - sq), np.inf), np.where(ok, 0.5 * (-B + sq), -np.inf)


def ray_interval(prim: Primitive, origins: np.ndarray, a: np.ndarray):
    """(t_in, t_out) of the lines ``origins + t a`` through ``prim`` (t_in > t_out: miss)."""
    p = (origins - prim.pos) @ prim.rot        # local coordinates, (N, 3)
    d = prim.rot.T @ a
    s = prim.size
    k = prim.kind
    if k == G.mjGEOM_BOX:
        lo, hi = zip(*(_slab(p[:, i], d[i], s[i]) for i in range(3)), strict=True)
        return np.maximum.reduce(lo), np.minimum.reduce(hi)
    if k == G.mjGEOM_CYLINDER:
        rlo, rhi = _disc(p[:, 0], p[:, 1], d[0], d[1], s[0])
        zlo, zhi = _slab(p[:, 2], d[2], s[1])
        return np.maximum(rlo, zlo), np.minimum(rhi, zhi)
    if k == G.mjGEOM_SPHERE:
        return _ball(p, d, s[0])
    if k == G.mjGEOM_CAPSULE:
        rlo, rhi = _disc(p[:, 0], p[:, 1], d[0], d[1], s[0])
        zlo, zhi = _slab(p[:, 2], d[2], s[1])
        lo, hi = np.maximum(rlo, zlo), np.minimum(rhi, zhi)
        lo = np.where(lo <= hi, lo, np.inf)
        hi = np.where(lo <= hi, hi, -np.inf)
        for end in (-s[1], s[1]):
            blo, bhi = _ball(p - np.array([0.0, 0.0, end]), d, s[0])
            lo, hi = np.minimum(lo, blo), np.maximum(hi, bhi)   # convex: the union is one interval
        return lo, hi
    # Plane: MuJoCo's plane collides as the half-space z_local <= 0.
    dz, pz = d[2], p[:, 2]
    if dz < -_EPS:
        return -pz / dz, np.full(len(p), np.inf)
    if dz > _EPS:
        return np.full(len(p), -np.inf), -pz / dz
    inside = pz <= 0
    return np.where(inside, -np.inf, np.inf), np.where(inside, np.inf, -np.inf)


# --- signed distance ----------------------------------------------------------------

def _sdf_local(kind, p, s):
    """Signed distance (negative inside) and outward gradient, local frame, (N,), (N, 3)."""
    if kind == G.mjGEOM_BOX:
        q = np.abs(p) - s[:3]
        out = np.maximum(q, 0.0)
        n_out = np.linalg.norm(out, axis=1)
        inner = q.max(axis=1)
        dist = np.where(inner > 0, n_out, inner)
        grad = np.where((inner > 0)[:, None], out / np.maximum(n_out, _EPS)[:, None], 0.0)
        face = np.argmax(q, axis=1)
        inside_grad = np.zeros_like(p)
        inside_grad[np.arange(len(p)), face] = 1.0
        grad = np.where((inner > 0)[:, None], grad, inside_grad) * np.where(p < 0, -1.0, 1.0)
        return dist, grad
    if kind in (G.mjGEOM_CYLINDER,):
        rho = np.hypot(p[:, 0], p[:, 1])
        radial = np.stack([p[:, 0], p[:, 1]], axis=1) / np.maximum(rho, _EPS)[:, None]
        q = np.stack([rho - s[0], np.abs(p[:, 2]) - s[1]], axis=1)
        out = np.maximum(q, 0.0)
        n_out = np.linalg.norm(out, axis=1)
        inner = q.max(axis=1)
        dist = np.where(inner > 0, n_out, inner)
        w = np.where((inner > 0)[:, None], out / np.maximum(n_out, _EPS)[:, None],
                     np.stack([q[:, 0] >= q[:, 1], q[:, 0] < q[:, 1]], axis=1).astype(float))
        sz = np.where(p[:, 2] < 0, -1.0, 1.0)
        grad = np.concatenate([radial * w[:, :1], (w[:, 1] * sz)[:, None]], axis=1)
        return dist, grad
    if kind == G.mjGEOM_SPHERE:
        r = np.linalg.norm(p, axis=1)
        return r - s[0], p / np.maximum(r, _EPS)[:, None]
    if kind == G.mjGEOM_CAPSULE:
        axial = np.clip(p[:, 2], -s[1], s[1])
        v = p.copy()
        v[:, 2] -= axial
        r = np.linalg.norm(v, axis=1)
        return r - s[0], v / np.maximum(r, _EPS)[:, None]
    # Plane (half-space z <= 0).
    grad = np.zeros_like(p)
    grad[:, 2] = 1.0
    return p[:, 2].copy(), grad


def signed_distance(prims: list[Primitive], points: np.ndarray):
    """Signed distance (m, negative inside) from world ``points`` (N, 3) to the union of
    ``prims``, and the outward unit normal of the nearest primitive there, (N,), (N, 3)."""
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    best = np.full(len(pts), np.inf)
    normal = np.zeros((len(pts), 3))
    for prim in prims:
        dist, grad = _sdf_local(prim.kind, (pts - prim.pos) @ prim.rot, prim.size)
        better = dist < best
        best = np.where(better, dist, best)
        normal[better] = grad[better] @ prim.rot.T
    return best, normal


def plane_axis(prim: Primitive) -> int:
    """For a half-space whose normal is a world axis: +/-(1 + axis index), the sign that
    of the normal; 0 for a tilted half-space or any other primitive."""
    if prim.kind != G.mjGEOM_PLANE:
        return 0
    n = prim.rot[:, 2]
    i = int(np.argmax(np.abs(n)))
    aligned = abs(abs(n[i]) - 1.0) < 1e-12
    return int(np.sign(n[i])) * (i + 1) if aligned else 0


def near_blocks(prims: list[Primitive], point, axes, cutoff: float):
    """Per primitive, the block of grid cells (index ranges ``lo``, ``hi`` per axis)
    where ``point - x`` lies within ``cutoff`` of its bounding box (for a half-space:
    on its inner side, up to ``cutoff`` out: a point deep inside one primitive is far
    from the union's surface). Yields ``(prim, lo, hi)`` for the non-empty blocks.
    The compiled update uses the same bounds (``_kernels._block_bounds``, tested equal)."""
    z = np.asarray(point, dtype=float)
    world = np.eye(3)
    for prim in prims:
        lo_x = z - prim.pos
        hi_x = z - prim.pos
        if prim.kind == G.mjGEOM_PLANE:
            c = lo_x.copy()
            lo_x, hi_x = np.full(3, -np.inf), np.full(3, np.inf)
            pa = plane_axis(prim)
            if pa > 0:
                lo_x[pa - 1] = c[pa - 1] - cutoff
            elif pa < 0:
                hi_x[-pa - 1] = c[-pa - 1] + cutoff
        else:
            ext = projected_extent(prim, world) + cutoff
            lo_x, hi_x = lo_x - ext, hi_x + ext
        lo = np.array([np.searchsorted(a, lo_x[i]) for i, a in enumerate(axes)])
        hi = np.array([np.searchsorted(a, hi_x[i], side="right") for i, a in enumerate(axes)])
        if np.all(lo < hi):
            yield prim, lo, hi


def near_surface_distance(prims: list[Primitive], point, axes, cutoff: float):
    """Signed distance and outward normal from ``point - x`` to the union of ``prims``
    for every offset ``x`` of the grid ``axes`` (shape (nx, ny, nz) and (nx, ny, nz, 3)),
    exact wherever ``|distance| <= cutoff`` and ``inf`` (normal 0) elsewhere.

    Each primitive is evaluated only on its :func:`near_blocks` block: the cost follows
    the surface near the point, not the grid. The belief update computes the same in
    compiled form (:func:`nbt_envs.model._kernels.tactile_factor_all`); this one (numpy, over
    :func:`signed_distance`'s closed forms) is its tested reference.
    """
    z = np.asarray(point, dtype=float)
    shape = tuple(len(a) for a in axes)
    best = np.full(shape, np.inf)
    normal = np.zeros((*shape, 3))
    for prim, lo, hi in near_blocks(prims, z, axes, cutoff):
        block = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
        sub = np.meshgrid(*(a[sl] for a, sl in zip(axes, block, strict=True)), indexing="ij")
        q = z - np.stack([g.ravel() for g in sub], axis=1)
        d, grad = _sdf_local(prim.kind, (q - prim.pos) @ prim.rot, prim.size)
        bshape = sub[0].shape
        d = d.reshape(bshape)
        cur = best[block]
        better = d < cur
        cur[better] = d[better]
        nb = normal[block]
        nb[better] = (grad @ prim.rot.T).reshape(*bshape, 3)[better]
    far = np.abs(best) > cutoff
    best[far] = np.inf
    normal[far] = 0.0
    return best, normal


def surface_alignment(kind, p, size, grad, n, sdf, reach: float, window: float) -> np.ndarray:
    """The best alignment (cosine) of the measured normal ``n`` (the primitive's frame) with
    the normals of a primitive's surface near each local point ``p`` (N, 3): the faces within
    ``|sdf| + reach`` of it and the edges between them (the cone of their normals), a
    curved side's normals over ``window`` (m) of arc, else the SDF gradient ``grad``.
    The numpy reference of ``_kernels._alignment``."""
    s = np.asarray(size, dtype=float)
    near = np.abs(sdf) + reach
    g = np.clip(grad @ n, -1.0, 1.0)
    if kind == G.mjGEOM_BOX:
        o = np.maximum(np.abs(p) - s[:3], 0.0)
        oo = (o ** 2).sum(axis=1)
        pos = np.zeros(len(p))
        mx = np.full(len(p), -2.0)
        for i in range(3):
            best = np.full(len(p), -2.0)
            for sign in (-1.0, 1.0):      # both faces: a thin part's far face may be near
                a = sign * p[:, i] - s[i]
                sel = np.sqrt(a ** 2 + oo - o[:, i] ** 2) <= near
                best = np.where(sel, np.maximum(best, sign * n[i]), best)
            found = best > -2.0
            mx = np.where(found, np.maximum(mx, best), mx)
            pos = pos + np.where(found, np.maximum(best, 0.0) ** 2, 0.0)
        return np.where(mx == -2.0, g, np.where(pos > 0, np.sqrt(pos), mx))
    if kind == G.mjGEOM_CYLINDER:
        rho = np.hypot(p[:, 0], p[:, 1])
        az = np.abs(p[:, 2])
        side = np.sqrt((rho - s[0]) ** 2 + np.maximum(az - s[1], 0.0) ** 2) <= near
        out = np.maximum(rho - s[0], 0.0) ** 2
        cz = np.full(len(p), -2.0)
        for sign in (-1.0, 1.0):          # both caps of a short cylinder may be near
            sel = np.sqrt((sign * p[:, 2] - s[1]) ** 2 + out) <= near
            cz = np.where(sel, np.maximum(cz, sign * n[2]), cz)
        cap = cz > -2.0
        hn = float(np.hypot(n[0], n[1]))
        with np.errstate(invalid="ignore", divide="ignore"):
            cphi = np.clip((n[0] * p[:, 0] + n[1] * p[:, 1]) / (rho * hn), -1.0, 1.0)
        theta = np.arcsin(min(1.0, window / s[0]))
        r = np.where((rho > 1e-12) & (hn > 0),
                     hn * np.cos(np.maximum(0.0, np.arccos(np.nan_to_num(cphi)) - theta)), hn)
        r = np.where(side, r, -2.0)
        both = np.where((r > 0) | (cz > 0),
                        np.sqrt(np.maximum(r, 0.0) ** 2 + np.maximum(cz, 0.0) ** 2),
                        np.maximum(r, cz))
        return np.where(side & cap, both, np.where(side, r, np.where(cap, cz, g)))
    if kind == G.mjGEOM_PLANE:
        return g
    theta = np.arcsin(min(1.0, window / s[0]))          # sphere, capsule: their radius
    return np.cos(np.maximum(0.0, np.arccos(g) - theta))


def surface_terms(prims: list[Primitive], point, normal, axes, cutoff: float, reach: float,
                  window: float):
    """For every offset ``x`` of the grid ``axes``: the signed distance from ``point - x`` to
    the union of ``prims`` (exact within ``cutoff``, ``inf`` beyond) and the normal term of
    Eq. 11, the squared difference between the measured ``normal`` and the best-aligned
    normal of the surface near the point (:func:`surface_alignment`) over the primitives
    whose own distance is within ``reach`` of the union's (a face buried in another
    primitive never counts). Shapes (nx, ny, nz) each. The numpy reference of the compiled
    update's tactile term (``_kernels.tactile_factor_all``)."""
    z = np.asarray(point, dtype=float)
    n = np.asarray(normal, dtype=float)
    best, _ = near_surface_distance(prims, z, axes, cutoff)
    nterm = np.full(best.shape, np.inf)
    for prim, lo, hi in near_blocks(prims, z, axes, cutoff):
        block = tuple(slice(a, b) for a, b in zip(lo, hi, strict=True))
        sub = np.meshgrid(*(a[sl] for a, sl in zip(axes, block, strict=True)), indexing="ij")
        q = ((z - np.stack([g.ravel() for g in sub], axis=1)) - prim.pos) @ prim.rot
        d, grad = _sdf_local(prim.kind, q, prim.size)
        keep = d <= best[block].ravel() + reach
        c = surface_alignment(prim.kind, q, prim.size, grad, prim.rot.T @ n, d, reach, window)
        t = np.where(keep, np.maximum(2.0 - 2.0 * c, 0.0), np.inf).reshape(sub[0].shape)
        nterm[block] = np.minimum(nterm[block], t)
    return best, nterm


_KERNEL_KIND = {G.mjGEOM_BOX: 0, G.mjGEOM_CYLINDER: 1, G.mjGEOM_CAPSULE: 2,
                G.mjGEOM_SPHERE: 3, G.mjGEOM_PLANE: 4}


@dataclass(frozen=True)
class PackedPrimitives:
    """The primitives of several models as flat arrays for the compiled kernels."""

    kinds: np.ndarray
    pos: np.ndarray
    rot: np.ndarray
    size: np.ndarray
    ext: np.ndarray           # half-extents of the world-aligned bounding box (0 for planes)
    plane_axis: np.ndarray    # +/-(1 + axis) of an axis-aligned half-space normal, else 0
    owner: np.ndarray         # model index of each primitive

    @classmethod
    def of(cls, models: list[list[Primitive]]) -> "PackedPrimitives":
        rows = [(m, p) for m, prims in enumerate(models) for p in prims]
        ext = [np.zeros(3) if p.kind == G.mjGEOM_PLANE else projected_extent(p, np.eye(3))
               for _, p in rows]
        return cls(np.array([_KERNEL_KIND[p.kind] for _, p in rows], dtype=np.int64),
                   np.array([p.pos for _, p in rows]), np.array([p.rot for _, p in rows]),
                   np.array([p.size for _, p in rows]), np.array(ext),
                   np.array([plane_axis(p) for _, p in rows], dtype=np.int64),
                   np.array([m for m, _ in rows], dtype=np.int64))


# --- first contact -------------------------------------------------------------------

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
            code[which] = reader.codes(which) + j * _PART_CODES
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
    return (np.array([_KERNEL_KIND[p.kind] for p in prims], dtype=np.int64),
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
    point they touch at (:func:`_entry_reading`)."""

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
        nbin, curved = _entry_reading(self.rays, self.owner[ia, ja], self.u[ia], self.v[ja],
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
            _, grad = _sdf_local(prim.kind, (points[sel] - prim.pos) @ prim.rot, prim.size)
            n = grad @ prim.rot.T
            normals[sel] = n / np.linalg.norm(n, axis=1, keepdims=True)
        points[~np.isfinite(t)] = np.nan
        return points, normals


CURVED_COS = 0.7
"""A surface counts as curved along a face axis at this |cos| to its generator or less."""


def _entry_reading(rays, owner, pu, pv, t, e, a):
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
        _, grad = _sdf_local(prim.kind, local, prim.size)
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
_PART_CODES = NORMAL_BINS * _POS_CODES * _POS_CODES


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
    part, rest = divmod(int(code), _PART_CODES)
    nb, rest = divmod(rest, _POS_CODES * _POS_CODES)
    du, dv = divmod(rest, _POS_CODES)
    return part, nb, (du - 32 if du else None), (dv - 32 if dv else None)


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
