"""nbt-envs: MuJoCo benchmark environments for Next Best Touch.

Modules: :mod:`~nbt_envs.scenes` (build the MJCF scenes), :mod:`~nbt_envs.hand`
(the hand's surfaces and sensors), :mod:`~nbt_envs.touch` (touching actions as
guarded moves), :mod:`~nbt_envs.sensing` (measurement and noise models).
"""

from nbt_envs.hand import SURFACES
from nbt_envs.scenes import RADIUS_RANGE, SCENES, Scene, build_model, load_model
from nbt_envs.sensing import SensorNoise
from nbt_envs.touch import TouchAction, TouchConfig, Toucher, TouchReading, execute_touch

__version__ = "0.1.0"

__all__ = [
    "RADIUS_RANGE", "SCENES", "SURFACES", "Scene", "SensorNoise", "TouchAction", "TouchConfig",
    "TouchReading", "Toucher", "build_model", "execute_touch", "load_model",
]
