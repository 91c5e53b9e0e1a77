# RL Zoo hyperparameters for the nbt-envs tasks (their observation is a Dict, hence
# MultiInputPolicy). Checked with rl_zoo3 2.9.2:
#   python -m rl_zoo3.train --algo ppo --env nbt_envs/DoorHandle-v0 \
#       --gym-packages nbt_envs -conf rl_zoo/ppo.yml -n 300
# n_timesteps below is a smoke budget; pass -n for more.
nbt_envs/DoorHandle-v0:
  n_timesteps: 300
  policy: 'MultiInputPolicy'
  n_steps: 64
  batch_size: 32
nbt_envs/Screwdriver-v0:
  n_timesteps: 300
  policy: 'MultiInputPolicy'
  n_steps: 64
  batch_size: 32
nbt_envs/MugCup-v0:
  n_timesteps: 300
  policy: 'MultiInputPolicy'
  n_steps: 64
  batch_size: 32
