"""The sensor model is one class: a new rule written in :class:`MeasurementModel` alone
reaches every part of the belief that reads the sensors (the update, its numpy reference,
the exact and the sampled information gains, the planner's look-ahead)."""

import copy
import dataclasses

import gymnasium as gym
import numpy as np
import pytest

from baselines.agents.context import DecisionContext
from baselines.agents.planning import PlannerAgent
from nbt_envs.model.inference import InferenceModel
from nbt_envs.model.information import InformationGain
from nbt_envs.model.sampled import SampledInformationGain
from nbt_envs.model.sensing import (
    MeasurementModel,
    contact_log_likelihood,
    silent_log_likelihood,
)
from nbt_envs.world.sensors import Measurement


@dataclasses.dataclass(frozen=True)
class TwiceTheFalsePositives(MeasurementModel):
    """A new false-positive rule, written as a user would: the detector fires falsely
    twice as often as ``alpha`` says (its two Eq. 9 methods, nothing else)."""

    def stop_log_likelihood(self, first_contact, stop_index, stopped, T):
        return contact_log_likelihood(first_contact, stop_index, stopped, T,
                                      2 * self.alpha, self.beta)

    def silent_log_likelihood(self, n_silent, first_contact):
        return silent_log_likelihood(n_silent, first_contact, 2 * self.alpha, self.beta)


def _twins(model: InferenceModel):
    """The model with the new rule, the oracle (the same model with alpha doubled), and
    the model with the original rule, all at the same (initial) aim."""
    mm = model.measurement
    new = TwiceTheFalsePositives(**dataclasses.asdict(mm))
    oracle = dataclasses.replace(mm, alpha=2 * mm.alpha)
    return tuple(InferenceModel(model.tables, m, model.n_models, spec=model.spec,
                                config=model.config) for m in (new, oracle, mm))


@pytest.fixture(scope="module")
def door():
    """The door's prior belief, its mask, and a real touch's candidate and reading."""
    env = gym.make("nbt_envs/DoorHandle-v0", alpha=0.05, beta=0.05)
    _, info = env.reset(seed=3)
    base = env.unwrapped
    belief = copy.deepcopy(base.belief)
    a = int(np.flatnonzero(info["action_mask"])[0])
    env.step(a)
    z = base.last_reading.measurement()
    yield base.inference, belief, info["action_mask"], a, z
    env.close()


def test_a_new_false_positive_rule_reaches_the_update_and_its_reference(door):
    model, prior, _, a, touched = door
    new, oracle, original = _twins(model)
    assert new.measurement.alpha == original.measurement.alpha   # the same fields
    T = new.candidates[a].T
    silent = Measurement(T - 1, False, np.zeros((0, 3)), np.zeros((0, 3)))
    assert touched.stopped and len(touched.points)
    for z in (touched, silent):
        beliefs = []
        for m in (new, oracle, original):
            b = copy.deepcopy(prior)
            m.update(b, a, z)
            beliefs.append(b.probs)
        np.testing.assert_array_equal(beliefs[0], beliefs[1])
        np.testing.assert_array_equal(new.log_likelihood(a, z), oracle.log_likelihood(a, z))
        # And the rule matters: the original rate reads the same touch otherwise.
        assert not np.array_equal(beliefs[0], beliefs[2])


def test_a_new_false_positive_rule_reaches_the_information_gains_and_the_planner(door):
    model, belief, mask, _, _ = door
    new, oracle, original = _twins(model)
    for tactile in (False, True):
        np.testing.assert_array_equal(InformationGain(new, tactile=tactile).scores(belief),
                                      InformationGain(oracle, tactile=tactile).scores(belief))
    a = int(np.argmax(InformationGain(new).scores(belief)))
    got = [SampledInformationGain(m).estimate(belief, a, samples=8,
                                              rng=np.random.default_rng(1), model=True)
           for m in (new, oracle)]
    assert got[0] == got[1]
    assert not np.array_equal(InformationGain(new).scores(belief),
                              InformationGain(original).scores(belief))
    context = DecisionContext(mask, np.zeros(len(new.candidates)), 5)
    picks = [PlannerAgent.on_model(m, seed=0).decide(belief, context) for m in (new, oracle)]
    assert picks[0] == picks[1]
