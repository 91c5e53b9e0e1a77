"""The belief's model of any touch, computed when it is asked for (the ground of the
continuous actions: issue "Touch anywhere").

The templates' tables (:mod:`nbt_envs.model.tables`) are precomputed for a fixed set of touches
re-aimed by whole grid cells. A touch of any other pose (another direction, roll or aim)
needs its own first-contact travel and reading class for every cell and model; that is
one template's table over the grid itself (no re-aiming extent), from the same geometry
on the same global lattice (:func:`nbt_envs.model.geometry.first_contact_reading`), so a
template's own pose gives its precomputed table exactly (tested). :class:`TouchModels`
builds the :class:`~nbt_envs.model.inference.InferenceModel` of one such touch (its update,
Eq. 2, and its masks are the templates' code) and keeps the most recent ones, keyed by
the touch's pose rounded to :data:`POSE_RESOLUTION`: a touch asked for again, or one
within the resolution of it, is not computed twice. Never reads a simulation.
"""

from __future__ import annotations

from collections import OrderedDict
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from nbt_envs.model.geometry import PartMotion, first_contact_reading
from nbt_envs.model.inference import InferenceModel
from nbt_envs.model.sensing import MeasurementModel, quantize_travel, travel_range
from nbt_envs.model.tables import Tables, precompute_threads, reading_classes
from nbt_envs.world.actions import TouchAction
from nbt_envs.world.hand import HandModel

POSE_RESOLUTION = 1e-4
"""Two touches whose start and end positions (m), orientation quaternion and openings (m)
agree to this are the same touch to the cache."""
CACHE_SIZE = 64
"""Touch models kept (the least recently used go first)."""


def touch_tables(tables: Tables, hand: HandModel, action: TouchAction,
                 cells: np.ndarray | None = None) -> Tables:
    """The one-touch :class:`~nbt_envs.model.tables.Tables` of ``action`` over the grid of
    ``tables`` (its axes, models' primitives and origin): its first-contact travel and
    reading classes for every cell and model, extent 0 (the touch is aimed as it is). The
    models are independent: a thread each, up to :func:`nbt_envs.model.tables.precompute_threads`
    (the compiled kernels release the GIL; the models keep their order).

    ``cells`` (bool, ``(models, points)``): compute only those; every other cell reads as
    never touched (the largest travel, class 0). Exact for whatever gives those cells no
    mass (the contact IG of a belief without mass outside ``cells``); the reading classes
    are numbered over the kept cells, so their count (a false positive's readings in the
    whole-reading IG) is the kept cells'."""
    if not isinstance(action, TouchAction):
        raise ValueError(f"action must be a TouchAction, got {type(action).__name__}")
    n_points = len(tables.points)
    if cells is not None:
        cells = np.asarray(cells)
        if cells.dtype != bool or cells.shape != (len(tables.prims), n_points):
            raise ValueError(f"cells must be a bool array of shape ({len(tables.prims)}, "
                             f"{n_points}), got {cells.dtype} {cells.shape}")

    def one(m):
        if cells is None:
            u, code = first_contact_reading(tables.prims[m], hand, action, tables.points)
            return quantize_travel(u, action.T), code
        travel = np.full(n_points, travel_range(action.T)[1], dtype=np.int16)
        codes = np.full(n_points, -1, dtype=np.int64)
        if cells[m].any():                      # a model may keep no cell at all
            u, code = first_contact_reading(tables.prims[m], hand, action,
                                            tables.points[cells[m]])
            travel[cells[m]] = quantize_travel(u, action.T)
            codes[cells[m]] = code
        return travel, codes

    models = range(len(tables.prims))
    workers = min(precompute_threads(), len(tables.prims))
    if workers > 1:
        with ThreadPoolExecutor(max_workers=workers) as pool:
            got = list(pool.map(one, models))
    else:
        got = [one(m) for m in models]
    travel = np.concatenate([u for u, _ in got])
    reading = reading_classes(np.concatenate([c for _, c in got]))
    step = float(PartMotion.of(hand, action).lengths.max()) / (action.T - 1)
    return Tables(tables.axes, tables.spacing, tables.points, tables.prims, tables.origin,
                  [action], travel, np.zeros((1, 3), dtype=np.int64), np.array([step]),
                  tables.packed, reading)


def pose_key(action: TouchAction) -> tuple:
    """The cache's key of a touch: its kind, surface, samples and pose in
    :data:`POSE_RESOLUTION` units."""
    pose = np.concatenate([action.positions[0], action.positions[-1], action.quat,
                           action.openings[[0, -1]]])
    return (action.kind, action.surface, int(action.T),
            tuple(np.rint(pose / POSE_RESOLUTION).astype(np.int64).tolist()))


class TouchModels:
    """The :class:`~nbt_envs.model.inference.InferenceModel` of any touch over one
    configuration's grid (``tables``, ``measurement``, ``n_models`` as the env's own
    model; ``hand`` the belief's hand), built on demand and kept for the last
    ``size`` touches."""

    def __init__(self, tables: Tables, measurement: MeasurementModel, n_models: int,
                 hand: HandModel, size: int = CACHE_SIZE):
        if isinstance(size, bool) or not isinstance(size, int) or size < 1:
            raise ValueError(f"size must be an integer >= 1, got {size!r}")
        self.tables, self.measurement, self.n_models = tables, measurement, int(n_models)
        self.hand, self.size = hand, size
        self._models: OrderedDict = OrderedDict()
        self.built = 0                               # models computed (not found)

    def model(self, action: TouchAction, cells: np.ndarray | None = None) -> InferenceModel:
        """The belief's model of ``action`` (candidate 0 of it, never re-aimed); with
        ``cells``, its tables at those cells only (:func:`touch_tables`; not kept)."""
        if cells is not None:
            return InferenceModel(touch_tables(self.tables, self.hand, action, cells),
                                  self.measurement, self.n_models, reaim=False)
        key = pose_key(action)
        if key in self._models:
            self._models.move_to_end(key)
            return self._models[key]
        one = InferenceModel(touch_tables(self.tables, self.hand, action), self.measurement,
                             self.n_models, reaim=False)
        self.built += 1
        self._models[key] = one
        if len(self._models) > self.size:
            self._models.popitem(last=False)
        return one

    def __len__(self) -> int:
        return len(self._models)
