"""Path pruning (paper Section III-C): a candidate whose path meets something it does not
aim at, for too much of the belief, is masked.

The paper prunes the candidate touches "in which the hand collides with other objects".
Here a template's path, from its start to its end of travel, *meets something else* for a
hypothesis when the belief's geometry has the hand's first contact there on a part the
template does not aim at: the table for a poke of the object, or another part of the
object (the door's slab for a poke of the handle, the mug's handle for a poke of its
wall). Which part a template aims at is read from its name: a generated poke is named
after the face it aims at (``poke_<face>_...``, :func:`nbt_envs.model.candidates.generated`),
the face after its primitive, and a primitive's *part* is its name up to the first
underscore (``handle_lever`` and ``handle_rose`` are the handle, ``wall_03`` the mug's
wall, ``table_top`` the table). A template whose name names no primitive (pinches,
cages, the paper's and the tasks' extra actions) aims at the whole object, so only the
table counts against it.

Per template and model the flag is one boolean per cell of its extended table, beside the
first-contact travel (:class:`~nbt_envs.model.tables.Tables`): the cell's first contact with
the aimed parts alone comes later than its first contact with everything (whole travel
quanta; a start in contact is the start mask's, not this one's). Re-aiming shifts it as
it shifts the travel, and the belief mass on it is summed by the start mask's own kernel
(:func:`nbt_envs.model._kernels.shifted_run_sums`). Computed once per configuration and process,
on first use, from the belief's own geometry (the same primitives as the tables).

Off by default: at the start mask's share (1%) it would leave almost nothing to touch
at the prior (a broad prior puts some of its mass where any low poke meets the table and
any poke of the handle meets the door); see ``docs/environments.md`` for what it masks.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import mujoco
import numpy as np

from nbt_envs._checks import check_number
from nbt_envs.model._kernels import shifted_run_sums
from nbt_envs.model.geometry import first_contact_travel
from nbt_envs.model.primitives import Primitive
from nbt_envs.model.sensing import quantize_travel
from nbt_envs.model.tables import Tables, extended_axes, grid_points, precompute_threads, z_runs_of
from nbt_envs.world.actions import TouchAction
from nbt_envs.world.hand import HandModel

ROUNDING = 1e-12
"""The masses are compared with this allowance for their rounding (a prefix sum over z:
about nz * eps), so that ``share`` 1 masks nothing."""
TABLE_PART = "table"
"""The part name of the table the object rests on (its primitive is ``table_top``)."""


def part_of(name: str) -> str:
    """The part a primitive belongs to: its name up to the first underscore."""
    return name.split("_", 1)[0]


def aimed_parts(action: TouchAction, prims: list[Primitive]) -> frozenset[str] | None:
    """The parts ``action`` aims at: the part of the primitive its name names (a generated
    poke, ``poke_<primitive><face>...``, the longest primitive name that fits), or None
    for the whole object (no primitive named)."""
    if action.kind != "poke" or not action.name.startswith("poke_"):
        return None
    rest = action.name[len("poke_"):]
    best = ""
    for p in prims:
        n = p.name
        if rest.startswith(n) and (len(rest) == len(n) or rest[len(n)] in "+-_") \
                and len(n) > len(best):
            best = n
    return frozenset([part_of(best)]) if best else None


def aimed_primitives(action: TouchAction, prims: list[Primitive]) -> list[Primitive]:
    """The primitives of one model that ``action`` aims at (:func:`aimed_parts`; the whole
    object is every primitive but the table's). May be empty (a model without the part:
    the cup has no handle)."""
    parts = aimed_parts(action, prims)
    if parts is None:
        return [p for p in prims if part_of(p.name) != TABLE_PART
                and p.kind != mujoco.mjtGeom.mjGEOM_PLANE]
    return [p for p in prims if part_of(p.name) in parts]


def off_target(tables: Tables, a: int, hand: HandModel) -> np.ndarray:
    """Bool, template ``a``'s slice of :attr:`Tables.travel` (models x its extended grid):
    where its first contact is on a part it does not aim at (see the module docstring)."""
    cand = tables.candidates[a]
    points = grid_points(extended_axes(tables.axes, tables.extent[a]))
    travel = tables.travel[tables.starts[a]:tables.starts[a + 1]].reshape(len(tables.prims), -1)
    out = np.zeros(travel.shape, dtype=bool)
    for m, prims in enumerate(tables.prims):
        aimed = aimed_primitives(cand, prims)
        if len(aimed) == len(prims):
            continue                            # nothing else to meet
        if aimed:
            u = quantize_travel(first_contact_travel(aimed, hand, cand, points), cand.T)
        else:
            u = np.full(len(points), np.iinfo(np.int16).max, dtype=np.int16)
        out[m] = (travel[m] > 0) & (u > travel[m])
    return out.ravel()


class PathFlags:
    """The off-target flags of one configuration's tables (:func:`off_target` of every
    template, computed at construction) and the belief mass on them. ``hand``: the belief's
    hand (default :meth:`~nbt_envs.world.hand.HandModel.shipped`)."""

    def __init__(self, tables: Tables, hand: HandModel | None = None):
        if not isinstance(tables, Tables):
            raise ValueError(f"tables must be a Tables, got {type(tables).__name__}")
        self.tables = tables
        hand = hand if hand is not None else HandModel.shipped()
        K = len(tables.candidates)
        with ThreadPoolExecutor(max_workers=precompute_threads()) as pool:
            flags = list(pool.map(lambda a: off_target(tables, a, hand), range(K)))
        # Kept as runs along z only (the flags are a byte a cell: 59 MB on the screwdriver).
        self.runs = z_runs_of(np.concatenate(flags), tables.dims, tables.starts)

    def mass(self, probs: np.ndarray, offsets: np.ndarray) -> np.ndarray:
        """(K,): the mass of ``probs`` (models, nx, ny, nz) whose path meets something
        else, the templates read from ``offsets`` (extent - shift: the inference model's
        :attr:`~nbt_envs.model.inference.InferenceModel.offsets`)."""
        out = np.empty(len(self.tables.candidates))
        shifted_run_sums(np.ascontiguousarray(probs), self.tables.dims,
                         np.ascontiguousarray(offsets, dtype=np.int64), *self.runs, out)
        return out

    def clear(self, probs: np.ndarray, offsets: np.ndarray, share: float) -> np.ndarray:
        """Bool (K,): the candidates whose :meth:`mass` is at most ``share`` of the belief
        (within :data:`ROUNDING`)."""
        share = check_number("share", share, 0.0, 1.0)
        return self.mass(probs, offsets) <= share + ROUNDING


_FLAGS: dict = {}


def path_flags(tables: Tables) -> PathFlags:
    """The :class:`PathFlags` of ``tables`` (the belief's shipped hand), computed once per
    configuration in the process."""
    got = _FLAGS.get(id(tables))
    if got is None or got.tables is not tables:
        got = _FLAGS[id(tables)] = PathFlags(tables)
    return got
