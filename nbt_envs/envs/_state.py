"""Pickling and deep copies of the touch envs: the keywords rebuild the env (MjModel and
MjData are never pickled), then the episode's state is put back: the random stream, the
true state, the belief, the simulation's integration state."""

from __future__ import annotations

import mujoco
import numpy as np


class Pickling:
    """Mixin of :class:`nbt_envs.envs.base.TouchEnv`: a pickled or deep-copied env steps on
    exactly as the original would."""

    def __getstate__(self):
        state = {"kwargs": self._kwargs, "reset_called": self._reset_called}
        if self._reset_called:
            scene = self._scene(self.true_model)
            kind = mujoco.mjtState.mjSTATE_INTEGRATION
            sim = np.empty(mujoco.mj_stateSize(scene.model, kind))
            mujoco.mj_getState(scene.model, scene.data, sim, kind)
            state.update(rng=self.np_random.bit_generator.state, true_model=self.true_model,
                         true_position=self.true_position, placed=self._placed,
                         belief=self.belief.log.copy(), probs=np.array(self.belief.probs),
                         touches=self.touches, steps=self.steps, path_length=self.path_length,
                         done=self._done, reading=self._last_reading, entropy=self._entropy,
                         sim=sim, blocked={a: s.copy() for a, s in self._blocked.items()})
        return state

    def __setstate__(self, state):
        self.__init__(**state["kwargs"])
        if not state["reset_called"]:
            return
        self.reset()
        self.np_random.bit_generator.state = state["rng"]
        self.true_model = state["true_model"]
        self.true_position, self._placed = state["true_position"], state["placed"]
        self.belief.assign(state["belief"].copy(), state["probs"].copy())
        self.inference.reaim(self.belief)
        self._blocked = {a: s.copy() for a, s in state["blocked"].items()}
        self._mask, self._entropy = self._masks(), state["entropy"]
        self.touches, self.steps, self._last_reading = (state[k] for k in
                                                        ("touches", "steps", "reading"))
        self.path_length, self._done = state["path_length"], state["done"]
        scene = self._scene(self.true_model)
        mujoco.mj_resetData(scene.model, scene.data)
        mujoco.mj_setState(scene.model, scene.data, state["sim"],
                           mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(scene.model, scene.data)

    def __deepcopy__(self, memo):
        new = type(self).__new__(type(self))
        new.__setstate__(self.__getstate__())
        return new
