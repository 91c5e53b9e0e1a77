"""Every compiled kernel against its plain numpy reference (nbt_envs.model._kernels' docstring)."""

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import nbt_envs  # noqa: F401
from nbt_envs.model import _kernels as K
from nbt_envs.model.belief import Belief, bayes_reference, entropy_reference
from nbt_envs.model.geometry import _entry_lattice_reference, _ray_primitives
from nbt_envs.model.inference import blocked_mass_reference
from nbt_envs.model.primitives import (
    KERNEL_KIND,
    PackedPrimitives,
    Primitive,
    local_sdf,
    near_blocks,
    object_primitives,
    ray_interval,
    surface_alignment,
    surface_terms,
)
from nbt_envs.model.readings import _entry_reading_reference, entry_reading_of
from nbt_envs.model.sensing import MeasurementModel, tactile_log_density
from nbt_envs.world.scenes import Scene
from nbt_envs.world.sensors import SensorNoise

G = mujoco.mjtGeom
KINDS = [(G.mjGEOM_BOX, [0.02, 0.01, 0.03]), (G.mjGEOM_CYLINDER, [0.015, 0.03, 0.0]),
         (G.mjGEOM_CAPSULE, [0.01, 0.02, 0.0]), (G.mjGEOM_SPHERE, [0.02, 0.0, 0.0]),
         (G.mjGEOM_PLANE, [1.0, 1.0, 0.01])]


@pytest.mark.parametrize("kind, size", KINDS)
def test_sdf_kernel_equals_the_closed_forms(kind, size):
    rng = np.random.default_rng(int(kind))
    p = rng.normal(0.0, 0.03, (300, 3))
    s = np.array(size, float)
    want_d, want_g = local_sdf(kind, p, s)
    for i in range(len(p)):
        d, gx, gy, gz = K._sdf(KERNEL_KIND[kind], *p[i], *s)
        assert d == pytest.approx(want_d[i], abs=1e-15)
        np.testing.assert_allclose([gx, gy, gz], want_g[i], atol=1e-12)


def _random_primitive(kind, size, rng):
    q = rng.normal(size=4)
    rot = np.empty(9)
    mujoco.mju_quat2Mat(rot, q / np.linalg.norm(q))
    return Primitive("p", kind, rng.normal(0.0, 0.01, 3), rot.reshape(3, 3), np.array(size, float))


def test_entry_lattice_kernel_equals_the_ray_intervals():
    """Lattice lines through unions of randomly posed primitives of every kind: the
    compiled first entry and its owner against the numpy path over :func:`ray_interval`
    (hits, misses, lines behind the cut-off), including lines along a primitive's axis
    (some graze its faces)."""
    rng = np.random.default_rng(20)
    hits = 0
    for trial in range(12):
        prims = [_random_primitive(k, s, rng) for k, s in KINDS
                 if k != G.mjGEOM_PLANE or trial % 3 == 0]
        if trial % 2:
            a = prims[trial % len(prims)].rot[:, trial % 3].copy()
        else:
            a = rng.normal(size=3)
            a /= np.linalg.norm(a)
        e = np.ascontiguousarray(np.linalg.svd(a[None])[2][1:])     # the plane normal to a
        k_lo, n = np.array([-60, -50]), np.array([121, 101])
        behind = float(rng.uniform(-0.03, 0.0))
        want_t, want_g = _entry_lattice_reference(prims, e, a, k_lo, n, behind, 5e-4)
        got_t, got_g = np.empty((121, 101)), np.empty((121, 101), dtype=np.int64)
        K.entry_lattice(*_ray_primitives(prims), e, a, -60, -50, 5e-4, behind, got_t, got_g)
        np.testing.assert_array_equal(np.isfinite(got_t), np.isfinite(want_t))
        fin = np.isfinite(want_t)
        np.testing.assert_allclose(got_t[fin], want_t[fin], atol=1e-12, rtol=0)
        np.testing.assert_array_equal(got_g, want_g)
        hits += fin.sum()
    assert hits > 1000


def test_window_argmin_is_the_first_least_point_of_each_window():
    """Against a direct scan of every window (clipped to the lattice): the least value,
    of the rows holding it the first, in it the first point; values drawn from a few
    levels so that ties are common, queries repeated and at the lattice's edges."""
    rng = np.random.default_rng(8)
    for _ in range(20):
        n0, n1 = rng.integers(1, 40, 2)
        entry = rng.integers(0, 4, (n0, n1)).astype(float)
        entry[rng.random((n0, n1)) < 0.3] = np.inf
        r0, r1 = rng.integers(0, 12, 2)
        iu, iv = rng.integers(0, n0, 60), rng.integers(0, n1, 60)
        ia, ja, val = K.window_argmin(entry, r0, r1, iu, iv)
        for q in range(60):
            i0, j0 = max(0, iu[q] - r0), max(0, iv[q] - r1)
            w = entry[i0:iu[q] + r0 + 1, j0:iv[q] + r1 + 1]
            assert val[q] == w.min()
            if np.isfinite(w.min()):
                bi, bj = np.argwhere(w == w.min())[0]      # row-major: first row, first point
                assert (ia[q], ja[q]) == (i0 + bi, j0 + bj)
                assert entry[ia[q], ja[q]] == val[q]
    mark = np.full(12, -1, dtype=np.int64)
    at, first = np.empty(5, dtype=np.int64), np.empty(5, dtype=np.int64)
    d = K.distinct_points(np.array([1, 0, 1, 2, 0]), np.array([2, 3, 2, 0, 3]), 4, mark, at,
                          first)
    assert d == 3 and at.tolist() == [0, 1, 0, 2, 1] and first[:3].tolist() == [0, 1, 3]
    assert (mark == -1).all()


def test_entry_reading_kernel_equals_its_numpy_reference():
    """The normal bin and the curvature flags where lattice lines enter the mug's and the
    door's primitives (boxes, cylinders, capsules, the table's half-space)."""
    rng = np.random.default_rng(4)
    for name in ("mug", "door_handle", "screwdriver"):
        scene = Scene.build(name)
        prims = object_primitives(scene.model, scene.data)
        rays = _ray_primitives(prims)
        centre = np.mean([p.pos for p in prims if np.isfinite(p.bound)], axis=0)
        for _ in range(4):
            a = rng.normal(size=3)
            a /= np.linalg.norm(a)
            e = np.linalg.svd(a[None])[2][1:]
            pu = centre @ e[0] + rng.uniform(-0.05, 0.05, 400)
            pv = centre @ e[1] + rng.uniform(-0.05, 0.05, 400)
            origins = pu[:, None] * e[0] + pv[:, None] * e[1]
            t = np.full(len(pu), np.inf)
            owner = np.full(len(pu), -1, dtype=np.int64)
            for g, prim in enumerate(prims):
                lo, hi = ray_interval(prim, origins, a)
                lo = np.where(lo <= hi, lo, np.inf)
                better = lo < t
                t, owner = np.where(better, lo, t), np.where(better, g, owner)
            assert (owner >= 0).sum() > 50
            want = _entry_reading_reference(prims, owner, pu, pv, t, e, a)
            got = entry_reading_of(rays, owner, pu, pv, t, e, a)
            np.testing.assert_array_equal(got[0], want[0])
            np.testing.assert_array_equal(got[1], want[1])


def test_density_kernel_equals_eqs_10_11():
    mm = MeasurementModel.for_grid(SensorNoise(0.01, 0.02, 0.001, 0.05), 0.0025)
    rng = np.random.default_rng(0)
    for _ in range(200):
        d = rng.normal(0.0, 2 * mm.sigma_p)
        t = rng.uniform(0.0, 0.2)
        got = max(K._density(d, t, mm.sigma_p, mm.sigma_n, mm.log_norm), mm.tactile_floor)
        want = tactile_log_density(d, t, mm)
        if abs(d) <= mm.cutoff:
            assert got == pytest.approx(float(want), abs=1e-9)
    assert tactile_log_density(2 * mm.cutoff, 0.0, mm) == mm.tactile_floor


@pytest.mark.parametrize("kind, size", KINDS)
def test_alignment_kernel_equals_its_numpy_reference(kind, size):
    rng = np.random.default_rng(10 + int(kind))
    p = rng.normal(0.0, 0.02, (400, 3))
    s = np.array(size, float)
    d, grad = local_sdf(kind, p, s)
    for _ in range(3):
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        want = surface_alignment(kind, p, s, grad, n, d, 0.002, 0.0018)
        for i in range(len(p)):
            got = K._alignment(KERNEL_KIND[kind], *p[i], *s, *grad[i], *n, d[i], 0.002,
                               K._arc(KERNEL_KIND[kind], s[0], 0.0018))
            assert got == pytest.approx(want[i], abs=1e-12)
        assert np.all(want <= 1 + 1e-12) and np.all(want >= -1 - 1e-12)


def test_the_best_aligned_normal_covers_edges_and_thin_parts():
    # A box edge: a measured normal between the two faces' normals is explained
    # (alignment 1); the nearest face's normal alone would be 45 degrees off.
    box = np.array([0.02, 0.01, 0.03])
    p = np.array([[0.0201, 0.0101, 0.0]])                    # just outside the +x/+y edge
    d, grad = local_sdf(G.mjGEOM_BOX, p, box)
    n = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    assert surface_alignment(G.mjGEOM_BOX, p, box, grad, n, d, 0.002, 0.0)[0] == \
        pytest.approx(1.0)
    # The far face of a 4 mm wall, 2 mm away from a point on its mid-plane, is near.
    wall = np.array([0.002, 0.03, 0.03])
    p = np.array([[0.0002, 0.0, 0.0]])
    d, grad = local_sdf(G.mjGEOM_BOX, p, wall)
    for nx in (1.0, -1.0):
        n = np.array([nx, 0.0, 0.0])
        assert surface_alignment(G.mjGEOM_BOX, p, wall, grad, n, d, 0.0025, 0.0)[0] == \
            pytest.approx(1.0)
    # A face far from the point offers nothing: a flat face's normal stays sharp.
    p = np.array([[0.0, 0.0, 0.0301]])
    d, grad = local_sdf(G.mjGEOM_BOX, p, box)
    n = np.array([1.0, 0.0, 1.0]) / np.sqrt(2)
    assert surface_alignment(G.mjGEOM_BOX, p, box, grad, n, d, 0.002, 0.0)[0] == \
        pytest.approx(n[2])
    # A thin cylinder's normals vary over the cell: within the window they all count.
    cyl = np.array([0.003, 0.05, 0.0])
    p = np.array([[0.0031, 0.0, 0.0]])
    d, grad = local_sdf(G.mjGEOM_CYLINDER, p, cyl)
    n = np.array([np.cos(0.5), np.sin(0.5), 0.0])            # 29 degrees round the axis
    window = 0.003 * np.sin(0.6)
    assert surface_alignment(G.mjGEOM_CYLINDER, p, cyl, grad, n, d, 0.002, window)[0] == \
        pytest.approx(1.0)
    assert surface_alignment(G.mjGEOM_CYLINDER, p, cyl, grad, n, d, 0.002, 0.0)[0] == \
        pytest.approx(np.cos(0.5))


@pytest.mark.parametrize("name", ["door_handle", "mug", "screwdriver"])
def test_block_bounds_and_tactile_factor_equal_the_numpy_path(name):
    scene = Scene.build(name)
    prims = object_primitives(scene.model, scene.data)
    pk = PackedPrimitives.of([prims])
    axes = [np.linspace(-0.03, 0.03, 13)] * 3
    mm = MeasurementModel.for_grid(SensorNoise(0.0, 0.0, 0.001, 0.05), 0.005)
    rng = np.random.default_rng(5)
    lo, hi = np.empty(3, np.int64), np.empty(3, np.int64)
    for _ in range(6):
        prim = prims[rng.integers(len(prims))]
        z = (prims[0].pos if prim.kind == G.mjGEOM_PLANE else prim.pos) + rng.normal(0, 0.02, 3)
        n = rng.normal(size=3)
        n /= np.linalg.norm(n)
        want_blocks = {p.name: (a.tolist(), b.tolist())
                       for p, a, b in near_blocks(prims, z, axes, mm.cutoff)}
        for i, p in enumerate(prims):
            K._block_bounds(pk.kinds[i], pk.plane_axis[i], pk.pos[i], pk.ext[i], z,
                            tuple(axes), mm.cutoff, lo, hi)
            if np.all(lo < hi):
                assert want_blocks.pop(p.name) == (lo.tolist(), hi.tolist())
        assert not want_blocks
        shape = (1, 13, 13, 13)
        best, nterm, out = np.empty(shape), np.empty(shape), np.ones(13 ** 3)
        K.tactile_factor_all(pk.arrays, z, n, tuple(axes), mm.kernel_params, best, nterm, out)
        d, t = surface_terms(prims, z, n, axes, mm.cutoff, mm.surface_reach, mm.normal_window)
        want = np.exp(tactile_log_density(d, t, mm)).ravel()
        np.testing.assert_allclose(out, want, rtol=1e-9, atol=0.0)
        near = np.isfinite(d)
        np.testing.assert_allclose(nterm[0][near], t[near], atol=1e-12)


def test_bayes_update_kernel_equals_the_log_space_reference():
    rng = np.random.default_rng(1)
    b = Belief([np.arange(4) * 0.01] * 3, 2, rng.normal(0, 3, (2, 4, 4, 4)))
    ll = rng.normal(0, 20, b.shape)
    ll[0, 0, 0, 0] = -np.inf
    want = bayes_reference(b.log, ll)
    b.update(ll)
    live = np.isfinite(want)
    np.testing.assert_allclose(b.log[live], want[live], atol=1e-12)
    assert np.all(b.log[~live] == -np.inf)
    np.testing.assert_allclose(b.probabilities(), np.exp(want), rtol=1e-12, atol=1e-300)


def test_touch_update_kernel_equals_its_numpy_form():
    rng = np.random.default_rng(2)
    n, q_lo = 500, -20
    log = np.log(rng.dirichlet(np.ones(n)))
    p = np.exp(log)
    q = rng.integers(q_lo, 40, n).astype(np.int16)
    A, B = rng.random(61), rng.random(61)
    A[3] = 0.0
    R, P = rng.random(n) * 10.0, 0.3
    for tactile in (False, True):
        new_log, new_p = np.empty(n), np.empty(n)
        assert K.touch_update_q(log, p, q, q_lo, A, B, R, P, tactile, new_log, new_p) == 0
        v = A[q - q_lo] * R + B[q - q_lo] * P if tactile else A[q - q_lo]
        with np.errstate(divide="ignore"):
            want = bayes_reference(log, np.log(v))
        live = np.isfinite(want)
        np.testing.assert_allclose(new_log[live], want[live], atol=1e-12)
        np.testing.assert_allclose(new_p, np.exp(want), rtol=1e-12, atol=1e-300)


def test_the_information_gain_is_the_masked_kl_sum_bit_for_bit():
    """Belief.gain_bits against the numpy expression the env used before (the same terms
    in the same order, summed by numpy: equal, not close); cells without mass (-inf)
    are left out, and a loss of information reads 0."""
    rng = np.random.default_rng(2)
    b = Belief([np.linspace(-0.01, 0.01, 7)] * 3, 2)
    for _ in range(5):
        before = b.log.copy()
        p = rng.gamma(0.3, 1.0, b.shape)
        p[rng.random(p.shape) < 0.2] = 0.0
        p /= p.sum()
        with np.errstate(divide="ignore"):
            b.assign(np.log(p), p)
        live = p > 0
        want = max(float((p[live] * (b.log[live] - before[live])).sum() / math.log(2.0)), 0.0)
        assert b.gain_bits(before) == want
    assert b.gain_bits(b.log) == 0.0


def test_the_diffusion_kernel_is_scipys_convolution_bit_for_bit():
    """smooth_axis against scipy.ndimage.convolve1d (mode "nearest") along every axis,
    grids with a single cell along an axis included."""
    from scipy import ndimage

    rng = np.random.default_rng(6)
    for shape in ((2, 9, 7, 5), (1, 1, 6, 4), (3, 5, 1, 8)):
        p = rng.random(shape) ** 6
        for axis in range(3):
            share = float(rng.uniform(0.0, 1 / 3))
            want = ndimage.convolve1d(p, [share, 1.0 - 2.0 * share, share], axis=axis + 1,
                                      mode="nearest")
            got = np.empty_like(p)
            K.smooth_axis(p, axis, share, got)
            np.testing.assert_array_equal(got, want)


def test_entropy_and_run_sum_kernels_equal_the_direct_sums():
    env = gym.make("nbt_envs/MugCup-v0").unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(3)
    p = rng.gamma(0.2, 1.0, env.belief.shape)
    p[rng.random(p.shape) < 0.3] = 0.0
    p /= p.sum()
    with np.errstate(divide="ignore"):
        env.belief.assign(np.log(p), p.copy())
    h = env.belief.entropy_bits()
    assert h == pytest.approx(entropy_reference(p) / math.log(2.0), rel=1e-12)
    got = env.inference.blocked_mass(env.belief)
    want = blocked_mass_reference(env.inference.travel, p)
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-15)
    assert want.max() > 0.01 > want.min()        # some candidates masked, some not


def test_summed_volume_and_blocked_boxes_equal_numpy():
    rng = np.random.default_rng(5)
    p = rng.random((2, 4, 5, 6))
    S = np.empty((2, 5, 6, 7))
    K.summed_volume(p, S)
    want = np.zeros_like(S)
    want[:, 1:, 1:, 1:] = p.cumsum(axis=1).cumsum(axis=2).cumsum(axis=3)
    np.testing.assert_allclose(S, want, rtol=1e-13, atol=1e-13)
    env = gym.make("nbt_envs/MugCup-v0").unwrapped
    t = env.inference.tables
    boxes = t.blocked_boxes()
    M = len(t.prims)
    for a in rng.choice(len(t.candidates), 12, replace=False):
        b = t.travel[t.starts[a]:t.starts[a + 1]].reshape(M, *t.dims[a]) <= 0
        for m in range(M):
            idx = np.nonzero(b[m])
            if len(idx[0]) == 0:
                assert boxes[a, m, 0] >= boxes[a, m, 1]
                continue
            want = [v for i in idx for v in (i.min(), i.max() + 1)]
            np.testing.assert_array_equal(boxes[a, m], want)


@pytest.mark.parametrize("env_id", ["nbt_envs/MugCup-v0", "nbt_envs/Screwdriver-v0"])
def test_the_bounded_masks_decide_as_the_run_sums(env_id):
    # Oracle: the run sums of every candidate against the limit. Beliefs from broad to
    # concentrated, some of them on a candidate's blocked cells, so that both the bound
    # and the sums decide and some candidates are masked.
    env = gym.make(env_id).unwrapped
    env.reset(seed=0)
    inf = env.inference
    rng = np.random.default_rng(7)
    shape = env.belief.shape
    decided_both = [0, 0]
    by_bound = {True: 0, False: 0}
    for trial in range(12):
        p = rng.gamma(0.3, 1.0, shape) * np.exp(-trial * rng.random(shape))
        if trial % 3 == 2:      # most of the mass on one candidate's blocked cells
            a = int(rng.integers(len(env.candidates)))
            blocked = (inf.travel[a] <= 0).reshape(shape)
            if blocked.any():
                p = p + 50.0 * p.sum() / blocked.sum() * blocked * rng.random(shape)
        p /= p.sum()
        with np.errstate(divide="ignore"):
            env.belief.assign(np.log(p), p.copy())
        want = inf.blocked_mass(env.belief) <= 0.01
        np.testing.assert_array_equal(inf.masks(env.belief), want)
        decided_both[0] += int(want.sum())
        decided_both[1] += int((~want).sum())
        # Which path decided: the boxes' mass, re-aimed and clipped, in numpy.
        boxes, lo = inf.tables.blocked_boxes(), inf.offsets
        for a in range(len(env.candidates)):
            mass = 0.0
            for m in range(shape[0]):
                sl = tuple(slice(max(boxes[a, m, 2 * i] - lo[a, i], 0),
                                 max(min(boxes[a, m, 2 * i + 1] - lo[a, i], shape[i + 1]), 0))
                           for i in range(3))
                mass += p[m][sl].sum()
            by_bound[mass <= 0.01 - K.BOUND_MARGIN] += 1
    assert min(decided_both) > 0
    assert by_bound[True] > 0 and by_bound[False] > 0


def test_bisection_is_numpys_searchsorted():
    rng = np.random.default_rng(2)
    for n in (1, 2, 7, 33):
        a = np.sort(rng.choice(np.linspace(-1, 1, 9), n))           # ties included
        xs = np.concatenate([a, rng.uniform(-1.5, 1.5, 40), [-np.inf, np.inf, np.nan]])
        for x in xs:
            for right in (False, True):
                want = np.searchsorted(a, x, side="right" if right else "left")
                assert K._bisect(a, x, right) == want, (a, x, right)
