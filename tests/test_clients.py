"""The RL stacks users train with, as their users write them (issue 28, item 4): Gymnasium's
own tools, TorchRL, Tianshou (the `clients` extra), with the package's
:class:`nbt_envs.envs.wrappers.MaskedObservation` where a library reads the action mask from
the observation. Shimmy's dm_control conversion is in tests/test_suite.py."""

import gymnasium as gym
import numpy as np
import pytest

import nbt_envs  # noqa: F401
from nbt_envs.envs.wrappers import MASK_KEYS, BeliefFeatures, MaskedObservation

DOOR = "nbt_envs/DoorHandle-v0"


def test_the_masked_observation_is_the_flattened_one_beside_the_envs_mask():
    env = MaskedObservation(gym.make(DOOR), "tianshou")
    raw = gym.make(DOOR)
    obs, info = env.reset(seed=2)
    want, _ = raw.reset(seed=2)
    assert set(obs) == {"obs", "mask"} and env.observation_space.contains(obs)
    for a in (5, 9, 40):
        np.testing.assert_array_equal(
            obs["obs"], gym.spaces.flatten(raw.observation_space, want).astype(np.float32))
        np.testing.assert_array_equal(obs["mask"], info["action_mask"].astype(np.int8))
        obs, *_, info = env.step(a)
        want, *_ = raw.step(a)
    with pytest.raises(ValueError, match="library must be one of"):
        MaskedObservation(gym.make(DOOR), "keras")
    assert MASK_KEYS["rllib"] == ("observations", "action_mask")


def test_gymnasiums_benchmark_step_and_checkers_take_the_env():
    from gymnasium.utils.env_checker import check_env
    from gymnasium.utils.env_match import check_environments_match
    from gymnasium.utils.performance import benchmark_step

    env = gym.make(DOOR, action_set="paper")
    check_env(env.unwrapped, skip_render_check=True)
    assert benchmark_step(env, target_duration=1, seed=0) > 0
    check_environments_match(gym.make(DOOR, action_set="paper"),
                             gym.make(DOOR, action_set="paper"), num_steps=8,
                             skip_render=True, seed=0)


def test_torchrl_reads_the_mask_and_samples_only_allowed_touches():
    pytest.importorskip("torchrl")
    from torchrl.envs import GymEnv, GymWrapper, TransformedEnv
    from torchrl.envs.transforms import ActionMask
    from torchrl.envs.utils import check_env_specs

    check_env_specs(GymEnv(DOOR, action_set="paper"))          # the env as it is
    env = TransformedEnv(GymWrapper(MaskedObservation(gym.make(DOOR), "torchrl")),
                         ActionMask())
    check_env_specs(env)
    env.set_seed(0)
    td = env.rollout(24, break_when_any_done=False)
    chosen = td["action"].argmax(-1, keepdim=True)
    mask = td["action_mask"]
    assert not mask.all()                                     # some touches are masked
    assert mask.gather(-1, chosen).all()                      # and none of them is chosen


def test_tianshou_collects_masked_episodes_and_takes_a_dqn_step():
    pytest.importorskip("tianshou")
    import torch
    from tianshou.algorithm.modelfree.dqn import DQN, DiscreteQLearningPolicy
    from tianshou.algorithm.optim import AdamOptimizerFactory
    from tianshou.data import Collector, VectorReplayBuffer
    from tianshou.env import DummyVectorEnv
    from tianshou.utils.net.common import Net
    from tianshou.utils.torch_utils import policy_within_training_step

    def make():
        return MaskedObservation(BeliefFeatures(gym.make(DOOR)), "tianshou")
    envs = DummyVectorEnv([make, make])
    probe = make()
    torch.manual_seed(0)
    net = Net(state_shape=probe.observation_space["obs"].shape[0],
              action_shape=probe.action_space.n, hidden_sizes=[32])
    policy = DiscreteQLearningPolicy(model=net, action_space=probe.action_space,
                                     eps_training=0.5, eps_inference=0.5)
    algo = DQN(policy=policy, optim=AdamOptimizerFactory(lr=1e-3), target_update_freq=5)
    buffer = VectorReplayBuffer(200, 2)
    stats = Collector(policy, envs, buffer, exploration_noise=True).collect(
        n_step=40, reset_before_collect=True)
    assert stats.n_collected_steps == 40 and stats.n_collected_episodes >= 2
    idx = buffer.sample_indices(0)
    assert buffer.obs.mask[idx, buffer.act[idx]].all()       # masked touches never taken
    before = [p.detach().clone() for p in net.parameters()]
    with policy_within_training_step(policy):
        out = algo.update(buffer, sample_size=16)
    assert np.isfinite(out.loss)
    assert any(not torch.equal(a, b) for a, b in zip(before, net.parameters(), strict=True))


def _snippets():
    import re
    from pathlib import Path
    text = (Path(__file__).resolve().parents[1] / "docs" / "clients.md").read_text()
    return re.findall(r"```python\n(.*?)```", text, re.S)


@pytest.mark.parametrize("k", range(4))
def test_every_snippet_of_the_clients_page_runs_as_written(k):
    import subprocess
    import sys
    code = _snippets()[k]
    for module in ("shimmy", "torchrl", "tianshou"):
        if f"import {module}" in code or f"from {module}" in code:
            pytest.importorskip(module)
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.strip()


def test_the_clients_page_has_a_snippet_per_library():
    assert len(_snippets()) == 4
