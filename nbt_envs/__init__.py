"""nbt-envs: MuJoCo benchmark environments for Next Best Touch.

Four folders, and only readings cross between the simulator and the agent's model:

- :mod:`nbt_envs.world`: what the world is, which both sides read: the MJCF scenes, the
  hand's surfaces and geometry, a touch as data (:class:`TouchAction`).
- :mod:`nbt_envs.sim`: the simulator: the hand driven along a touch as a guarded move in
  MuJoCo, and its readings (:class:`Toucher`, :class:`TouchReading`).
- :mod:`nbt_envs.model`: the agent's own model, built from the same MJCF: geometry,
  sensor model, tables, candidates, the histogram filter, the information gains. It never
  imports the simulator, the envs or Gymnasium.
- :mod:`nbt_envs.envs`: where the two meet: the Gymnasium envs (registered on import:
  ``gym.make("nbt_envs/DoorHandle-v0")``), the task registry, the dm_env suite, the
  wrappers and the metrics.

The flat layout's module paths (``nbt_envs.geometry``, ...) still import, with a
:class:`DeprecationWarning` (:mod:`nbt_envs._moved`).
"""

import importlib

from nbt_envs import _gym_fixes, _moved
from nbt_envs.envs import SHIPPED

_gym_fixes.apply()                      # Gymnasium's checker after a refused first reset
_moved.install("nbt_envs")              # the flat layout's module paths keep importing

for _name in SHIPPED:                   # registers them, in the benchmark's order
    importlib.import_module(f"nbt_envs.envs.{_name}")

from nbt_envs.envs.door_handle import DoorHandleEnv  # noqa: E402
from nbt_envs.envs.mug_cup import MugCupEnv  # noqa: E402
from nbt_envs.envs.mug_cup_yaw import MugCupYawEnv  # noqa: E402
from nbt_envs.envs.screwdriver import RADIUS_RANGE, ScrewdriverEnv  # noqa: E402
from nbt_envs.envs.task import TaskSpec, env_ids  # noqa: E402
from nbt_envs.sim.touch import TouchConfig, Toucher, TouchReading, execute_touch  # noqa: E402
from nbt_envs.world.actions import TouchAction  # noqa: E402
from nbt_envs.world.hand import SURFACES  # noqa: E402
from nbt_envs.world.scenes import SCENES, Scene, build_model, load_model  # noqa: E402
from nbt_envs.world.sensors import SensorNoise  # noqa: E402

__version__ = "0.1.0"

ENV_IDS: tuple[str, ...] = env_ids()
"""The ids of the shipped tasks (``nbt_envs.envs.task.env_ids()`` also lists tasks registered
later)."""

__all__ = [
    "ENV_IDS",
    "RADIUS_RANGE",
    "SCENES",
    "SURFACES",
    "DoorHandleEnv",
    "MugCupEnv",
    "MugCupYawEnv",
    "Scene",
    "ScrewdriverEnv",
    "SensorNoise",
    "TaskSpec",
    "TouchAction",
    "TouchConfig",
    "TouchReading",
    "Toucher",
    "build_model",
    "execute_touch",
    "load_model",
]
