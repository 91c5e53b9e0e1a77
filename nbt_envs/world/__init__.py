"""The world's description, which both sides read: the MJCF scenes
(:mod:`~nbt_envs.world.scenes`), the hand's surfaces and geometry as its MJCF gives them
(:mod:`~nbt_envs.world.hand`), and a touch as data (:mod:`~nbt_envs.world.actions`).
Nothing here steps a simulation or holds a belief; it imports nothing else of the package.
"""
