# RL Zoo hyperparameters of DQN on the nbt-envs tasks: the one source of them.
# `nbt-bench train --algo dqn` reads this file; so does RL Zoo:
#   python -m rl_zoo3.train --algo dqn --env nbt_envs/DoorHandle-v0 --gym-packages nbt_envs \
#       -conf baselines/zoo/dqn.yml --seed 0 --eval-freq 5000 --eval-episodes 20
# n_timesteps is the cap of the budget rule (baselines.jobs.train: from 50,000 steps, and
# from the end of the exploration schedule, exploration_fraction of the cap, on,
# training stops at the first validation checkpoint where the curve is flat, else at the
# cap; validation every cap/8 steps, at most 5,000: 5,000 at the door's 200,000). Every
# task's shipped model was trained by the rule. Every task shares the other settings (YAML
# anchors and merges).
# The wrappers: the training reward (entropy reduction minus 0.5 bit per touch, which
# telescopes: it cannot be farmed) and the features the policy sees.
nbt_envs/DoorHandle-v0: &dqn
  n_timesteps: 200000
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
nbt_envs/Screwdriver-v0:
  <<: *dqn
  n_timesteps: 200000
nbt_envs/MugCup-v0:
  <<: *dqn
  n_timesteps: 200000
nbt_envs/MugCupYaw-v0:
  <<: *dqn
  n_timesteps: 200000
