"""nbt_envs/MugCupYaw-v0: tell a mug from a cup when the mug's handle may point anywhere."""

from __future__ import annotations

import math

import numpy as np

from nbt_envs.envs import task
from nbt_envs.envs.base import TouchEnv
from nbt_envs.envs.mug_cup import paper_actions
from nbt_envs.world.actions import level_roll, poke
from nbt_envs.world.scenes import SceneParameter, register_scene_parameter

YAW_BINS = 12
"""Bins of the handle's yaw over 360 degrees (30 degrees each)."""
YAWS = tuple(2 * math.pi * k / YAW_BINS for k in range(YAW_BINS))
"""The yaw (rad, about +z from +y, the handle's direction in ``mug.xml``) of each bin's
centre."""
HALF_WIDTH = (0.015, 0.015, 0.015)
"""The position prior (m per axis): the vessel's body is seen, its handle is not."""
HANDLE_GEOMS = ("handle_upper", "handle_lower", "handle_grip")
RING = 24
"""Horizontal pokes around the vessel, 15 degrees apart, at the handle's mid-height: the
fingertips (24 mm across) meet the grip (66 mm from the axis) within about 15 degrees of
the poke's direction, so wherever the handle is, one or two of them touch it."""
RING_RADIUS = 0.055
"""The ring pokes aim here (m from the axis), between the body (40 mm) and the grip
(61-71 mm): their sweep covers both."""
RING_HEIGHT = 0.05
"""Height (m above the table) of the ring pokes: between the handle's arms (25, 75 mm)."""


def set_yaw(spec, yaw: float) -> None:
    """Edit ``mug.xml``'s spec to turn the handle by ``yaw`` (rad) about the vessel's axis
    (the body's z axis through its origin)."""
    c, s = math.cos(yaw), math.sin(yaw)
    for name in HANDLE_GEOMS:
        g = spec.geom(name)
        f = np.array(g.fromto, dtype=float)
        for i in (0, 3):
            x, y = f[i], f[i + 1]
            f[i], f[i + 1] = c * x - s * y, s * x + c * y
        g.fromto = f


register_scene_parameter("mug", SceneParameter("yaw", (0.0, 2 * math.pi), 0.0, set_yaw))


def ring_actions(origin, half):
    """:data:`RING` tip pokes toward the vessel's axis from every side, palm level."""
    o = np.asarray(origin, dtype=float)
    out = []
    for k in range(RING):
        a = 2 * math.pi * k / RING
        u = np.array([-math.sin(a), math.cos(a), 0.0])      # yaw a: the handle's direction
        d = -u
        out.append(poke(f"ring_{round(math.degrees(a)):03d}", "tips",
                        o + RING_RADIUS * u + [0.0, 0.0, RING_HEIGHT], d, half,
                        roll=level_roll("tips", d)))
    return out


def _accepts() -> tuple:
    # A mug's yaw is right within one bin (circularly); the cup is only the cup.
    rows = [tuple(sorted({(k - 1) % YAW_BINS, k, (k + 1) % YAW_BINS}))
            for k in range(YAW_BINS)]
    return (*rows, (YAW_BINS,))


class MugCupYawEnv(TouchEnv):
    """Tell a mug from a cup, and find the mug's handle, at any yaw.

    ## Description
    The vessels of ``MugCup-v0`` (80 mm diameter, 95 mm tall); the mug's handle points
    at an unknown yaw, one of :data:`YAW_BINS` bins over 360 degrees (the cup is
    symmetric). The hidden state is the offset (x, y, z) of the vessel and table, and the
    model: the mug at yaw bin k (``mug_yaw030`` ...) or the cup. The papers fix the
    handle's direction; a mug on a table shows it at any angle, and finding it is the
    problem the thesis's Fig. 4.17 points to.

    ## Action Space
    ``Discrete(K)``, as in ``DoorHandle-v0``: the candidates generated from the vessel's
    faces, plus a ring of :data:`RING` horizontal fingertip pokes toward the axis from
    every side at the handle's mid-height (``ring_000`` ... ``ring_345``: the degrees of
    the side they come from), all re-aimed at the belief after every touch and started
    clear of every model (every yaw of the handle). ``action_set="paper"``: the paper's
    three actions of ``MugCup-v0``, made for the handle at yaw 0.

    ## Observation Space
    As in ``DoorHandle-v0``.

    ## Rewards
    As ``DoorHandle-v0``, of the joint belief bel(x, model).

    ## Starting State
    Offset uniform over +/-15 mm per axis (2.5 mm grid), P(mug) = P(cup) = 0.5 with the
    mug's yaw uniform over the bins; ``options["prior"]`` as in ``DoorHandle-v0``
    (``model_probabilities``: 13 numbers, the mug's bins then the cup); ``true_state``:
    ``{"position": (3,), "model": index or label}``.

    ## Episode End
    Terminated when sqrt(trace(cov)) < ``threshold`` and the reported model is right with
    probability ``model_threshold``: the cup, or the mug with its yaw within one bin of
    the reported one (the mass of that bin and its two neighbours); truncated after
    ``max_touches``. Success (``nbt_envs.envs.metrics``) needs the class right and, for the
    mug, the yaw within one bin (``info["model_correct"]``).

    ## Arguments
    As ``DoorHandle-v0`` (``diffusion`` defaults to 0). ``estimate["model"]`` is the model
    whose bins (it and its neighbours) hold the most mass.

    ## Version History
    * v0: initial version.
    """

    spec_task = task.register(task.TaskSpec(
        name="mug_cup_yaw", env_id="MugCupYaw-v0",
        scenes=(*(("mug", y) for y in YAWS), ("cup", None)),
        labels=(*(f"mug_yaw{round(math.degrees(y)):03d}" for y in YAWS), "cup"),
        half_width=HALF_WIDTH, table=True, approach=None, paper_actions=paper_actions,
        generator_model=YAW_BINS, clearance_model=0, reference_model=YAW_BINS,
        benchmark=True,
        probes=((0, 0, -1), (1, 0, 0), (-1, 0, 0), (0, -1, 0), (0, 1, 0)),
        train_steps=100_000,
        top=(0.038, 0.0, 0.095), top_roll=np.pi / 2,
        model_prior=(*(0.5 / YAW_BINS for _ in YAWS), 0.5), accepts=_accepts(),
        extra_actions=ring_actions, clear_of_all_models=True,
        entry_point="nbt_envs.envs.mug_cup_yaw:MugCupYawEnv"))
