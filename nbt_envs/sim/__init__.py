"""The simulator: the hand driven in MuJoCo along a touch (:mod:`~nbt_envs.sim.drive`),
the guarded move (:mod:`~nbt_envs.sim.touch`), the free space it glides through
(:mod:`~nbt_envs.sim.free_space`) and the readings it gives
(:mod:`~nbt_envs.sim.readings`). Only the env runs it; the agent's model
(:mod:`nbt_envs.model`) never imports it.
"""
