"""What path pruning (the env's ``path_share``, paper Section III-C) leaves to touch: per
task, at the reset of seed 0 (the default prior), the candidates the start mask leaves and
how many of those path pruning keeps at a few shares, with the mean share of the belief
whose path meets something else. Prints a Markdown table.

    python examples/path_pruning.py
"""

import gymnasium as gym
import numpy as np

import nbt_envs  # noqa: F401  (registers the ids)
from nbt_envs.envs.task import benchmark_tasks
from nbt_envs.model.paths import path_flags

SHARES = (0.01, 0.1, 0.5)


def main() -> None:
    print("| task | candidates | start-clear | " +
          " | ".join(f"path-clear at {s:g}" for s in SHARES) +
          " | mean share meeting something else |")
    print("|---" * (4 + len(SHARES)) + "|")
    for env_id in (t.id for t in benchmark_tasks()):
        env = gym.make(env_id).unwrapped
        env.reset(seed=0)
        start = env.action_masks()
        mass = path_flags(env.inference.tables).mass(env.belief.probs, env.inference.offsets)
        kept = [int((start & (mass <= s)).sum()) for s in SHARES]
        print(f"| {env_id.split('/')[1]} | {len(start)} | {int(start.sum())} | " +
              " | ".join(str(k) for k in kept) + f" | {float(np.mean(mass[start])):.2f} |")


if __name__ == "__main__":
    main()
