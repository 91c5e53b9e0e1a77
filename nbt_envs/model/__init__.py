"""The agent's own model of a task, built from the same MJCF (compiled, never simulated):
the object's geometry and the first contacts it predicts (:mod:`~nbt_envs.model.geometry`),
the sensor model (:mod:`~nbt_envs.model.sensing`), the tables of first contacts and their
cache (:mod:`~nbt_envs.model.tables`, :mod:`~nbt_envs.model.precompute`), the candidates
(:mod:`~nbt_envs.model.candidates`), the histogram filter
(:mod:`~nbt_envs.model.belief`, :mod:`~nbt_envs.model.inference`), the information gains
(:mod:`~nbt_envs.model.information`, :mod:`~nbt_envs.model.sampled`), path pruning
(:mod:`~nbt_envs.model.paths`) and the priors (:mod:`~nbt_envs.model.priors`).

It imports :mod:`nbt_envs.world` and nothing of the simulator, the envs or Gymnasium
(``tests/test_architecture.py``).
"""
