"""nbt_envs/Screwdriver-v0: localize a screwdriver and estimate its handle radius."""

from __future__ import annotations

import numpy as np

from nbt_envs.envs import task
from nbt_envs.envs.base import TouchEnv
from nbt_envs.world.actions import cage, pinch, poke
from nbt_envs.world.scenes import SceneParameter, register_scene_parameter

HALF_WIDTH = (0.03, 0.03, 0.03)
RADIUS_RANGE: tuple[float, float] = (0.008, 0.020)
"""Allowed handle radius (m), inclusive: the task's prior range."""
NOMINAL_RADIUS = 0.014
"""Handle radius (m) of ``screwdriver.xml`` as written."""
RADII = tuple(round(0.008 + 0.001 * i, 3) for i in range(13))
"""The radius bins (m) of the belief: 8..20 mm in 1 mm steps."""
TABLE = 0.75
"""Height (m) of the table top at the nominal pose."""
DIFFUSION = (0.00001, 0.00015, 0.00001)
"""Eq. 1's default per-touch displacement (m, per axis): the RMS displacement per touch
under random and NBT touches (``nbt-bench diagnose motion``: it rolls sideways, along y)."""
CAGE_CLEARANCE = 0.04
"""The paper's cage starts this far (m) above the top of the prior's table range."""


def set_radius(spec, radius: float) -> None:
    """Edit ``screwdriver.xml``'s spec to handle ``radius`` (m): the handle's size, and the
    body lifted so that the handle rests on the table (its axis at height ``radius``)."""
    spec.geom("handle").size[0] = radius
    body = spec.body("object")
    body.pos[2] = body.pos[2] - NOMINAL_RADIUS + radius


register_scene_parameter("screwdriver", SceneParameter("radius", RADIUS_RANGE, NOMINAL_RADIUS,
                                                       set_radius))


def paper_actions(origin, half):
    """Fig. 8: touch the handle from above; pinch the handle; cage and touch the table."""
    o = np.asarray(origin)
    table = np.array([o[0], o[1], TABLE])
    return [
        poke("top", "tips", o + [0.0, 0.0, NOMINAL_RADIUS], [0, 0, -1], half, roll=np.pi / 2),
        pinch("pinch", table + [0.0, 0.0, 0.010], [0, 1, 0]),
        cage("cage", table, [0, 1, 0], half, CAGE_CLEARANCE + half[2]),
    ]


class ScrewdriverEnv(TouchEnv):
    """Localize a screwdriver lying on a table and estimate its handle radius.

    ## Description
    A screwdriver (handle, shaft, blade) lies along x on a table whose height is
    uncertain too. The hidden state is the offset (x, y, z) of the screwdriver and
    table from their nominal pose and the handle radius r, one of 13 bins of
    8..20 mm (paper Section IV-A). The simulated scene is built per episode with the
    true radius. Touching the table tells z, the handle's top z + 2r, a pinch y and 2r.

    ## Action Space
    ``Discrete(K)``, as in ``DoorHandle-v0``. ``action_set="paper"``: 0 touches the
    handle from above, 1 pinches it (fingers closing along y), 2 cages it and
    touches the table.

    ## Observation Space
    As in ``DoorHandle-v0`` (contact, force, tactile, taxels, travel, hand_pose).

    ## Rewards
    As ``DoorHandle-v0``, of the joint belief bel(x, r) (entropy reduction by default).

    ## Starting State
    Offset uniform over +/-30 mm per axis (2.5 mm grid, 25^3 cells) and r uniform
    over the bins; ``options["prior"]`` as in ``DoorHandle-v0`` (an ``array`` prior
    has shape (13, 25, 25, 25); uniform and gaussian priors take
    ``model_probabilities``, 13 numbers). ``true_state``: ``{"position": (3,),
    "model": bin index}``.

    ## Episode End
    Terminated when sqrt(trace(cov)) < ``threshold`` and the radius bins within 1 mm of
    the posterior mean radius (the estimate ``info`` reports) hold at least
    ``model_threshold``; truncated after ``max_touches``.

    ## Arguments
    As ``DoorHandle-v0``: ``alpha``, ``beta``, ``sigma_p``, ``sigma_n``, ``grid_spacing``,
    ``max_touches``, ``gamma``, ``action_set``, ``render_mode``, ``threshold``,
    ``model_threshold``, ``max_memory_gb``, ``physics``, ``path_share``, ``diffusion``
    (default :data:`DIFFUSION`, (0.01, 0.15, 0.01) mm
    per touch: the screwdriver rolls when pushed sideways, and this is its measured RMS
    displacement per touch). ``info`` adds ``radius_error_mm`` and
    ``estimate["radius"]``
    (posterior mean radius, m).

    ## Version History
    * v0: initial version.
    """

    spec_task = task.register(task.TaskSpec(
        name="screwdriver", env_id="Screwdriver-v0",
        scenes=tuple(("screwdriver", r) for r in RADII),
        labels=tuple(f"r{round(r * 1000)}mm" for r in RADII), half_width=HALF_WIDTH,
        table=True, approach=None, paper_actions=paper_actions,
        parameter=task.ModelParameter("radius", RADII, tolerance_mm=1.0),
        generator_model=len(RADII) // 2, clearance_model=len(RADII) - 1, benchmark=True,
        probes=((0, 0, -1), (0, 1, 0), (0, -1, 0), (1, 0, -1), (-1, 0, -1)),
        train_steps=50_000, top=(0.0, 0.0, NOMINAL_RADIUS), top_roll=np.pi / 2,
        diffusion=DIFFUSION,
        entry_point="nbt_envs.envs.screwdriver:ScrewdriverEnv"))
