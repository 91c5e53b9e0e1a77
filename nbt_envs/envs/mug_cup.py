"""nbt_envs/MugCup-v0: localize a vessel and tell a mug (handle out of view) from a cup."""

from __future__ import annotations

import numpy as np

from nbt_envs.envs import task
from nbt_envs.envs.base import TouchEnv
from nbt_envs.world.actions import level_roll, poke

HALF_WIDTH = (0.03, 0.03, 0.03)


def paper_actions(origin, half):
    """Fig. 10: touch near the handle; touch the side; touch the top. The horizontal
    touches are made 70 mm above the table, high enough that the hand clears the table
    for every hypothesis of the default prior (z within 30 mm), so all three start clear."""
    o = np.asarray(origin)
    return [
        poke("handle", "tips", o + [0.0, 0.071, 0.07], [0, -1, 0], half,
             roll=level_roll("tips", [0, -1, 0])),
        poke("side", "tips", o + [-0.04, 0.0, 0.07], [1, 0, 0], half,
             roll=level_roll("tips", [1, 0, 0])),
        poke("top", "tips", o + [0.038, 0.0, 0.095], [0, 0, -1], half, roll=np.pi / 2),
    ]


class MugCupEnv(TouchEnv):
    """Localize a vessel on a table and tell whether it is a mug or a cup.

    ## Description
    The mug and the cup have identical bodies (80 mm diameter, 95 mm tall); the mug
    has a handle on the side facing away from the camera, out of view (paper
    Section IV-B, thesis 4.18). The hidden state is the offset (x, y, z) of the
    vessel and table and the class M in {mug, cup}.

    ## Action Space
    ``Discrete(K)``, as in ``DoorHandle-v0``. ``action_set="paper"``: 0 touches
    near the handle, 1 the side, 2 the top (rim).

    ## Observation Space
    As in ``DoorHandle-v0``.

    ## Rewards
    As ``DoorHandle-v0``, of the joint belief bel(x, M) (entropy reduction by default).

    ## Starting State
    Offset uniform over +/-30 mm per axis (2.5 mm grid), P(mug) = P(cup) = 0.5;
    ``options["prior"]`` as in ``DoorHandle-v0`` (``model_probabilities``: 2 numbers,
    mug then cup); ``true_state``: ``{"position": (3,), "model": "mug" or "cup"}``.

    ## Episode End
    Terminated when sqrt(trace(cov)) < ``threshold`` and the class probability
    reaches ``model_threshold``; truncated after ``max_touches``.

    ## Arguments
    As ``DoorHandle-v0`` (``diffusion`` defaults to 0: touches move the vessel by less
    than 0.05 mm). ``estimate["model"]`` is the more likely class.

    ## Version History
    * v0: initial version.
    """

    spec_task = task.register(task.TaskSpec(
        name="mug_cup", env_id="MugCup-v0", scenes=(("mug", None), ("cup", None)),
        labels=("mug", "cup"), half_width=HALF_WIDTH, table=True, approach=None,
        paper_actions=paper_actions, benchmark=True,
        probes=((0, 0, -1), (1, 0, 0), (-1, 0, 0), (0, -1, 0), (0, 1, 0)),
        train_steps=100_000, train_steps_longer=(("dqn", 200_000),),
        top=(0.038, 0.0, 0.095), top_roll=np.pi / 2, exact_reading="whole",
        entry_point="nbt_envs.envs.mug_cup:MugCupEnv"))
