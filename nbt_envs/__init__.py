"""nbt-envs: MuJoCo benchmark environments for Next Best Touch.

The physics: :mod:`~nbt_envs.scenes` (build the MJCF scenes), :mod:`~nbt_envs.hand`
(the hand's surfaces, geometry and drive), :mod:`~nbt_envs.touch` (touching actions
executed as guarded moves). The inference: :mod:`~nbt_envs.actions` (touching actions
as data), :mod:`~nbt_envs.candidates` (the generated set), :mod:`~nbt_envs.geometry`
(the belief's own object model), :mod:`~nbt_envs.sensing` (measurement and noise
models), :mod:`~nbt_envs.belief` (histogram filter), :mod:`~nbt_envs.inference` (the
belief's model of a task: grid, tables, masks, update), :mod:`~nbt_envs.information`
(expected information gain). The tasks: :mod:`~nbt_envs.task` (the registry),
:mod:`~nbt_envs.envs` (the Gymnasium envs, registered on import:
``gym.make("nbt_envs/DoorHandle-v0")``), :mod:`~nbt_envs.wrappers`, :mod:`~nbt_envs.metrics`.
"""

import importlib

from nbt_envs import _gym_fixes
from nbt_envs.envs import SHIPPED

_gym_fixes.apply()                      # Gymnasium's checker after a refused first reset

for _name in SHIPPED:                   # registers them, in the benchmark's order
    importlib.import_module(f"nbt_envs.envs.{_name}")

from nbt_envs.actions import TouchAction  # noqa: E402
from nbt_envs.envs.door_handle import DoorHandleEnv  # noqa: E402
from nbt_envs.envs.mug_cup import MugCupEnv  # noqa: E402
from nbt_envs.envs.mug_cup_yaw import MugCupYawEnv  # noqa: E402
from nbt_envs.envs.screwdriver import RADIUS_RANGE, ScrewdriverEnv  # noqa: E402
from nbt_envs.hand import SURFACES  # noqa: E402
from nbt_envs.scenes import SCENES, Scene, build_model, load_model  # noqa: E402
from nbt_envs.sensing import SensorNoise  # noqa: E402
from nbt_envs.task import TaskSpec, env_ids  # noqa: E402
from nbt_envs.touch import TouchConfig, Toucher, TouchReading, execute_touch  # noqa: E402

__version__ = "0.1.0"

ENV_IDS: tuple[str, ...] = env_ids()
"""The ids of the shipped tasks (``nbt_envs.task.env_ids()`` also lists tasks registered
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
