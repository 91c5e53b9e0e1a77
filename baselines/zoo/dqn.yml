# RL Zoo hyperparameters of DQN on the nbt-envs tasks: the one source of them.
# `nbt-bench train --algo dqn` reads this file; so does RL Zoo:
#   python -m rl_zoo3.train --algo dqn --env nbt_envs/DoorHandle-v0 --gym-packages nbt_envs \
#       -conf baselines/zoo/dqn.yml --seed 0 --eval-freq 1250 --eval-episodes 20
# Every task shares the settings below (YAML aliases); n_timesteps is the shipped budget.
# The wrappers: the training reward (entropy reduction minus 0.5 bit per touch, which
# telescopes: it cannot be farmed) and the features the policy sees.
nbt_envs/DoorHandle-v0: &dqn
  n_timesteps: 10000
  policy: 'MlpPolicy'
  learning_starts: 500
  buffer_size: 50000
  exploration_fraction: 0.3
  target_update_interval: 500
  train_freq: 4
  batch_size: 64
  env_wrapper:
    - nbt_envs.envs.wrappers.EntropyReward:
        touch_cost: 0.5
    - nbt_envs.envs.wrappers.BeliefFeatures
nbt_envs/Screwdriver-v0: *dqn
nbt_envs/MugCup-v0: *dqn
nbt_envs/MugCupYaw-v0: *dqn
