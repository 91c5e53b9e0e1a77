"""The precompute of a task configuration: the inference tables, from the task's MJCF.

The grid, the candidates (the paper's, or the generated set backed off from the prior)
and the first-contact travel of every candidate for every cell and model, predicted by
:mod:`nbt_envs.geometry` from the belief's own compiled copies of the task's scenes
(never from a simulation). Computed once per configuration, shared in the process and
kept on disk (:mod:`nbt_envs._cache`).
"""

from __future__ import annotations

import math

import numpy as np
from tqdm import tqdm

from nbt_envs import _cache
from nbt_envs.candidates import backed_off, generated
from nbt_envs.geometry import PackedPrimitives, PartMotion, first_contact_travel, object_primitives
from nbt_envs.hand import HandModel
from nbt_envs.inference import Tables
from nbt_envs.scenes import Scene
from nbt_envs.sensing import quantize_travel, travel_range

BYTES_PER_CELL = 56
"""Memory per joint cell besides the tables: log and probability, the update's outputs,
the tactile scratch (distance and normal)."""
K_BOUND = {"paper": 3, "generated": 256}
"""The most candidates an action set has (the memory estimate's bound; the mug's generated
set has 253)."""
COARSE_POINTS = 5
"""Hypotheses per axis of the coarse prior grid a generated start is backed off from."""
MIN_USABLE = 0.01
"""A generated candidate is dropped when it starts in contact for all but this share of
the prior (over every model): it could never be used."""


def grid_axes(half_width, spacing: float) -> list:
    """Cell centres per axis: symmetric about 0, ``spacing`` apart, within the half-width."""
    axes = []
    for h in half_width:
        n = math.floor(2 * h / spacing + 1e-9) + 1
        axes.append((np.arange(n) - (n - 1) / 2) * spacing)
    return axes


def _runs(rows: np.ndarray) -> tuple:
    """The True entries of each row of a bool (K, n) array as index runs: (starts, ends,
    offsets), row k's runs being offsets[k]:offsets[k + 1]. Blocked cells come in long
    runs (contiguous in z), so summing over them is a few contiguous passes."""
    b = np.zeros((rows.shape[0], rows.shape[1] + 2), dtype=np.int8)
    b[:, 1:-1] = rows
    d = np.diff(b, axis=1)
    ks, starts = np.nonzero(d == 1)
    _, ends = np.nonzero(d == -1)
    offsets = np.zeros(rows.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(ks, minlength=rows.shape[0]), out=offsets[1:])
    return starts.astype(np.int64), ends.astype(np.int64), offsets


def _candidates_and_travel(spec, action_set, prims, hand, origin, points):
    """The candidates and their first-contact travel per model and cell (the costly part)."""
    half = np.array(spec.half_width)
    c = [np.linspace(-h, h, COARSE_POINTS) for h in half]
    coarse = np.stack(np.meshgrid(*c, indexing="ij"), -1).reshape(-1, 3)
    if action_set == "paper":
        cands = list(spec.paper_actions(origin, half))
    else:
        cands = generated(prims[spec.generator_model], origin, half, spec.table,
                          approach=spec.approach, hand=hand)
        cands = [backed_off(a, prims[spec.clearance_model], hand, coarse) for a in cands]
    # The first env of a configuration waits for this (seconds to half a minute): show it
    # at a terminal (tqdm stays silent where stderr is not one).
    bar = tqdm(cands, desc=f"nbt_envs: first contact of {spec.env_id}'s {action_set} "
                           f"candidates ({len(prims)} models x {len(points):,} cells, once)",
               unit="candidate", leave=False, disable=None)
    u = np.stack([np.stack([quantize_travel(first_contact_travel(p, hand, a, points), a.T)
                            for p in prims]) for a in bar])
    if action_set == "generated":
        usable = (u > 0).mean(axis=(1, 2)) > MIN_USABLE
        cands = [a for a, ok in zip(cands, usable, strict=True) if ok]
        u = u[usable]
    return cands, u


_TABLES: dict = {}


REACH = 1.0
"""Every candidate's palm path lies within this distance (m) of the object's origin."""


def _checker(spec, action_set: str, n_cells: int, origin: np.ndarray):
    """The check a cached ``(candidates, travel)`` must pass to be this configuration's."""
    names = None
    if action_set == "paper":
        names = [a.name for a in spec.paper_actions(origin, np.array(spec.half_width))]

    def check(cands, travel):
        want = (spec.n_models, n_cells)
        if not cands or travel.shape != (len(cands), *want):
            raise ValueError(f"travel has shape {travel.shape}, the configuration needs "
                             f"({len(cands)}, {want[0]}, {want[1]})")
        if names is not None and [c.name for c in cands] != names:
            raise ValueError("the candidates are not the task's paper actions")
        for c, row in zip(cands, travel, strict=True):
            lo, hi = travel_range(c.T)
            if row.min() < lo or row.max() > hi:
                raise ValueError(f"travel of {c.name!r} leaves [{lo}, {hi}]")
            if np.abs(c.positions - origin).max() > REACH:
                raise ValueError(f"candidate {c.name!r} lies more than {REACH} m from the "
                                 "object")
    return check


def tables_for(spec, spacing: float, action_set: str) -> Tables:
    """The tables of a task configuration: shared in the process, kept on disk
    (:mod:`nbt_envs._cache`) between processes. The geometry is read from the belief's
    own compiled copies of the task's MJCF (one per model), never from a simulation."""
    key = (spec.name, float(spacing), action_set)
    if key in _TABLES:
        return _TABLES[key]
    axes = grid_axes(spec.half_width, spacing)
    grids = np.meshgrid(*axes, indexing="ij")
    points = np.stack([g.ravel() for g in grids], axis=1)
    scenes = [Scene.build(n, r) for n, r in spec.scenes]
    prims = [object_primitives(s.model, s.data) for s in scenes]
    hand = HandModel.from_model(scenes[0].model)
    origin = scenes[spec.reference_model].nominal_position
    stored = _cache.load(key, spec, _checker(spec, action_set, len(points), origin))
    if stored is not None:
        cands, u = stored
    else:
        cands, u = _candidates_and_travel(spec, action_set, prims, hand, origin, points)
        _cache.store(key, spec, cands, u)
    steps = [float(PartMotion.of(hand, a).lengths.max()) / (a.T - 1) for a in cands]
    tables = Tables(axes, points, prims, origin, cands, u, np.array(steps),
                    _runs(u.reshape(len(cands), -1) <= 0), PackedPrimitives.of(prims))
    _TABLES[key] = tables
    return tables


def memory_estimate(spec, spacing: float, action_set: str) -> tuple[int, float]:
    """(joint cells, bytes) a configuration needs: the int16 first-contact table of every
    candidate, the float64 first-contact travel of one candidate while it is computed, and
    :data:`BYTES_PER_CELL` per cell."""
    cells = spec.n_models * int(np.prod([len(a) for a in grid_axes(spec.half_width, spacing)]))
    return cells, float(cells) * (BYTES_PER_CELL + 8 + 2 * K_BOUND[action_set])


def check_memory(spec, spacing: float, action_set: str, limit_gb: float) -> None:
    """A ``ValueError`` with the estimate when a configuration needs more than ``limit_gb``."""
    cells, need = memory_estimate(spec, spacing, action_set)
    if need > limit_gb * 1e9:
        raise ValueError(f"grid_spacing={spacing} gives {cells:,} joint cells of "
                         f"{spec.env_id}, about {need / 1e9:.2f} GB (limit {limit_gb} GB): a "
                         "coarser grid_spacing, or max_memory_gb above the estimate to allow it")


def clear_tables() -> None:
    """Forget the tables computed in this process (the disk cache stays)."""
    _TABLES.clear()
