"""nbt_envs/DoorHandle-v0: localize a door handle in (x, y, z) by touch."""

from __future__ import annotations

import numpy as np

from nbt_envs.envs import task
from nbt_envs.envs.base import TouchEnv
from nbt_envs.world.actions import poke

HALF_WIDTH = (0.04, 0.04, 0.04)


def paper_actions(origin, half):
    """Fig. 12: touch the side (front) of the lever, then its top at two places: near the
    neck and at the lever's end, x -0.13 (the one place a top touch senses x along the
    lever). The tops come down 4 mm over the lever's front edge (the tips, 20 mm deep in y,
    centred at y -0.071; the lever's front is at -0.065): further back the palm would
    meet the door for hypotheses at the prior's edge (y within 40 mm), further forward the
    tips pass in front of the lever at the nominal pose (at -0.075 they did, and the
    paper set succeeded in 50% of episodes). All three start clear for the whole prior."""
    o = np.asarray(origin)
    return [
        poke("side", "tips", o + [-0.07, -0.065, 0.0], [0, 1, 0], half),
        poke("top_near", "tips", o + [-0.03, -0.071, 0.01], [0, 0, -1], half),
        poke("top_far", "tips", o + [-0.13, -0.071, 0.01], [0, 0, -1], half),
    ]


class DoorHandleEnv(TouchEnv):
    """Localize a door handle by touch.

    ## Description
    A lever door handle (rose, neck and a 120 mm lever) on a fixed door slab; the
    robot stands at -y. The handle's position (x, y, z) relative to its nominal
    pose is unknown: the hand must find it by touching (paper Sections III, V-B).

    ## Action Space
    ``Discrete(K)``: execute candidate ``k`` of ``env.unwrapped.candidates`` (a
    guarded move that stops at the first detected contact). ``action_set="paper"``
    gives the paper's 3 actions: 0 touches the side (front) of the lever, 1 and 2
    its top near the rose and near its end. ``"generated"`` gives the full set
    (Section III-C). Slot ``k`` is a template re-aimed at the belief after every touch
    (translated by the grid cells nearest the posterior mean's offset across its
    direction; ``env.unwrapped.candidates`` shows the current aim, ``reaim=False`` keeps
    the prior mean's). ``env.unwrapped.action_masks()`` (also ``info["action_mask"]``)
    marks candidates whose start pose would collide for more than 1% of the belief;
    stepping a masked one is a documented no-op (``info["action_valid"]`` False,
    reward 0, the step counts towards ``max_touches``).

    ## Observation Space
    | key | shape | meaning |
    |---|---|---|
    | contact | (5,) int8 | detector flag per surface (palm, finger_left/right, tip_left/right) |
    | force | (5,) float32 | touch sensor reading per surface (N) |
    | tactile | (5, 6) float32 | contact position (m) and normal, hand frame; 0 if no contact |
    | taxels | (3, 16) float32 | 4x4 touch_grid images of the palm and finger pads (row-major) |
    | travel | (1,) float32 | tau in [0, 1] at which the action stopped |
    | hand_pose | (7,) float32 | palm position (m) and quaternion (w, x, y, z) at the stop |

    Readings carry the sensor noise (``alpha``, ``beta``, ``sigma_p``, ``sigma_n``).

    ## Rewards
    The entropy reduction of the env's belief (bits) since the last step minus ``gamma``
    times the hand's path length (m): an episode's return is the information gained less
    the cost, so it cannot be farmed by stretching episodes. ``reward="kl"``: the touch's
    information gain (KL divergence of posterior from prior, bits) instead, the paper's
    Eq. 4 (it does not telescope). ``info["ig_bits"]`` is that KL either way.

    ## Starting State
    The true offset is drawn from the prior (a cell by its mass, uniform within
    the cell); the default prior is uniform over +/-40 mm per axis on a 2.5 mm grid
    (33^3 = 35,937 cells). ``reset(options={"prior": ..., "true_state": ...})``:
    ``prior`` is ``{"kind": "uniform", "half_width": (3,), "centre": (3,)}``,
    ``{"kind": "gaussian", "mean": (3,), "std": (3,)}`` or
    ``{"kind": "array", "probabilities": (1, nx, ny, nz)}``; ``true_state`` is
    ``{"position": (3,)}`` (offset, m). A prior that excludes the true state is an error.

    ## Episode End
    Terminated when the position uncertainty sqrt(trace(cov)) falls below
    ``threshold``; truncated after ``max_touches`` steps.

    ## Arguments
    * ``alpha`` (0.005), ``beta`` (0.02): false-positive / false-negative rate of the
      contact detector per step, in [0, 1).
    * ``sigma_p`` (0.001 m), ``sigma_n`` (0.05): contact position / normal noise, >= 0.
    * ``grid_spacing`` (0.0025 m, in [0.001, 0.02]): belief grid pitch.
    * ``max_touches`` (10, in [1, 1000]); ``gamma`` (0, >= 0): action-cost weight.
    * ``action_set`` ("generated" or "paper"); ``render_mode`` (None or "rgb_array").
    * ``reaim`` (True): re-aim the candidates at the belief after every touch.
    * ``path_share`` (None: off): the paper's path pruning (Section III-C,
      :mod:`nbt_envs.model.paths`): also mask a candidate whose path meets something it does
      not aim at (the table, another part of the object) for more than this share of the
      belief, in [0, 1].
    * ``reward`` ("entropy" or "kl", see Rewards).
    * ``threshold`` (0.003 m, in (0, 0.1]): position uncertainty that ends the episode.
    * ``model_threshold`` (0.95, in (0, 1]): probability the most likely model must
      reach (the door has one model).
    * ``max_memory_gb`` (1.0): a grid whose memory estimate passes this is refused (the
      error gives the estimate).
    * ``diffusion`` (None: the task's default, 0 here: the door does not move): Eq. 1's
      per-touch displacement (m, one number or one per axis, at most half a cell), a small
      diffusion of the belief before each touch after the first; 0 disables it.
    * ``physics`` ("fast" or "dynamic"): how a touch is simulated. "fast" advances the
      hand kinematically while it is provably clear of everything (conservative
      advancement with ``mj_geomDistance``) and simulates the last millimetre and the
      contact; "dynamic" steps MuJoCo all the way, the reference the fast touch is
      tested against (same stop step, contact and object motion).
    * ``continuous`` (False): True makes the action a ``Box(-1, 1, (5,))`` poke relative
      to the belief (approach direction, aim across it over the object and the belief's spread,
      roll; :mod:`nbt_envs.envs._continuous`), its model computed on demand, never
      masked; ``touch_surface`` ("tips" or "palm") the surface it pokes with.
      ``info["action_mask"]`` is then the templates' (for agents that use them as
      proposals).

    ``info["true_state"]`` is the object's actual pose at that moment (a touch may nudge a
    free object); ``error_mm`` and success use it.

    The belief uses the same noise, with alpha and beta at least 1e-3 and sigma_p,
    sigma_n widened by the cell's extent (:class:`nbt_envs.model.sensing.MeasurementModel`); a
    measured normal is scored against the best-aligned normal of the surfaces near the
    contact (faces, the edges between them, a curved side over the cell's extent).

    ## Version History
    * v0: initial version.
    """

    spec_task = task.register(task.TaskSpec(
        name="door_handle", env_id="DoorHandle-v0", scenes=(("door_handle", None),),
        labels=("door_handle",), half_width=HALF_WIDTH, table=False,
        approach=(0.0, -1.0, 0.0), paper_actions=paper_actions, benchmark=True,
        probes=((0, 1, 0), (0, 0, -1), (-1, 0, 0), (1, 0, 0)), train_steps=100_000,
        top=(-0.06, -0.055, 0.01), top_roll=0.0, exact_reading="whole",
        entry_point="nbt_envs.envs.door_handle:DoorHandleEnv"))
