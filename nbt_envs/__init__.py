"""nbt-envs: MuJoCo benchmark environments for Next Best Touch.

Modules: :mod:`~nbt_envs.scenes` (build the MJCF scenes), :mod:`~nbt_envs.hand`
(the hand's surfaces and sensors), :mod:`~nbt_envs.touch` (touching actions as
guarded moves), :mod:`~nbt_envs.sensing` (measurement and noise models),
:mod:`~nbt_envs.geometry` (the belief's own object model), :mod:`~nbt_envs.belief`
(histogram filter), :mod:`~nbt_envs.actions` (candidates), :mod:`~nbt_envs.envs`
(the Gymnasium tasks, registered here: ``gym.make("nbt_envs/DoorHandle-v0")``).
"""

from gymnasium.envs.registration import register, registry

from nbt_envs.envs import ENV_IDS, DoorHandleEnv, MugCupEnv, ScrewdriverEnv
from nbt_envs.hand import SURFACES
from nbt_envs.scenes import RADIUS_RANGE, SCENES, Scene, build_model, load_model
from nbt_envs.sensing import SensorNoise
from nbt_envs.touch import TouchAction, TouchConfig, Toucher, TouchReading, execute_touch

__version__ = "0.1.0"

for _id, _entry in zip(ENV_IDS, ("nbt_envs.envs:DoorHandleEnv", "nbt_envs.envs:ScrewdriverEnv",
                                 "nbt_envs.envs:MugCupEnv"), strict=True):
    if _id not in registry:
        register(id=_id, entry_point=_entry)

__all__ = [
    "ENV_IDS",
    "RADIUS_RANGE",
    "SCENES",
    "SURFACES",
    "DoorHandleEnv",
    "MugCupEnv",
    "Scene",
    "ScrewdriverEnv",
    "SensorNoise",
    "TouchAction",
    "TouchConfig",
    "TouchReading",
    "Toucher",
    "build_model",
    "execute_touch",
    "load_model",
]
