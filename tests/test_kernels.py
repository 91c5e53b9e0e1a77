"""Every compiled kernel against its plain numpy reference (nbt_envs._kernels' docstring)."""

import math

import gymnasium as gym
import mujoco
import numpy as np
import pytest

import nbt_envs  # noqa: F401
from nbt_envs import _kernels as K
from nbt_envs.belief import Belief, bayes_reference, entropy_reference
from nbt_envs.geometry import (
    _KERNEL_KIND,
    PackedPrimitives,
    _sdf_local,
    near_blocks,
    near_surface_distance,
    object_primitives,
)
from nbt_envs.inference import blocked_mass_reference
from nbt_envs.scenes import Scene
from nbt_envs.sensing import MeasurementModel, SensorNoise, tactile_log_density

G = mujoco.mjtGeom
KINDS = [(G.mjGEOM_BOX, [0.02, 0.01, 0.03]), (G.mjGEOM_CYLINDER, [0.015, 0.03, 0.0]),
         (G.mjGEOM_CAPSULE, [0.01, 0.02, 0.0]), (G.mjGEOM_SPHERE, [0.02, 0.0, 0.0]),
         (G.mjGEOM_PLANE, [1.0, 1.0, 0.01])]


@pytest.mark.parametrize("kind, size", KINDS)
def test_sdf_kernel_equals_the_closed_forms(kind, size):
    rng = np.random.default_rng(int(kind))
    p = rng.normal(0.0, 0.03, (300, 3))
    s = np.array(size, float)
    want_d, want_g = _sdf_local(kind, p, s)
    for i in range(len(p)):
        d, gx, gy, gz = K._sdf(_KERNEL_KIND[kind], *p[i], *s)
        assert d == pytest.approx(want_d[i], abs=1e-15)
        np.testing.assert_allclose([gx, gy, gz], want_g[i], atol=1e-12)


def test_density_kernel_equals_eqs_10_11():
    mm = MeasurementModel.for_grid(SensorNoise(0.01, 0.02, 0.001, 0.05), 0.0025)
    rng = np.random.default_rng(0)
    for _ in range(200):
        d = rng.normal(0.0, 2 * mm.sigma_p)
        n_model, n_meas = rng.normal(size=3), rng.normal(size=3)
        n_model /= np.linalg.norm(n_model)
        n_meas /= np.linalg.norm(n_meas)
        dx, dy, dz = n_model - n_meas
        got = max(K._density(d, dx, dy, dz, mm.sigma_p, mm.sigma_n, mm.log_norm),
                  mm.tactile_floor)
        want = tactile_log_density(d, n_model, n_meas, mm)
        if abs(d) <= mm.cutoff:
            assert got == pytest.approx(float(want), abs=1e-9)
    assert tactile_log_density(2 * mm.cutoff, [0, 0, 1], [0, 0, 1], mm) == mm.tactile_floor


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
        best, normal, out = np.empty(shape), np.empty((*shape, 3)), np.ones(13 ** 3)
        K.tactile_factor_all(pk.kinds, pk.pos, pk.rot, pk.size, pk.ext, pk.plane_axis,
                             pk.owner, z, n, *axes, mm.cutoff, mm.sigma_p, mm.sigma_n,
                             mm.log_norm, mm.tactile_floor, best, normal, out)
        d, nrm = near_surface_distance(prims, z, axes, mm.cutoff)
        want = np.exp(tactile_log_density(d, nrm, n, mm)).ravel()
        np.testing.assert_allclose(out, want, rtol=1e-9, atol=0.0)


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


def test_entropy_and_run_sum_kernels_equal_the_direct_sums():
    env = gym.make("nbt_envs/MugCup-v0", grid_spacing=0.005).unwrapped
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
