"""The learned comparators' hyperparameters, in RL Zoo's format: one YAML file per
algorithm (``ppo.yml``, ``dqn.yml``, ``ppo_lstm.yml``, ``ppo_mask.yml``, ``qrdqn.yml``, and
for the continuous touches ``sac.yml``, ``tqc.yml``, ``crossq.yml``; RL Zoo's names),
one entry per task, read by :func:`baselines.jobs.train.train` and by RL Zoo itself
(``python -m rl_zoo3.train -conf baselines/zoo/ppo.yml ...``; MaskablePPO, which rl_zoo3
does not list, through ``python -m baselines.zoo``, which registers it first).
"""

from __future__ import annotations

import importlib
from pathlib import Path

FOLDER = Path(__file__).resolve().parent
ZOO_NAMES: dict[str, str] = {"ppo": "ppo", "dqn": "dqn", "maskable_ppo": "ppo_mask",
                             "recurrent_ppo": "ppo_lstm", "qrdqn": "qrdqn", "sac": "sac",
                             "tqc": "tqc", "crossq": "crossq"}
"""RL Zoo's name of each comparator (``--algo`` of ``rl_zoo3.train``)."""
TRAINER_KEYS = ("n_timesteps", "policy", "env_wrapper")
"""The entries that configure the run rather than the algorithm's constructor."""


def config_path(algo: str) -> Path:
    """The hyperparameter file of ``algo`` (one of :data:`ZOO_NAMES`)."""
    if algo not in ZOO_NAMES:
        raise ValueError(f"unknown algo {algo!r}: choose from {', '.join(ZOO_NAMES)}")
    return FOLDER / f"{ZOO_NAMES[algo]}.yml"


def hyperparameters(algo: str, env_id: str) -> dict:
    """The entry of ``env_id`` in ``algo``'s file: ``n_timesteps``, ``policy``,
    ``env_wrapper`` and the algorithm's keywords, as RL Zoo reads them."""
    try:
        import yaml
    except ImportError:
        raise ValueError('the hyperparameter files need PyYAML: pip install ".[rl]"') from None
    with open(config_path(algo)) as f:
        table = yaml.safe_load(f)
    if env_id not in table:
        raise ValueError(f"no {algo} hyperparameters for {env_id!r} in "
                         f"{config_path(algo).name}: it has {', '.join(table)}")
    return dict(table[env_id])


def _import(name: str):
    module, _, attr = name.rpartition(".")
    return getattr(importlib.import_module(module), attr)


def wrap(env, env_wrapper) -> object:
    """Apply an ``env_wrapper`` entry (RL Zoo's form: a name ``"module.Class"`` or a
    one-key mapping ``{name: keywords}``, or a list of them, innermost first)."""
    if env_wrapper is None:
        return env
    for item in env_wrapper if isinstance(env_wrapper, list) else [env_wrapper]:
        if isinstance(item, str):
            env = _import(item)(env)
        elif isinstance(item, dict) and len(item) == 1:
            (name, kwargs), = item.items()
            env = _import(name)(env, **(kwargs or {}))
        else:
            raise ValueError(f"env_wrapper entries are 'module.Class' or "
                             f"{{'module.Class': {{keywords}}}}, got {item!r}")
    return env
