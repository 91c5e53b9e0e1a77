"""The observation of the touch tasks (the readings after a touch, as a Gymnasium Dict)
and their ``info`` (the belief's estimate against the true state)."""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from nbt_envs.envs.metrics import episode_success
from nbt_envs.world.hand import SURFACES, TAXEL_PADS, TAXEL_SHAPE

_N = len(SURFACES)
_TAXELS = (len(TAXEL_PADS), TAXEL_SHAPE[0] * TAXEL_SHAPE[1])


def observation_space() -> spaces.Dict:
    """contact, force, tactile, taxels, travel and hand_pose (see the task docstrings)."""
    return spaces.Dict({
        "contact": spaces.MultiBinary(_N),
        "force": spaces.Box(0.0, np.inf, (_N,), np.float32),
        "tactile": spaces.Box(-np.inf, np.inf, (_N, 6), np.float32),
        "taxels": spaces.Box(0.0, np.inf, _TAXELS, np.float32),
        "travel": spaces.Box(0.0, 1.0, (1,), np.float32),
        "hand_pose": spaces.Box(-np.inf, np.inf, (7,), np.float32),
    })


def before_touching(palm_pos: np.ndarray, palm_quat: np.ndarray) -> dict:
    """The observation at reset: no contact, the hand at its parked pose."""
    return {
        "contact": np.zeros(_N, dtype=np.int8),
        "force": np.zeros(_N, dtype=np.float32),
        "tactile": np.zeros((_N, 6), dtype=np.float32),
        "taxels": np.zeros(_TAXELS, dtype=np.float32),
        "travel": np.zeros(1, dtype=np.float32),
        "hand_pose": np.concatenate([palm_pos, palm_quat]).astype(np.float32),
    }


def of_reading(r) -> dict:
    """The observation of a :class:`nbt_envs.sim.touch.TouchReading`."""
    return {
        "contact": r.contact.astype(np.int8),
        "force": np.maximum(r.force, 0.0).astype(np.float32),
        "tactile": np.concatenate([r.position, r.normal], axis=1).astype(np.float32),
        "taxels": np.maximum(r.taxels, 0.0).reshape(len(TAXEL_PADS), -1).astype(np.float32),
        "travel": np.array([r.tau], dtype=np.float32),
        "hand_pose": np.concatenate([r.palm_pos, r.palm_quat]).astype(np.float32),
    }


def info(belief, spec, true_model: int, true_position: np.ndarray, touches: int,
         action_mask: np.ndarray, ig: float, valid: bool, cost: float, ended: bool = False,
         terminated: bool = False) -> dict:
    """A step's ``info``: the true state, the belief's estimate, its error and spread,
    entropy, the touch's information gain, the mask, whether the action ran, its cost;
    on an episode's last step (``ended``) also ``is_success``, Gymnasium's and SB3's key
    (``EvalCallback`` and ``Monitor`` read it), by the benchmark's rule
    (:func:`nbt_envs.envs.metrics.episode_success`)."""
    mean = belief.mean()
    _, x_map = belief.map()
    pm = belief.model_probabilities()
    cov = belief.covariance()
    est = spec.estimated_model(pm)
    estimate = {"mean": mean, "map": x_map, "model_probabilities": pm,
                "model": spec.labels[est]}
    true_state = {"position": true_position.copy(), "model": true_model,
                  "label": spec.labels[true_model]}
    out = {
        "true_state": true_state,
        "estimate": estimate,
        "error_mm": float(1000 * np.linalg.norm(mean - true_position)),
        "model_correct": spec.model_correct(est, true_model),
        "position_std_mm": float(1000 * math.sqrt(max(float(np.trace(cov)), 0.0))),
        "entropy_bits": belief.entropy_bits(),
        "ig_bits": float(ig),
        "touches": int(touches),
        "action_mask": action_mask,
        "action_valid": bool(valid),
        "cost": float(cost),
    }
    if spec.parameter is not None:
        name, values = spec.parameter.name, spec.parameter.values
        value = float(pm @ np.array(values))
        estimate[name] = value
        true_state[name] = values[true_model]
        out[f"{name}_error_mm"] = float(1000 * abs(value - values[true_model]))
    out["model_identified"] = spec.identified(pm, true_model)
    if ended:
        out["is_success"] = episode_success(out, terminated)
    return out
