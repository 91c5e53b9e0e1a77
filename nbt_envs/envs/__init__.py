"""The touch tasks as Gymnasium environments: one file per task (its spec, paper actions
and docstring) on a shared base (:mod:`nbt_envs.envs.base`). Importing a task's module
registers it; :mod:`nbt_envs` imports the shipped ones."""

SHIPPED: tuple[str, ...] = ("door_handle", "screwdriver", "mug_cup", "mug_cup_yaw")
"""The shipped tasks' modules, in the benchmark's order (the order they register in)."""
