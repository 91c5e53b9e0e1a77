"""The simulator: the hand driven in MuJoCo along a touch, the guarded move and the
readings it gives (:mod:`~nbt_envs.sim.touch`). Only the env runs it; the agent's model
(:mod:`nbt_envs.model`) never imports it.
"""
