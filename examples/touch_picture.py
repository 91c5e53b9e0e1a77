"""The README's picture: the door task before and after NBT's first touch, the belief
drawn as a density (render_mode="rgb_array"; yellow the most likely cells).

    MUJOCO_GL=egl python examples/touch_picture.py docs/touch.png
"""

import sys

import gymnasium as gym
import numpy as np

import nbt_envs  # noqa: F401  (registers the ids)
from baselines.agents.nbt import NBTAgent


def main(path: str) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    env = gym.make("nbt_envs/DoorHandle-v0", render_mode="rgb_array")
    agent = NBTAgent(env, seed=0)
    obs, info = env.reset(seed=0)
    frames, titles = [env.render()], [f"the prior: {info['entropy_bits']:.1f} bits"]
    for _ in range(2):
        obs, _, terminated, truncated, info = env.step(agent.act(obs, info))
        frames.append(env.render())
        titles.append(f"after touch {info['touches']}: {info['entropy_bits']:.1f} bits, "
                      f"{info['position_std_mm']:.1f} mm std")
        if terminated or truncated:
            break
    fig, axes = plt.subplots(1, len(frames), figsize=(4.8 * len(frames), 3.9))
    for ax, frame, title in zip(np.atleast_1d(axes), frames, titles, strict=True):
        ax.imshow(frame)
        ax.set_title(title, fontsize=10)
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    env.close()


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "touch.png")
