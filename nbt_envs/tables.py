"""The precompute of a task configuration: the inference tables, from the task's MJCF.

The grid, the candidate templates (the paper's, or the generated set backed off from the
prior) and the first-contact travel of every template for every model over a grid
*extended* beyond the prior box across the directions it re-aims in
(:func:`nbt_envs.candidates.reaim_extent`), predicted by :mod:`nbt_envs.geometry` from
the belief's own compiled copies of the task's scenes (never from a simulation).
Translating a template by a whole grid vector ``g`` shifts its table over the grid
(``u'(x) = u(x - g)``), so re-aiming at the current belief is a slice of the extended
table (:meth:`Tables.table`). Computed once per configuration, shared in the process and
kept on disk (:mod:`nbt_envs._cache`).
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor

import numpy as np
from tqdm import tqdm

from nbt_envs import _cache
from nbt_envs._kernels import code_ranks
from nbt_envs.candidates import backed_off, generated, reaim_extent
from nbt_envs.geometry import (
    PackedPrimitives,
    PartMotion,
    first_contact_reading,
    object_primitives,
    strip_position,
)
from nbt_envs.hand import HandModel
from nbt_envs.inference import Tables, grid_window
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


def extended_axes(axes: list, extent) -> list:
    """The cell centres of the grid ``axes`` extended by ``extent[i]`` cells on both sides
    of axis i (same spacing)."""
    out = []
    for a, e in zip(axes, extent, strict=True):
        step = float(a[1] - a[0]) if len(a) > 1 else 0.0
        out.append(np.concatenate([a[0] - step * np.arange(e, 0, -1), a,
                                   a[-1] + step * np.arange(1, e + 1)]))
    return out


def grid_points(axes: list) -> np.ndarray:
    """(cells, 3): the offsets of the grid ``axes`` span, x slowest, z fastest."""
    grids = np.meshgrid(*axes, indexing="ij")
    return np.stack([g.ravel() for g in grids], axis=1)


def _candidates_and_travel(spec, action_set, prims, hand, origin, axes):
    """The templates, their re-aiming extents and their first-contact travel per model
    over their extended grids, flat (the costly part)."""
    half = np.array(spec.half_width)
    c = [np.linspace(-h, h, COARSE_POINTS) for h in half]
    coarse = np.stack(np.meshgrid(*c, indexing="ij"), -1).reshape(-1, 3)
    # The first env of a configuration waits for these two steps (seconds to a minute
    # or more): each shows a bar at a terminal (tqdm stays silent where stderr is not
    # one), short enough to leave the count visible in 80 columns.
    def bar(items, what, total=None):
        return tqdm(items, total=total, desc=f"nbt_envs {spec.env_id} {what} (once)",
                    unit="template", leave=False, disable=None)

    if action_set == "paper":
        cands = list(spec.paper_actions(origin, half))
        if spec.clear_of_all_models:    # the paper's poses, started clear of every model
            every = [p for model in prims for p in model]
            cands = [backed_off(a, every, hand, coarse) for a in bar(cands, "clear starts")]
    else:
        cands = generated(prims[spec.generator_model], origin, half, spec.table,
                          approach=spec.approach, hand=hand)
        if spec.extra_actions is not None:
            cands += list(spec.extra_actions(origin, half))
        clear = ([p for model in prims for p in model] if spec.clear_of_all_models
                 else prims[spec.clearance_model])
        cands = [backed_off(a, clear, hand, coarse) for a in bar(cands, "clear starts")]
    n = [len(a) for a in axes]

    def one(a):
        e = reaim_extent(a, n)
        pts = grid_points(extended_axes(axes, e))
        got = [first_contact_reading(p, hand, a, pts) for p in prims]
        return (np.concatenate([quantize_travel(u, a.T) for u, _ in got]),
                reading_classes(np.concatenate([c for _, c in got])), e)

    # The templates are independent: a thread each (numpy and the compiled kernels release
    # the GIL); the results keep the templates' order, whatever the number of threads.
    workers = precompute_threads()
    if workers == 1:
        results = [one(a) for a in bar(cands, "first contacts")]
    else:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            results = list(bar(pool.map(one, cands), "first contacts", len(cands)))
    rows = [r[0] for r in results]
    readings = [r[1] for r in results]
    extents = [r[2] for r in results]
    extent = np.array(extents, dtype=np.int64)
    if action_set == "generated":
        usable = [(grid_window(u, e, n, len(prims), np.zeros(3, dtype=np.int64)) > 0).mean()
                  > MIN_USABLE for u, e in zip(rows, extent, strict=True)]
        cands = [a for a, ok in zip(cands, usable, strict=True) if ok]
        rows = [u for u, ok in zip(rows, usable, strict=True) if ok]
        readings = [r for r, ok in zip(readings, usable, strict=True) if ok]
        extent = extent[np.array(usable, dtype=bool)]
    return cands, np.concatenate(rows), extent, np.concatenate(readings)


def precompute_threads() -> int:
    """Threads the precompute uses: ``$NBT_ENVS_THREADS``, else one per core (at most 8)."""
    text = os.environ.get("NBT_ENVS_THREADS")
    if text is not None:
        try:
            k = int(text)
        except ValueError:
            k = 0
        if k < 1:
            raise ValueError(f"NBT_ENVS_THREADS must be an integer >= 1, got {text!r}")
        return k
    return max(1, min(8, os.cpu_count() or 1))


MAX_READINGS = 255
"""Reading classes one template tells apart at most (they are stored as uint8)."""


def reading_classes(codes: np.ndarray) -> np.ndarray:
    """The :func:`nbt_envs.geometry.first_contact_reading` codes of one template's cells as
    local class ids 0..F-1 (uint8; cells never touched count as class 0). Where a template
    has more than :data:`MAX_READINGS` classes, the position bins are left out (the
    normal bins alone)."""
    codes = np.ascontiguousarray(codes, dtype=np.int64)
    ids = np.empty(len(codes), dtype=np.uint8)
    if code_ranks(codes, MAX_READINGS, ids) > MAX_READINGS:
        codes = np.where(codes >= 0, strip_position(codes), codes)
        code_ranks(codes, MAX_READINGS, ids)
    return ids


_TABLES: dict = {}


REACH = 1.0
"""Every candidate's palm path lies within this distance (m) of the object's origin."""


def _checker(spec, action_set: str, n: list, origin: np.ndarray):
    """The check a cached ``(candidates, travel, extent)`` must pass to be this
    configuration's."""
    names = None
    if action_set == "paper":
        names = [a.name for a in spec.paper_actions(origin, np.array(spec.half_width))]

    def check(cands, travel, extent, reading):
        if not cands or extent.shape != (len(cands), 3):
            raise ValueError(f"extent has shape {extent.shape}, the configuration needs "
                             f"({len(cands)}, 3)")
        want = [reaim_extent(c, n) for c in cands]
        if not np.array_equal(extent, np.array(want)):
            raise ValueError("the re-aiming extents are not the configuration's")
        sizes = [spec.n_models * int(np.prod(np.asarray(n) + 2 * e)) for e in extent]
        if travel.ndim != 1 or len(travel) != sum(sizes):
            raise ValueError(f"travel has shape {travel.shape}, the configuration needs "
                             f"({sum(sizes)},)")
        if reading.shape != travel.shape:
            raise ValueError(f"reading has shape {reading.shape}, travel {travel.shape}")
        if names is not None and [c.name for c in cands] != names:
            raise ValueError("the candidates are not the task's paper actions")
        start = 0
        for c, size in zip(cands, sizes, strict=True):
            lo, hi = travel_range(c.T)
            row = travel[start:start + size]
            start += size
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
    n = [len(a) for a in axes]
    points = grid_points(axes)
    scenes = [Scene.build(name, r) for name, r in spec.scenes]
    prims = [object_primitives(s.model, s.data) for s in scenes]
    hand = HandModel.from_model(scenes[0].model)
    origin = scenes[spec.reference_model].nominal_position
    stored = _cache.load(key, spec, _checker(spec, action_set, n, origin))
    if stored is not None:
        cands, u, extent, reading = stored
    else:
        cands, u, extent, reading = _candidates_and_travel(spec, action_set, prims, hand,
                                                           origin, axes)
        _cache.store(key, spec, cands, u, extent, reading)
    steps = [float(PartMotion.of(hand, a).lengths.max()) / (a.T - 1) for a in cands]
    tables = Tables(axes, float(spacing), points, prims, origin, cands, u, extent, np.array(steps),
                    PackedPrimitives.of(prims), reading)
    _TABLES[key] = tables
    return tables


EXTENT_BOUND = {"paper": 8, "generated": 4}
"""Cells of a template's extended table per grid cell, at most on average over an action
set: a template re-aiming along two axes at full reach has 4 (2 x 2), along three at half
reach 3.4 (1.5 ** 3), a pinch 7.5 (three at full reach); a generated set has one or two
pinches among 68-253 templates, a paper set may be one of three."""


def memory_estimate(spec, spacing: float, action_set: str) -> tuple[int, float]:
    """(joint cells, bytes) a configuration needs, at most: the int16 extended first-contact
    table and the uint8 reading classes of every template (:data:`EXTENT_BOUND`) and the
    re-aimed copies an env may materialize, the float64 first-contact travel of one
    template while it is computed (up to 8 cells per grid cell), and
    :data:`BYTES_PER_CELL` per cell."""
    cells = spec.n_models * int(np.prod([len(a) for a in grid_axes(spec.half_width, spacing)]))
    ext = EXTENT_BOUND[action_set]
    per_cell = BYTES_PER_CELL + 8 * 8 + 3 * K_BOUND[action_set] * (ext + 1)
    return cells, float(cells) * per_cell


def check_memory(spec, spacing: float, action_set: str, limit_gb: float) -> None:
    """A ``ValueError`` with the estimate when a configuration needs more than ``limit_gb``."""
    cells, need = memory_estimate(spec, spacing, action_set)
    if need > limit_gb * 1e9:
        raise ValueError(f"grid_spacing={spacing} gives {cells:,} joint cells of "
                         f"{spec.env_id}, about {need / 1e9:.2f} GB (limit {limit_gb} GB): a "
                         "coarser grid_spacing, or max_memory_gb above the estimate to allow it")


def cached(spec, spacing: float, action_set: str) -> bool:
    """Whether the tables of this configuration are at hand, in this process or in the
    disk cache (a first env then reads them instead of precomputing them)."""
    key = (spec.name, float(spacing), action_set)
    return key in _TABLES or _cache.has(key, spec)


def clear_tables() -> None:
    """Forget the tables computed in this process (the disk cache stays)."""
    _TABLES.clear()
