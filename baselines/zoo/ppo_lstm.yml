# RL Zoo hyperparameters of RecurrentPPO (sb3-contrib) on the nbt-envs tasks: the one source of them.
# `nbt-bench train --algo recurrent_ppo` reads this file; so does RL Zoo:
#   python -m rl_zoo3.train --algo ppo_lstm --env nbt_envs/DoorHandle-v0 --gym-packages nbt_envs \
#       -conf baselines/zoo/ppo_lstm.yml --seed 0 --eval-freq 5000 --eval-episodes 20
# n_timesteps is the cap of the budget rule (baselines.jobs.train: from 50,000 steps on,
# training stops at the first validation checkpoint where the curve is flat, else at the
# cap; validation every cap/8 steps, at most 5,000: 5,000 at the door's 200,000). Every
# task's shipped model was trained by the rule. Every task shares the other settings (YAML
# anchors and merges).
# The wrappers: the training reward (entropy reduction minus 0.5 bit per touch, which
# telescopes: it cannot be farmed) and the features the policy sees.
nbt_envs/DoorHandle-v0: &ppo_lstm
  n_timesteps: 200000
  policy: 'MlpLstmPolicy'
  n_steps: 256
  batch_size: 64
  ent_coef: 0.01
  # A 64-unit LSTM: episodes are at most a few dozen steps, and sb3-contrib's
  # default 256 units made a 4x slower learner and 11-15 MB model files.
  policy_kwargs:
    lstm_hidden_size: 64
  env_wrapper:
    - nbt_envs.envs.wrappers.EntropyReward:
        touch_cost: 0.5
    - nbt_envs.envs.wrappers.ReadingAndAction
nbt_envs/Screwdriver-v0:
  <<: *ppo_lstm
  n_timesteps: 200000
nbt_envs/MugCup-v0:
  <<: *ppo_lstm
  n_timesteps: 200000
nbt_envs/MugCupYaw-v0:
  <<: *ppo_lstm
  n_timesteps: 200000
