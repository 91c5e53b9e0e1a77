"""Agents and the nbt-bench command line."""

from nbt_envs import _moved

_moved.install("baselines")  # the flat layout's module paths keep importing
