"""The three touch tasks as Gymnasium environments (registered on ``import nbt_envs``)."""

from nbt_envs.envs.base import TouchEnv
from nbt_envs.envs.door_handle import DoorHandleEnv
from nbt_envs.envs.mug_cup import MugCupEnv
from nbt_envs.envs.screwdriver import ScrewdriverEnv

ENV_IDS = ("nbt_envs/DoorHandle-v0", "nbt_envs/Screwdriver-v0", "nbt_envs/MugCup-v0")

__all__ = ["ENV_IDS", "DoorHandleEnv", "MugCupEnv", "ScrewdriverEnv", "TouchEnv"]
