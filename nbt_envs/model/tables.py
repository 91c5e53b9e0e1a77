"""The belief's tables of a task configuration, and the grid they live on.

:class:`Tables` holds what a configuration shares across envs and episodes: the grid, the
candidate templates and the first-contact travel of every template for every model over
a grid *extended* beyond the prior box across the directions it re-aims in
(:func:`nbt_envs.model.candidates.reaim_extent`), with the class of the tactile reading of each
first contact. Translating a template by a whole grid vector ``g`` shifts its table over
the grid (``u'(x) = u(x - g)``), so re-aiming at the current belief is a slice of the
extended table (:meth:`Tables.table`, :func:`grid_window`). The model's side: they are
computed from the task's MJCF by :func:`nbt_envs.model.precompute.tables_for`, which this module
never imports.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, field

import numpy as np

from nbt_envs.model._kernels import blocked_boxes, code_ranks
from nbt_envs.model.primitives import PackedPrimitives
from nbt_envs.model.readings import strip_position

ACTION_SETS = ("generated", "paper")
"""The candidate sets a configuration may have: generated from the model's faces (Section
III-C), or the paper's three actions of the task."""
BYTES_PER_CELL = 56
"""Memory per joint cell besides the tables: log and probability, the update's outputs,
the tactile scratch (distance and normal)."""
K_BOUND = {"paper": 3, "generated": 256}
"""The most candidates an action set has (the memory estimate's bound; the mug's generated
set has 253)."""
def grid_window(flat: np.ndarray, extent, n, n_models: int, shift) -> np.ndarray:
    """(models, n[0], n[1], n[2]): the grid's view of one template's flat extended table
    ((models, n + 2 extent) cells) for the template translated by the grid vector
    ``shift``: cell x reads the table at x - shift."""
    e = np.asarray(extent)
    full = flat.reshape(n_models, *(np.asarray(n) + 2 * e))
    lo = e - np.asarray(shift)
    return full[:, lo[0]:lo[0] + n[0], lo[1]:lo[1] + n[1], lo[2]:lo[2] + n[2]]


@dataclass
class Tables:
    """What a configuration shares across envs and episodes (computed once)."""

    axes: list                    # three 1-D arrays of cell centres (m, offsets)
    spacing: float                # the grid spacing (m)
    points: np.ndarray            # (cells, 3) offsets
    prims: list                   # the object primitives of each model (nominal pose)
    origin: np.ndarray            # nominal object origin (world)
    candidates: list              # the templates, at the nominal aim
    travel: np.ndarray            # flat int16: first contact (step quanta) of every template
                                  # over its extended grid (:meth:`table`), concatenated
    extent: np.ndarray            # (K, 3) int: cells each template may re-aim by, per axis
    step_length: np.ndarray       # (K,): travel (m) of the leading part per step
    packed: PackedPrimitives      # the primitives of every model, for the compiled kernels
    reading: np.ndarray           # flat uint8, beside ``travel``: the class of the tactile
                                  # reading of that first contact (its template's own ids,
                                  # :func:`nbt_envs.model.geometry.first_contact_reading`)
    weights: dict = field(default_factory=dict)   # per candidate: step weights (on demand)
    starts: np.ndarray = field(init=False)

    dims: np.ndarray = field(init=False)
    n_readings: np.ndarray = field(init=False)
    _z_runs: tuple | None = field(init=False, default=None)
    _boxes: np.ndarray | None = field(init=False, default=None)

    def __post_init__(self):
        n = np.array([len(a) for a in self.axes])
        self.dims = (n[None, :] + 2 * np.asarray(self.extent)).astype(np.int64)   # (K, 3)
        sizes = [len(self.prims) * int(np.prod(d)) for d in self.dims]
        self.starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
        if self.starts[-1] != len(self.travel):
            raise ValueError(f"travel has {len(self.travel)} entries, the extents need "
                             f"{self.starts[-1]}")
        if self.reading.shape != self.travel.shape or self.reading.dtype != np.uint8:
            raise ValueError(f"reading must be uint8 of travel's shape {self.travel.shape}, "
                             f"got {self.reading.dtype} {self.reading.shape}")
        self.n_readings = np.array([int(self.reading[a:b].max()) + 1 if b > a else 1
                                    for a, b in zip(self.starts[:-1], self.starts[1:],
                                                    strict=True)], dtype=np.int64)

    def z_runs(self) -> tuple:
        """The blocked cells (travel <= 0) of every extended table as runs along z
        (:func:`z_runs_of`), for :func:`nbt_envs.model._kernels.shifted_run_sums`; computed once
        per configuration, on first use."""
        if self._z_runs is None:
            self._z_runs = z_runs_of(self.travel <= 0, self.dims, self.starts)
        return self._z_runs

    def blocked_boxes(self) -> np.ndarray:
        """(K, models, 6) int: per template and model, the bounding box (x0, x1, y0, y1, z0,
        z1, half-open, in its extended table's cells) of its blocked cells; x0 >= x1 where
        there are none (:func:`nbt_envs.model._kernels.blocked_boxes`, once, on first use)."""
        if self._boxes is None:
            base, ptr, z0s, z1s = self.z_runs()
            boxes = np.empty((len(self.candidates), len(self.prims), 6), dtype=np.int64)
            blocked_boxes(self.dims, len(self.prims), base, ptr, z0s, z1s, boxes)
            self._boxes = boxes
        return self._boxes

    def table(self, a: int, shift=(0, 0, 0), reading: bool = False) -> np.ndarray:
        """(models, nx, ny, nz) int16: the first-contact travel of template ``a``
        translated by the grid vector ``shift`` (|shift| <= :attr:`extent`), over the grid
        (a view, :func:`grid_window`); ``reading``: the uint8 reading classes instead."""
        e = self.extent[a]
        g = np.asarray(shift, dtype=np.int64)
        if np.any(np.abs(g) > e):
            raise ValueError(f"shift {g.tolist()} of candidate {a} exceeds its extent "
                             f"{e.tolist()}")
        flat = self.reading if reading else self.travel
        return grid_window(flat[self.starts[a]:self.starts[a + 1]], e,
                           [len(x) for x in self.axes], len(self.prims), g)


def z_runs_of(flags: np.ndarray, dims: np.ndarray, starts: np.ndarray) -> tuple:
    """The True cells of ``flags`` (bool, flat beside :attr:`Tables.travel`: template a's
    (models, X, Y, Z) = ``dims[a]`` table at ``starts[a]:starts[a + 1]``) as runs along z:
    (row_base (K,), row_ptr, z0s, z1s): z-row r = row_base[a] + (m X + X') Y + Y' of
    template a's table has the runs row_ptr[r]:row_ptr[r + 1], each over [z0, z1)."""
    bases, counts, z0s, z1s = [], [], [], []
    rows = 0
    for a in range(len(dims)):
        Z = dims[a, 2]
        flat = flags[starts[a]:starts[a + 1]].reshape(-1, Z)
        b = np.zeros((len(flat), Z + 2), dtype=np.int8)
        b[:, 1:-1] = flat
        d = np.diff(b, axis=1)
        r, z0 = np.nonzero(d == 1)
        _, z1 = np.nonzero(d == -1)
        bases.append(rows)
        counts.append(np.bincount(r, minlength=len(flat)))
        z0s.append(z0)
        z1s.append(z1)
        rows += len(flat)
    ptr = np.zeros(rows + 1, dtype=np.int64)
    np.cumsum(np.concatenate(counts), out=ptr[1:])
    return (np.array(bases, dtype=np.int64), ptr, np.concatenate(z0s).astype(np.int64),
            np.concatenate(z1s).astype(np.int64))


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
    """The :func:`nbt_envs.model.geometry.first_contact_reading` codes of one template's cells as
    local class ids 0..F-1 (uint8; cells never touched count as class 0). Where a template
    has more than :data:`MAX_READINGS` classes, the position bins are left out (the
    normal bins alone)."""
    codes = np.ascontiguousarray(codes, dtype=np.int64)
    ids = np.empty(len(codes), dtype=np.uint8)
    if code_ranks(codes, MAX_READINGS, ids) > MAX_READINGS:
        codes = np.where(codes >= 0, strip_position(codes), codes)
        code_ranks(codes, MAX_READINGS, ids)
    return ids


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
