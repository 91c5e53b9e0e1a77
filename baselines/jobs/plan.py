"""Around ``nbt-bench compare`` (:mod:`baselines.jobs.compare`): the plan it states before
it starts (:func:`plan`: the episodes, the processes, the tasks whose precompute comes
first, how long the compare record's run took) and, with ``--reference``, the protocol's
reference it writes after (:func:`write_reference`: every episode and the protocol's
fields, which ``nbt-bench evaluate`` puts beside a user's agent,
:mod:`baselines.jobs.evaluate`).
"""

from __future__ import annotations

from pathlib import Path


def plan(agents, tasks, episodes: int, workers: int, action_set: str, ray,
         continuous: bool = False) -> str:
    """What compare will do, said before it starts: the episodes, the processes, the
    tasks whose precompute comes first, and how long the compare record's run took."""
    import inspect

    from baselines.jobs.evaluate import protocol
    from nbt_envs.envs import task
    from nbt_envs.envs.base import TouchEnv
    from nbt_envs.model import precompute

    spacing = inspect.signature(TouchEnv.__init__).parameters["grid_spacing"].default
    jobs = len(agents) * len(tasks)
    where = f"as Ray tasks ({ray})" if ray else \
        f"on {min(workers, jobs)} process{'es' if min(workers, jobs) > 1 else ''}"
    def n(k, word):
        return f"{k} {word}{'' if k == 1 else 's'}"
    text = (f"compare: {n(len(agents), 'agent')} x {n(len(tasks), 'task')} x "
            f"{n(episodes, 'episode')} = {n(jobs * episodes, 'episode')}, {where}")
    cold = [t.split("/")[1] for t in tasks
            if not precompute.cached(task.get(t), spacing, action_set)]
    if cold:
        text += (f"; first the precompute of {', '.join(cold)}, not in the disk cache "
                 "(once: later runs read it)")
    try:
        ref = protocol()
    except ValueError:
        ref = {}
    if ref.get("wall_s") and not continuous:
        text += (f". The compare record's run ({ref['episodes']} episodes of every agent "
                 f"and task, precompute cached) took {ref['wall_s'] / 60:.0f} min on "
                 f"{ref['machine']}, {ref['workers']} processes")
    return text + "."


def write_reference(folder: str | Path, res: dict, seed: int, workers: int,
                    command: str) -> list:
    """Write compare's episodes (``res``: compare's results with ``tasks``,
    ``episodes_n`` and ``wall_s``) and the protocol's fields into ``folder``, the shipped
    agents' reference; returns the files written."""
    from baselines import record
    from baselines.jobs.evaluate import budgets, protocol_fields
    from baselines.jobs.evaluate import write_reference as write

    meta = {**protocol_fields(budgets(res["tasks"]), res["episodes_n"], seed),
            "commit": record.commit(), "command": command,
            "versions": record.versions(), "machine": record.machine(),
            "workers": workers, "wall_s": res["wall_s"],
            "agents": sorted({e.agent for e in res["episodes"]})}
    return write(folder, res["episodes"], meta)
