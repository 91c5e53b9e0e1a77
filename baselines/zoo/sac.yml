# RL Zoo hyperparameters of SAC on the nbt-envs tasks' continuous touches (the env's
# continuous=True: a Box(5) poke relative to the belief): the one source of them.
# `nbt-bench train --algo sac` reads this file (and makes the env continuous); so does
# RL Zoo, given the keyword:
#   python -m rl_zoo3.train --algo sac --env nbt_envs/DoorHandle-v0 --gym-packages nbt_envs \
#       --env-kwargs continuous:True -conf baselines/zoo/sac.yml --seed 0
# Where the values come from: SB3's defaults, with RL Zoo's sac.yml
# entry for Pendulum-v1 (a small continuous-control task: learning_rate 1e-3);
# buffer_size 50,000 as the DQN file's (an episode is at most a few dozen touches);
# net_arch [64, 64] for the actor and the critics, the width of the discrete learners'
# networks (SB3's default there), so that no learner gets more capacity than another.
# n_timesteps is the default budget, as the discrete learners' files. The wrappers are
# the discrete learners': the training reward and the belief's features.
nbt_envs/DoorHandle-v0: &sac
  n_timesteps: 10000
  policy: 'MlpPolicy'
  learning_rate: !!float 1e-3
  policy_kwargs:
    net_arch: [64, 64]
  buffer_size: 50000
  env_wrapper:
    - nbt_envs.envs.wrappers.EntropyReward:
        touch_cost: 0.5
    - nbt_envs.envs.wrappers.BeliefFeatures
nbt_envs/Screwdriver-v0: *sac
nbt_envs/MugCup-v0: *sac
nbt_envs/MugCupYaw-v0: *sac
