"""The belief's object as collision primitives (read from its own compiled copy of the
MJCF, at the nominal pose): their extents, where a ray enters them (closed forms per
primitive), their signed distance, and the surface terms of Eqs. 10-11 (the distance of a
measured contact to the surface and the best-aligned outward normal near it), in numpy;
:class:`PackedPrimitives` is their form for the compiled kernels. First contact along a
touch is :mod:`nbt_envs.model.geometry`'s.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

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


def local_sdf(kind, p, s):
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
        dist, grad = local_sdf(prim.kind, (pts - prim.pos) @ prim.rot, prim.size)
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
        d, grad = local_sdf(prim.kind, (q - prim.pos) @ prim.rot, prim.size)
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
        d, grad = local_sdf(prim.kind, q, prim.size)
        keep = d <= best[block].ravel() + reach
        c = surface_alignment(prim.kind, q, prim.size, grad, prim.rot.T @ n, d, reach, window)
        t = np.where(keep, np.maximum(2.0 - 2.0 * c, 0.0), np.inf).reshape(sub[0].shape)
        nterm[block] = np.minimum(nterm[block], t)
    return best, nterm


KERNEL_KIND = {G.mjGEOM_BOX: 0, G.mjGEOM_CYLINDER: 1, G.mjGEOM_CAPSULE: 2,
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

    @property
    def arrays(self) -> tuple:
        """``(kinds, pos, rot, size, ext, plane_axis, owner)``: the compiled kernels' form."""
        return (self.kinds, self.pos, self.rot, self.size, self.ext, self.plane_axis,
                self.owner)

    @classmethod
    def of(cls, models: list[list[Primitive]]) -> "PackedPrimitives":
        rows = [(m, p) for m, prims in enumerate(models) for p in prims]
        ext = [np.zeros(3) if p.kind == G.mjGEOM_PLANE else projected_extent(p, np.eye(3))
               for _, p in rows]
        return cls(np.array([KERNEL_KIND[p.kind] for _, p in rows], dtype=np.int64),
                   np.array([p.pos for _, p in rows]), np.array([p.rot for _, p in rows]),
                   np.array([p.size for _, p in rows]), np.array(ext),
                   np.array([plane_axis(p) for _, p in rows], dtype=np.int64),
                   np.array([m for m, _ in rows], dtype=np.int64))
