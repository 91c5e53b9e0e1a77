"""The agent registry: every agent of the shared interface, by name.

An agent is ``Agent(env, seed=..., **options)`` with ``act(obs, info) -> int`` and
``reset()``. ``nbt`` (:class:`baselines.agents.nbt.NBTAgent`), ``planner``
(:class:`baselines.agents.planning.PlannerAgent`), ``random`` and ``scripted``
(:mod:`baselines.agents.simple`) need nothing else; the learned comparators
(:data:`baselines.agents.learned.ALGOS`) load a trained model, as do the continuous learners
(:data:`baselines.agents.learned.CONTINUOUS_ALGOS`, on an env made with ``continuous=True``).
"""

from __future__ import annotations

import gymnasium as gym

from baselines.agents.learned import ALGOS, CONTINUOUS_ALGOS
from nbt_envs.envs.metrics import run_episode

SIMPLE: tuple[str, ...] = ("nbt", "planner", "random", "scripted")
"""Agents that need no model."""
LEARNED: tuple[str, ...] = ALGOS
"""The learned comparators (one per Stable-Baselines3 algorithm)."""
CONTINUOUS_LEARNED: tuple[str, ...] = CONTINUOUS_ALGOS
"""The learners of the continuous touches (SAC, TQC, CrossQ): a model zip from
``nbt-bench train`` (shipped for the door and the mug)."""
COMPARED: tuple[str, ...] = (*SIMPLE, *LEARNED)
"""The agents ``nbt-bench compare`` runs on the discrete touches (the shipped ones)."""
CONTINUOUS_SIMPLE: tuple[str, ...] = ("nbt-continuous", "random-continuous")
"""NBT over the continuous touches (:class:`baselines.agents.nbt.ContinuousNBTAgent`) and uniform
pokes (:class:`baselines.agents.simple.ContinuousRandomAgent`)."""
CONTINUOUS: tuple[str, ...] = (*CONTINUOUS_SIMPLE, *CONTINUOUS_LEARNED)
"""The agents of an env made with ``continuous=True`` (``nbt-bench compare --continuous``)."""
AGENTS: tuple[str, ...] = (*COMPARED, *CONTINUOUS)


READINGS = ("task", "contact", "whole", "update")
"""What NBT scores: the task's default (:attr:`nbt_envs.envs.task.TaskSpec.nbt_reading`), the
stop alone, the whole reading (the stop and the tactile reading's class), or what the
update delivers (sampled; :class:`baselines.agents.nbt.NBTAgent`). Continuous NBT scores the
exact ones only (its default: :attr:`nbt_envs.envs.task.TaskSpec.exact_reading`)."""


def make_agent(name: str, env, seed: int | None = None, model: str | None = None,
               trusted: bool = False, reading: str = "task"):
    """The agent ``name`` on ``env`` (a learned one from the model zip ``model``; see
    :class:`baselines.agents.learned.RLAgent` for ``trusted``; ``reading``: what NBT scores, one of
    :data:`READINGS`; the other agents ignore it)."""
    if reading not in READINGS:
        raise ValueError(f"reading must be one of {READINGS}, got {reading!r}")
    if name in LEARNED or name in CONTINUOUS_LEARNED:
        from baselines.agents.learned import RLAgent
        if model is None:
            raise ValueError(f"agent {name!r} needs --model PATH (a zip from nbt-bench train)")
        return RLAgent(env, name, model, seed=seed, trusted=trusted)
    if name in CONTINUOUS_SIMPLE:
        from baselines.agents.nbt import ContinuousNBTAgent
        from baselines.agents.simple import ContinuousRandomAgent
        if model is not None:
            raise ValueError(f"agent {name!r} takes no model, got {model!r}")
        if name == "random-continuous":
            return ContinuousRandomAgent(env, seed)
        if reading == "update":
            raise ValueError("nbt-continuous scores the exact information only: reading "
                             "must be task, contact or whole, got 'update'")
        return ContinuousNBTAgent(env, seed,
                                  tactile=None if reading == "task" else reading == "whole")
    if model is not None:
        raise ValueError(f"agent {name!r} takes no model (only "
                         f"{', '.join((*LEARNED, *CONTINUOUS_LEARNED))} do), "
                         f"got {model!r}")
    if name == "nbt":
        from baselines.agents.nbt import NBTAgent
        return NBTAgent(env, seed=seed, reading=None if reading == "task" else reading)
    if name == "planner":
        from baselines.agents.planning import PlannerAgent
        return PlannerAgent(env, seed=seed)
    if name == "random":
        from baselines.agents.simple import RandomAgent
        return RandomAgent(env, seed=seed)
    if name == "scripted":
        from baselines.agents.simple import ScriptedAgent
        return ScriptedAgent(env, seed=seed)
    raise ValueError(f"unknown agent {name!r}: choose from {', '.join(AGENTS)}")


def run_job(env_id: str, name: str, model, episodes: int, seed: int, max_touches,
            env_kwargs: dict | None = None, reading: str = "task", tick=None) -> list:
    """One agent on one task for ``episodes`` seeds, in a fresh env (``env_kwargs``, and
    ``max_touches`` when not None): the same episodes whichever process runs it (every
    episode is reset with its own seed). ``reading``: what NBT scores
    (:data:`READINGS`); ``tick(1)`` after each episode, if given."""
    kwargs = dict(env_kwargs or {})
    if max_touches is not None:
        kwargs["max_touches"] = max_touches
    env = gym.make(env_id, **kwargs)
    agent = make_agent(name, env, seed, model, reading=reading)
    eps = []
    for i in range(episodes):
        eps.append(run_episode(env, agent, seed + i, env_id, name))
        if tick is not None:
            tick(1)
    env.close()
    return eps
