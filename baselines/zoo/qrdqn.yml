# RL Zoo hyperparameters of QR-DQN (sb3-contrib) on the nbt-envs tasks: the one source of them.
# `nbt-bench train --algo qrdqn` reads this file; so does RL Zoo:
#   python -m rl_zoo3.train --algo qrdqn --env nbt_envs/DoorHandle-v0 --gym-packages nbt_envs \
#       -conf baselines/zoo/qrdqn.yml --seed 0 --eval-freq 5000 --eval-episodes 20
# Tuned no more than DQN: DQN's settings of dqn.yml (the budget, buffer, exploration, target
# updates, training frequency, batch) and sb3-contrib's QR-DQN defaults for the rest (the
# quantile Huber loss, [64, 64] layers), but 25 quantiles: RL Zoo's QR-DQN entries for the
# small classic-control tasks use 10-25 (MountainCar-v0: 25). The default 200 is sized for
# Atari; here it made a 14 MB model file per run.
# n_timesteps is the cap of the budget rule (baselines.jobs.train: from 50,000 steps, and
# from the end of the exploration schedule, exploration_fraction of the cap, on,
# training stops at the first validation checkpoint where the curve is flat, else at the
# cap; validation every cap/8 steps, at most 5,000: 5,000 at the door's 200,000). Every
# task's shipped model was trained by the rule. Every task shares the other settings (YAML
# anchors and merges).
# The wrappers: the training reward (entropy reduction minus 0.5 bit per touch, which
# telescopes: it cannot be farmed) and the features the policy sees.
nbt_envs/DoorHandle-v0: &qrdqn
  n_timesteps: 200000
  policy: 'MlpPolicy'
  learning_starts: 500
  buffer_size: 50000
  exploration_fraction: 0.3
  target_update_interval: 500
  train_freq: 4
  batch_size: 64
  policy_kwargs:
    n_quantiles: 25
  env_wrapper:
    - nbt_envs.envs.wrappers.EntropyReward:
        touch_cost: 0.5
    - nbt_envs.envs.wrappers.BeliefFeatures
nbt_envs/Screwdriver-v0:
  <<: *qrdqn
  n_timesteps: 200000
nbt_envs/MugCup-v0:
  <<: *qrdqn
  n_timesteps: 200000
nbt_envs/MugCupYaw-v0:
  <<: *qrdqn
  n_timesteps: 200000
