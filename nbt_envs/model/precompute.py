"""The precompute of a task configuration: its tables from the task's MJCF, and the
belief's model built on them.

:func:`tables_for` computes the candidate templates (the paper's, or the generated set
backed off from the prior) and their first-contact travel over every template's extended
grid (:class:`nbt_envs.model.tables.Tables`), predicted by :mod:`nbt_envs.model.geometry` from the
belief's own compiled copies of the task's scenes (never from a simulation): once per
configuration, shared in the process and kept on disk (:mod:`nbt_envs.model._cache`).
:func:`inference_model` is the one factory of the belief's model of a task
(:class:`nbt_envs.model.inference.InferenceModel` in a
:class:`~nbt_envs.model.inference.BeliefConfig`): the env is built on it, and so can an agent
be without one.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
from tqdm import tqdm

from nbt_envs.model import _cache
from nbt_envs.model.candidates import backed_off, generated, reaim_extent
from nbt_envs.model.geometry import PartMotion, first_contact_reading
from nbt_envs.model.inference import BeliefConfig, InferenceModel
from nbt_envs.model.primitives import PackedPrimitives, object_primitives
from nbt_envs.model.sensing import MeasurementModel, quantize_travel, travel_range
from nbt_envs.model.tables import (
    Tables,
    check_memory,
    extended_axes,
    grid_axes,
    grid_points,
    grid_window,
    precompute_threads,
    reading_classes,
)
from nbt_envs.world.hand import HandModel
from nbt_envs.world.scenes import Scene

COARSE_POINTS = 5
"""Hypotheses per axis of the coarse prior grid a generated start is backed off from."""
MIN_USABLE = 0.01
"""A generated candidate is dropped when it starts in contact for all but this share of
the prior (over every model): it could never be used."""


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
    (:mod:`nbt_envs.model._cache`) between processes. The geometry is read from the belief's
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


def cached(spec, spacing: float, action_set: str) -> bool:
    """Whether the tables of this configuration are at hand, in this process or in the
    disk cache (a first env then reads them instead of precomputing them)."""
    key = (spec.name, float(spacing), action_set)
    return key in _TABLES or _cache.has(key, spec)


def clear_tables() -> None:
    """Forget the tables computed in this process (the disk cache stays)."""
    _TABLES.clear()


def inference_model(spec, config: BeliefConfig | None = None) -> InferenceModel:
    """The belief's model of task ``spec`` (a :class:`~nbt_envs.envs.task.TaskSpec`) in the
    configuration ``config`` (default :class:`~nbt_envs.model.inference.BeliefConfig`'s): the
    tables of its grid and action set (refused beyond its ``max_memory_gb``), the
    measurement model of its noise, re-aiming, Eq. 1's diffusion (the task's unless the
    configuration says), the stopping rule and path pruning."""
    config = BeliefConfig() if config is None else config
    if not isinstance(config, BeliefConfig):
        raise ValueError(f"config must be a BeliefConfig or None, got {type(config).__name__}")
    check_memory(spec, config.grid_spacing, config.action_set, config.max_memory_gb)
    tables = tables_for(spec, config.grid_spacing, config.action_set)
    return InferenceModel(tables, MeasurementModel.for_grid(config.noise, config.grid_spacing),
                          spec.n_models, reaim=config.reaim, spec=spec, config=config)
