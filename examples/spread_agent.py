"""An agent of your own, scored by ``nbt-bench evaluate`` beside the shipped agents:

    nbt-bench evaluate --agent examples/spread_agent.py:make_agent --name spread

It touches from the direction least like those it has touched from (the largest angle to
the nearest one used), among the touches the env allows; the env re-aims every
candidate at its belief, so the agent needs no model of its own.
"""

import numpy as np


class SpreadAgent:
    def __init__(self, env):
        self.env = env.unwrapped                      # the touch env under the wrappers

    def reset(self):
        self.used = []                                # directions touched from

    def act(self, obs, info):
        dirs = np.array([c.direction for c in self.env.candidates])
        near = np.max([dirs @ u for u in self.used], axis=0) if self.used else 0 * dirs[:, 0]
        a = int(np.argmin(np.where(info["action_mask"], near, np.inf)))
        self.used.append(dirs[a])
        return a


def make_agent(env, seed):
    """The factory ``nbt-bench evaluate`` calls: one agent per task."""
    return SpreadAgent(env)
