"""The shared base of the three touch tasks: simulation, belief referee, Gymnasium API.

A task (:class:`TaskSpec`) names its scenes (one per discrete model: a radius
bin, a class), its prior box and its paper actions. The env simulates the
touches in MuJoCo (:mod:`nbt_envs.touch`) and keeps the histogram belief
(:mod:`nbt_envs.belief`) as its referee, updated with the belief's own geometry
(:mod:`nbt_envs.geometry`), never with the simulation's state.

What does not change between episodes (the grid, the candidates, the first-
contact step of every candidate for every cell and model) is computed once per
configuration and shared by every env of that configuration in the process.
"""

from __future__ import annotations

import hashlib
import math
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, ClassVar

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from nbt_envs._kernels import (
    run_sums,
    tactile_accumulate,
    tactile_factor_all,
    touch_update_q,
)
from nbt_envs.actions import backed_off, generated
from nbt_envs.belief import Belief
from nbt_envs.geometry import (
    HandModel,
    PackedPrimitives,
    PartMotion,
    first_contact_travel,
    near_surface_distance_fast,
    object_primitives,
)
from nbt_envs.hand import SURFACES, TAXEL_PADS, TAXEL_SHAPE
from nbt_envs.scenes import Scene
from nbt_envs.sensing import (
    TRAVEL_QUANTUM,
    SensorNoise,
    cell_contact_log_likelihood,
    contact_log_likelihood,
    quantize_travel,
    step_weights,
    travel_range,
)
from nbt_envs.touch import TouchAction, Toucher

ACTION_SETS = ("generated", "paper")
PRIOR_KINDS = ("uniform", "gaussian", "array")
MODEL_RATE_FLOOR = 1e-3
"""The belief never models a perfect detector: its alpha and beta are at least this."""
MAX_BLOCKED = 0.01
"""A candidate is masked when more belief mass than this has its start pose in contact."""
_LN2 = math.log(2.0)


@dataclass(frozen=True)
class TaskSpec:
    """What a task is: scenes per model, prior box, thresholds, paper actions."""

    name: str
    scenes: tuple                 # (scene name, radius or None) per discrete model
    labels: tuple                 # label of each model
    half_width: tuple             # prior half-width per axis (m)
    table: bool
    approach: tuple | None        # side the robot works from (None: any)
    paper_actions: Callable       # (nominal origin, half widths) -> list[TouchAction]
    radii: tuple | None = None    # radius of each model (screwdriver)
    model_tolerance: int = 0      # neighbouring models that count as the same estimate


@dataclass
class Inference:
    """Everything the belief needs that does not change between episodes."""

    axes: list
    points: np.ndarray            # (cells, 3) offsets
    prims: list                   # per model
    origin: np.ndarray            # nominal object origin (world)
    candidates: list
    travel: np.ndarray            # (K, models, cells) int16: first contact, in step quanta
    step_length: np.ndarray       # (K,): travel (m) of the leading part per step
    blocked: tuple = None         # runs of joint cells whose start is in contact, per K
    packed: object = None         # the primitives of every model, for the compiled kernels
    weights: dict = None          # per candidate: step_weights table (filled on demand)


_CACHE: dict = {}


def _runs(rows: np.ndarray) -> tuple:
    """The True entries of each row of a bool (K, n) array as index runs: (starts, ends,
    offsets), row k's runs being offsets[k]:offsets[k + 1]. Blocked cells come in long
    runs (contiguous in z), so summing over them is a few contiguous passes."""
    b = np.zeros((rows.shape[0], rows.shape[1] + 2), dtype=np.int8)
    b[:, 1:-1] = rows
    d = np.diff(b, axis=1)
    ks, starts = np.nonzero(d == 1)
    _, ends = np.nonzero(d == -1)
    offsets = np.zeros(rows.shape[0] + 1, dtype=np.int64)
    np.cumsum(np.bincount(ks, minlength=rows.shape[0]), out=offsets[1:])
    return starts.astype(np.int64), ends.astype(np.int64), offsets


def grid_axes(half_width, spacing: float) -> list:
    """Cell centres per axis: symmetric about 0, ``spacing`` apart, within the half-width."""
    axes = []
    for h in half_width:
        n = math.floor(2 * h / spacing + 1e-9) + 1
        axes.append((np.arange(n) - (n - 1) / 2) * spacing)
    return axes


def _candidates_and_travel(spec, action_set, prims, hand, origin, points):
    """The candidates and their first-contact travel per model and cell (the costly part)."""
    half = np.array(spec.half_width)
    c = [np.linspace(-h, h, 5) for h in half]
    coarse = np.stack(np.meshgrid(*c, indexing="ij"), -1).reshape(-1, 3)
    widest = len(prims) - 1 if spec.radii is not None else 0
    if action_set == "paper":
        cands = list(spec.paper_actions(origin, half))
    else:
        base = prims[len(prims) // 2] if spec.radii is not None else prims[0]
        cands = generated(base, origin, half, spec.table, approach=spec.approach)
        cands = [backed_off(a, prims[widest], hand, coarse) for a in cands]
    u = np.stack([np.stack([quantize_travel(first_contact_travel(p, hand, a, points), a.T)
                            for p in prims]) for a in cands])
    if action_set == "generated":
        # Candidates that start in contact for (nearly) the whole prior are never usable.
        usable = (u > 0).mean(axis=(1, 2)) > 0.01
        cands = [a for a, ok in zip(cands, usable, strict=True) if ok]
        u = u[usable]
    return cands, u


def cache_dir() -> Path | None:
    """Where the precompute is kept between processes: ``$NBT_ENVS_CACHE`` (``off`` to
    disable), else ``~/.cache/nbt_envs``."""
    env = os.environ.get("NBT_ENVS_CACHE")
    if env == "off":
        return None
    return Path(env) if env else Path.home() / ".cache" / "nbt_envs"


def _fingerprint(key) -> str:
    # Everything the precompute depends on: the configuration, the MJCF, the code that
    # builds candidates and predicts contact, and the versions of what it runs on.
    h = hashlib.sha256(repr(key).encode())
    root = Path(__file__).resolve().parent.parent
    files = sorted(root.glob("xml/**/*.xml")) + [
        root / n for n in ("geometry.py", "actions.py", "scenes.py", "hand.py", "touch.py",
                          "sensing.py")]
    files += sorted((root / "envs").glob("*.py"))
    for f in files:
        h.update(f.read_bytes())
    h.update(f"{np.__version__} {mujoco.__version__}".encode())
    return h.hexdigest()[:32]


def _disk_load(key):
    d = cache_dir()
    if d is None:
        return None
    path = d / f"{key[0]}-{_fingerprint(key)}.npz"
    try:
        with np.load(path, allow_pickle=False) as z:
            cands = [TouchAction(name=str(n), kind=str(k), surface=str(s), positions=p,
                                 openings=o, quat=q)
                     for n, k, s, p, o, q in zip(z["name"], z["kind"], z["surface"],
                                                 z["positions"], z["openings"], z["quat"],
                                                 strict=True)]
            return cands, z["travel"].copy()
    except (OSError, KeyError, ValueError):
        return None


def _disk_store(key, cands, u) -> None:
    d = cache_dir()
    if d is None:
        return
    path = d / f"{key[0]}-{_fingerprint(key)}.npz"
    try:
        d.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npz")
        np.savez(tmp, name=np.array([a.name for a in cands]),
                 kind=np.array([a.kind for a in cands]),
                 surface=np.array([a.surface for a in cands]),
                 positions=np.stack([a.positions for a in cands]),
                 openings=np.stack([a.openings for a in cands]),
                 quat=np.stack([a.quat for a in cands]), travel=u)
        os.replace(tmp, path)       # atomic: concurrent workers never read half a file
    except OSError as err:
        warnings.warn(f"nbt_envs: could not cache the precompute in {d}: {err}", stacklevel=3)


def inference_for(spec: TaskSpec, spacing: float, action_set: str) -> Inference:
    """The (cached) inference model of a task configuration."""
    key = (spec.name, float(spacing), action_set)
    if key in _CACHE:
        return _CACHE[key]
    axes = grid_axes(spec.half_width, spacing)
    grids = np.meshgrid(*axes, indexing="ij")
    points = np.stack([g.ravel() for g in grids], axis=1)
    scenes = [Scene.build(n, r) for n, r in spec.scenes]     # the belief's own copies
    prims = [object_primitives(s.model, s.data) for s in scenes]
    hand = HandModel.from_model(scenes[0].model)
    origin = scenes[len(scenes) // 2].nominal_position
    stored = _disk_load(key)
    if stored is not None:
        cands, u = stored
    else:
        cands, u = _candidates_and_travel(spec, action_set, prims, hand, origin, points)
        _disk_store(key, cands, u)
    steps = [float(PartMotion.of(hand, a).lengths.max()) / (a.T - 1) for a in cands]
    inf = Inference(axes, points, prims, origin, cands, u, np.array(steps))
    inf.blocked = _runs(u.reshape(len(cands), -1) <= 0)
    inf.packed = PackedPrimitives.of(prims)
    inf.weights = {}
    _CACHE[key] = inf
    return inf


def _check_number(name, value, lo, hi, lo_open=False, hi_open=False):
    numeric = (int, float, np.integer, np.floating)
    ok_type = isinstance(value, numeric) and not isinstance(value, bool)
    if not ok_type or not math.isfinite(float(value)):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    v = float(value)
    below = v <= lo if lo_open else v < lo
    above = v >= hi if hi_open else v > hi
    if below or above:
        lb = "(" if lo_open else "["
        rb = ")" if hi_open else "]"
        raise ValueError(f"{name} must be in {lb}{lo}, {hi}{rb}, got {value!r}")
    return v


class TouchEnv(gym.Env):
    """Base class of the touch tasks; see the task classes for the full documentation."""

    metadata: ClassVar[dict] = {"render_modes": ["rgb_array"], "render_fps": 4}
    spec_task: TaskSpec

    def __init__(self, alpha: float = 0.005, beta: float = 0.02, sigma_p: float = 0.001,
                 sigma_n: float = 0.05, grid_spacing: float = 0.0025, max_touches: int = 10,
                 gamma: float = 0.0, action_set: str = "generated", render_mode: str | None = None,
                 threshold: float = 0.003, model_threshold: float = 0.95):
        self._kwargs = dict(alpha=alpha, beta=beta, sigma_p=sigma_p, sigma_n=sigma_n,
                            grid_spacing=grid_spacing, max_touches=max_touches, gamma=gamma,
                            action_set=action_set, render_mode=render_mode, threshold=threshold,
                            model_threshold=model_threshold)
        self.noise = SensorNoise(alpha=alpha, beta=beta, sigma_p=sigma_p, sigma_n=sigma_n)
        self.grid_spacing = _check_number("grid_spacing", grid_spacing, 0.001, 0.02)
        if isinstance(max_touches, bool) or not isinstance(max_touches, (int, np.integer)) \
                or not 1 <= max_touches <= 1000:
            raise ValueError(f"max_touches must be an integer in [1, 1000], got {max_touches!r}")
        self.max_touches = int(max_touches)
        self.gamma = _check_number("gamma", gamma, 0.0, 1e6)
        if action_set not in ACTION_SETS:
            raise ValueError(f"action_set must be one of {', '.join(ACTION_SETS)}, "
                             f"got {action_set!r}")
        self.action_set = action_set
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.render_mode = render_mode
        self.threshold = _check_number("threshold", threshold, 0.0, 0.1, lo_open=True)
        self.model_threshold = _check_number("model_threshold", model_threshold, 0.0, 1.0,
                                             lo_open=True)
        spec = self.spec_task
        self.inference = inference_for(spec, self.grid_spacing, action_set)
        self.candidates: list[TouchAction] = self.inference.candidates
        self.costs = np.array([a.path_length for a in self.candidates])
        self.n_models = len(spec.scenes)
        # The belief's measurement model: the sensor noise, with the detector rates
        # floored and the tactile spreads widened by the cell's own extent (a cell
        # stands for every state within it, uniform per axis: variance spacing^2 / 12).
        self.model_alpha = max(self.noise.alpha, MODEL_RATE_FLOOR)
        self.model_beta = max(self.noise.beta, MODEL_RATE_FLOOR)
        self.model_sigma_p = math.sqrt(self.noise.sigma_p ** 2 + self.grid_spacing ** 2 / 12)
        self.model_sigma_n = math.sqrt(self.noise.sigma_n ** 2 + 0.05 ** 2)
        K = len(self.candidates)
        n = len(SURFACES)
        self.action_space = spaces.Discrete(K)
        self.observation_space = spaces.Dict({
            "contact": spaces.MultiBinary(n),
            "force": spaces.Box(0.0, np.inf, (n,), np.float32),
            "tactile": spaces.Box(-np.inf, np.inf, (n, 6), np.float32),
            "taxels": spaces.Box(0.0, np.inf, (len(TAXEL_PADS), TAXEL_SHAPE[0] * TAXEL_SHAPE[1]),
                                 np.float32),
            "travel": spaces.Box(0.0, 1.0, (1,), np.float32),
            "hand_pose": spaces.Box(-np.inf, np.inf, (7,), np.float32),
        })
        self._scenes: dict[int, Scene] = {}
        self._touchers: dict[int, Toucher] = {}
        self._renderer = None
        self._scratch = None
        self.belief: Belief | None = None
        self._done = True
        self._reset_called = False

    # --- helpers -----------------------------------------------------------------
    def _scene(self, m: int) -> Scene:
        if m not in self._scenes:
            name, radius = self.spec_task.scenes[m]
            self._scenes[m] = Scene.build(name, radius)
            self._touchers[m] = Toucher(self._scenes[m])
        return self._scenes[m]

    def _prior_log(self, prior) -> np.ndarray:
        inf = self.inference
        shape = (self.n_models, *(len(a) for a in inf.axes))
        if prior is None:
            return np.zeros(shape)
        if not isinstance(prior, dict) or "kind" not in prior:
            raise ValueError("options['prior'] must be a dict with a 'kind' of "
                             f"{', '.join(PRIOR_KINDS)}, got {prior!r}")
        kind = prior["kind"]
        if kind not in PRIOR_KINDS:
            raise ValueError(f"options['prior']['kind'] must be one of {', '.join(PRIOR_KINDS)},"
                             f" got {kind!r}")
        pts = inf.points
        if kind == "array":
            p = np.asarray(prior.get("probabilities"), dtype=float)
            if p.shape != shape:
                raise ValueError(f"options['prior']['probabilities'] must have shape {shape}, "
                                 f"got {p.shape}")
            if not np.all(np.isfinite(p)) or np.any(p < 0) or p.sum() <= 0:
                raise ValueError("options['prior']['probabilities'] must be finite, >= 0 and "
                                 "not all zero")
            with np.errstate(divide="ignore"):
                return np.log(p)
        models = np.asarray(prior.get("model_probabilities", np.full(self.n_models,
                                                                     1 / self.n_models)), float)
        if models.shape != (self.n_models,) or np.any(models < 0) or not models.sum() > 0:
            raise ValueError(f"options['prior']['model_probabilities'] must be {self.n_models} "
                             f"non-negative numbers, not all zero, got {models!r}")
        with np.errstate(divide="ignore"):
            lm = np.log(models / models.sum())
        if kind == "uniform":
            half = np.asarray(prior.get("half_width", self.spec_task.half_width), dtype=float)
            centre = np.asarray(prior.get("centre", np.zeros(3)), dtype=float)
            if half.shape != (3,) or centre.shape != (3,) or np.any(half <= 0) \
                    or not np.all(np.isfinite(np.r_[half, centre])):
                raise ValueError("options['prior'] 'half_width' (3 positive numbers) and "
                                 "'centre' (3 numbers) of a uniform prior, "
                                 f"got {half!r}, {centre!r}")
            inside = np.all(np.abs(pts - centre) <= half + 1e-9, axis=1)
            if not inside.any():
                raise ValueError("options['prior']: the uniform box contains no grid cell")
            lp = np.where(inside, 0.0, -np.inf)
        else:
            mean = np.asarray(prior.get("mean", np.zeros(3)), dtype=float)
            std = np.asarray(prior.get("std"), dtype=float)
            if mean.shape != (3,) or std.shape != (3,) or np.any(~(std > 0)) \
                    or not np.all(np.isfinite(np.r_[mean, std])):
                raise ValueError("options['prior'] of kind 'gaussian' needs 'mean' (3 numbers) "
                                 f"and 'std' (3 positive numbers, m), got {mean!r}, {std!r}")
            lp = -0.5 * (((pts - mean) / std) ** 2).sum(axis=1)
        return (lm[:, None] + lp[None, :]).reshape(shape)

    def _true_state(self, given, log_prior):
        inf = self.inference
        p = np.exp(log_prior - log_prior.max())
        p = p / p.sum()
        cells = p.reshape(self.n_models, -1)
        if given is None:
            flat = int(self.np_random.choice(cells.size, p=cells.ravel()))
            m, c = divmod(flat, cells.shape[1])
            jitter = self.np_random.uniform(-0.5, 0.5, 3) * self.grid_spacing
            return m, inf.points[c] + jitter
        if not isinstance(given, dict) or "position" not in given:
            raise ValueError("options['true_state'] must be a dict with 'position' (3 numbers, "
                             "m, offset from the nominal pose) and optionally 'model'")
        pos = np.asarray(given["position"], dtype=float)
        if pos.shape != (3,) or not np.all(np.isfinite(pos)):
            raise ValueError(f"options['true_state']['position'] must be 3 finite numbers, "
                             f"got {given['position']!r}")
        m = given.get("model", 0)
        if isinstance(m, str):
            if m not in self.spec_task.labels:
                raise ValueError(f"options['true_state']['model'] must be one of "
                                 f"{self.spec_task.labels}, got {m!r}")
            m = self.spec_task.labels.index(m)
        if isinstance(m, bool) or not isinstance(m, (int, np.integer)) \
                or not 0 <= m < self.n_models:
            raise ValueError(f"options['true_state']['model'] must be an index in "
                             f"[0, {self.n_models - 1}] or a label, got {m!r}")
        half = np.array([a[-1] for a in inf.axes]) + self.grid_spacing / 2
        if np.any(np.abs(pos) > half):
            raise ValueError(f"options['true_state']['position'] {pos.tolist()} lies outside "
                             f"the grid (|offset| <= {half.tolist()} m)")
        idx = [int(np.argmin(np.abs(a - v))) for a, v in zip(inf.axes, pos, strict=True)]
        if cells[m, np.ravel_multi_index(idx, [len(a) for a in inf.axes])] <= 0:
            raise ValueError("options: the prior excludes the true state (its cell has no mass)")
        return int(m), pos

    # --- Gymnasium API --------------------------------------------------------------
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if options is not None and not isinstance(options, dict):
            raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
        options = options or {}
        unknown = set(options) - {"prior", "true_state"}
        if unknown:
            raise ValueError(f"unknown options {sorted(unknown)}: allowed are 'prior', "
                             "'true_state'")
        log_prior = self._prior_log(options.get("prior"))
        self.true_model, self.true_position = self._true_state(options.get("true_state"),
                                                              log_prior)
        inf = self.inference
        self.belief = Belief(inf.axes, self.n_models, log_prior)
        self._refresh_mask()
        scene = self._scene(self.true_model)
        mujoco.mj_resetData(scene.model, scene.data)
        scene.set_object_offset(self.true_position)
        hand = self._touchers[self.true_model].hand
        hand.park(scene.data)
        mujoco.mj_forward(scene.model, scene.data)
        self.touches = 0
        self.steps = 0
        self.path_length = 0.0
        self._done = False
        self._reset_called = True
        self._last_reading = None
        obs = self._observation(None)
        return obs, self._info(ig=0.0, valid=True, cost=0.0)

    def step(self, action):
        if not self._reset_called:
            raise RuntimeError("step() called before reset(): call reset() first")
        if self._done:
            raise RuntimeError("step() called after the episode ended: call reset()")
        if isinstance(action, (bool, np.bool_)) or (not isinstance(action, (int, np.integer)) \
                and not (isinstance(action, np.ndarray) and action.shape == ()
                         and np.issubdtype(action.dtype, np.integer))):
            raise ValueError(f"action must be an integer candidate index, got {action!r}")
        a = int(action)
        if not 0 <= a < len(self.candidates):
            raise ValueError(f"action must be in [0, {len(self.candidates) - 1}], got {a}")
        self.steps += 1
        if not self._mask[a]:
            # Documented no-op: a masked candidate is not executed (its start pose would
            # collide); the step counts towards max_touches, the belief is unchanged.
            obs = self._observation(self._last_reading)
            truncated = self.steps >= self.max_touches
            self._done = truncated
            return obs, 0.0, False, truncated, self._info(ig=0.0, valid=False, cost=0.0)
        cand = self.candidates[a]
        m = self.true_model
        reading = self._touchers[m].execute(cand, self.noise, self.np_random)
        before = self.belief.log.copy()
        self._update_belief(a, reading)
        self._refresh_mask()
        post = self.belief._probs()
        live = post > 0        # cells the prior excludes stay at -inf: no 0 * nan
        ig = float((post[live] * (self.belief.log[live] - before[live])).sum() / _LN2)
        ig = max(ig, 0.0)
        self.touches += 1
        self.path_length += cand.path_length
        self._last_reading = reading
        reward = ig - self.gamma * cand.path_length
        terminated = self._resolved()
        truncated = (not terminated) and self.steps >= self.max_touches
        self._done = terminated or truncated
        return (self._observation(reading), float(reward), bool(terminated), bool(truncated),
                self._info(ig=ig, valid=True, cost=cand.path_length))

    def action_masks(self) -> np.ndarray:
        """Bool (K,): candidates whose start pose is in contact for at most 1% of the belief."""
        if self.belief is None:
            return np.ones(len(self.candidates), dtype=bool)
        return self._mask.copy()

    def _refresh_mask(self) -> None:
        # Called whenever the belief changes (reset, update, restore).
        mass = np.empty(len(self.candidates))
        run_sums(self.belief._probs().ravel(), *self.inference.blocked, mass)
        self._mask = mass <= MAX_BLOCKED

    # --- inference --------------------------------------------------------------------
    def _spread(self, a: int) -> float:
        # A cell stands for all states within it: the first contact varies over it by
        # +/- half a cell along the motion (the same variance as a uniform cell), plus
        # 0.5 mm of model slack; in steps of the action.
        return (0.5 * self.grid_spacing + 5e-4) / float(self.inference.step_length[a])

    def step_weights(self, a: int) -> np.ndarray:
        """P(first-contact step k | cell) per quantized travel of candidate ``a``
        (:func:`nbt_envs.sensing.step_weights` at the candidate's within-cell spread)."""
        w = self.inference.weights.get(a)
        if w is None:
            w = step_weights(self._spread(a), self.candidates[a].T)
            w.setflags(write=False)
            self.inference.weights[a] = w
        return w

    def _update_belief(self, a: int, reading) -> None:
        """Eq. 2 for one touch in one compiled pass (:func:`_kernels.touch_update_q`);
        equal to ``belief.update(self._log_likelihood(a, reading))``, its reference."""
        cand = self.candidates[a]
        table = contact_log_likelihood(np.arange(cand.T + 1), reading.stop_index,
                                       reading.stopped, cand.T, self.model_alpha,
                                       self.model_beta)
        e = np.exp(table - table.max())
        W = self.step_weights(a)
        if reading.stopped:
            ks = np.arange(cand.T + 1)
            A = W @ np.where(ks <= reading.stop_index, e, 0.0)
            B = W @ np.where(ks > reading.stop_index, e, 0.0)
            R, P = self._tactile_factor(reading)
        else:
            A, B, R, P = W @ e, np.zeros(1), np.ones(1), 0.0
        n = self.belief.n_cells
        new_log, new_p = np.empty(n), np.empty(n)
        code = touch_update_q(self.belief.log.reshape(-1), self.belief._probs().reshape(-1),
                              self.inference.travel[a].reshape(-1), travel_range(cand.T)[0],
                              A, B, R, P, bool(reading.stopped), new_log, new_p)
        if code == 1:
            raise ValueError("the belief has no mass left: the readings are impossible under "
                             "the measurement model")
        self.belief._assign(new_log, new_p)

    def _tactile_factor(self, reading):
        """:meth:`_tactile_log_likelihood` in linear form: (exp(real) per joint cell,
        exp(phantom))."""
        sp, sn = self.model_sigma_p, self.model_sigma_n
        norm = -math.log(math.sqrt(2 * math.pi) * sp) - math.log(math.sqrt(2 * math.pi) * sn)
        floor1 = norm - 0.5 * 9 - 0.5 * 9
        cutoff = math.sqrt(18.0) * sp
        inf = self.inference
        axes = inf.axes
        out = np.ones(self.n_models * len(inf.points))
        flagged = np.flatnonzero(reading.contact)
        if self._scratch is None:
            shape = (self.n_models, *(len(a) for a in axes))
            self._scratch = (np.empty(shape), np.empty((*shape, 3)))
        best, normal = self._scratch
        pk = inf.packed
        for s in flagged:
            z = reading.to_world(reading.position[s])
            n = reading.direction_to_world(reading.normal[s])
            tactile_factor_all(pk.kinds, pk.pos, pk.rot, pk.size, pk.ext, pk.plane_axis,
                               pk.owner, z, n, axes[0], axes[1], axes[2], cutoff, sp, sn, norm,
                               floor1, best, normal, out)
        return out, math.exp(floor1 * len(flagged))

    def _log_likelihood(self, a: int, reading) -> np.ndarray:
        inf = self.inference
        cand = self.candidates[a]
        u = inf.travel[a] / TRAVEL_QUANTUM               # (models, cells), in steps
        spread = self._spread(a)
        tactile = self._tactile_log_likelihood(reading) if reading.stopped else None
        ll = cell_contact_log_likelihood(u, spread, reading.stop_index, reading.stopped,
                                         cand.T, self.model_alpha, self.model_beta, tactile)
        return ll.reshape(self.belief.shape)

    def _tactile_log_likelihood(self, reading):
        """Eqs. 10-11 for every flagged surface: ``(real, phantom)`` log densities.
        ``real`` (models, cells): the reading's density if the cell's contact is real,
        floored at the density of a reading 3 sigma off in both position and normal;
        ``phantom``: that floor, the density given to a false positive. A cell whose
        surface lies farther than sqrt(18) sigma_p from the contact point is at the
        floor whatever the normal, so only cells near the surface are evaluated."""
        sp, sn = self.model_sigma_p, self.model_sigma_n
        norm = -math.log(math.sqrt(2 * math.pi) * sp) - math.log(math.sqrt(2 * math.pi) * sn)
        floor1 = norm - 0.5 * 9 - 0.5 * 9
        cutoff = math.sqrt(18.0) * sp
        flagged = np.flatnonzero(reading.contact)
        axes = self.inference.axes
        out = np.zeros((self.n_models, *(len(a) for a in axes)))
        for s in flagged:
            z = reading.to_world(reading.position[s])
            n = reading.direction_to_world(reading.normal[s])
            for m, prims in enumerate(self.inference.prims):
                d, nrm = near_surface_distance_fast(prims, z, axes, cutoff)
                tactile_accumulate(d, nrm, n, cutoff, sp, sn, norm, floor1, out[m].reshape(-1))
        return out.reshape(self.n_models, -1), floor1 * len(flagged)

    def model_confidence(self) -> float:
        """Probability of the most likely model, with its ``model_tolerance`` neighbours
        on either side (the screwdriver: the radius within 1 mm)."""
        pm = self.belief.model_probabilities()
        tol = self.spec_task.model_tolerance
        if tol == 0:
            return float(pm.max())
        window = np.convolve(pm, np.ones(2 * tol + 1), mode="same")
        return float(window[int(np.argmax(pm))])

    def _resolved(self) -> bool:
        cov = self.belief.covariance()
        std = math.sqrt(max(float(np.trace(cov)), 0.0))
        return std <= self.threshold and self.model_confidence() >= self.model_threshold

    # --- observation and info -------------------------------------------------------
    def _observation(self, r) -> dict:
        n = len(SURFACES)
        if r is None:
            scene = self._scene(self.true_model)
            pos, quat = self._touchers[self.true_model].hand.palm_pose(scene.data)
            return {
                "contact": np.zeros(n, dtype=np.int8),
                "force": np.zeros(n, dtype=np.float32),
                "tactile": np.zeros((n, 6), dtype=np.float32),
                "taxels": np.zeros((len(TAXEL_PADS), TAXEL_SHAPE[0] * TAXEL_SHAPE[1]),
                                   dtype=np.float32),
                "travel": np.zeros(1, dtype=np.float32),
                "hand_pose": np.concatenate([pos, quat]).astype(np.float32),
            }
        return {
            "contact": r.contact.astype(np.int8),
            "force": np.maximum(r.force, 0.0).astype(np.float32),
            "tactile": np.concatenate([r.position, r.normal], axis=1).astype(np.float32),
            "taxels": np.maximum(r.taxels, 0.0).reshape(len(TAXEL_PADS), -1).astype(np.float32),
            "travel": np.array([r.tau], dtype=np.float32),
            "hand_pose": np.concatenate([r.palm_pos, r.palm_quat]).astype(np.float32),
        }

    def _info(self, ig: float, valid: bool, cost: float) -> dict:
        b = self.belief
        mean = b.mean()
        _, x_map = b.map()
        pm = b.model_probabilities()
        cov = b.covariance()
        spec = self.spec_task
        estimate = {"mean": mean, "map": x_map, "model_probabilities": pm,
                    "model": spec.labels[int(np.argmax(pm))]}
        true_state = {"position": self.true_position.copy(), "model": self.true_model,
                      "label": spec.labels[self.true_model]}
        info = {
            "true_state": true_state,
            "estimate": estimate,
            "error_mm": float(1000 * np.linalg.norm(mean - self.true_position)),
            "position_std_mm": float(1000 * math.sqrt(max(float(np.trace(cov)), 0.0))),
            "entropy_bits": b.entropy_bits(),
            "ig_bits": float(ig),
            "touches": int(self.touches),
            "action_mask": self.action_masks(),
            "action_valid": bool(valid),
            "cost": float(cost),
        }
        if spec.radii is not None:
            radius = float(pm @ np.array(spec.radii))
            estimate["radius"] = radius
            true_state["radius"] = spec.radii[self.true_model]
            info["radius_error_mm"] = float(1000 * abs(radius - spec.radii[self.true_model]))
        return info

    # --- rendering ------------------------------------------------------------------
    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if not self._reset_called:
            raise RuntimeError("render() called before reset()")
        scene = self._scene(self.true_model)
        if self._renderer is None:
            self._renderer = mujoco.Renderer(scene.model, 360, 480)
        r = self._renderer
        r.update_scene(scene.data, camera="viewer")
        p = self.belief.position_marginal().ravel()
        top = np.argsort(p)[::-1][:400]
        top = top[p[top] > 0]
        scn = r.scene
        peak = float(p[top[0]]) if len(top) else 1.0
        for c in top:
            if scn.ngeom >= scn.maxgeom:
                break
            w = float(p[c]) / peak
            mujoco.mjv_initGeom(scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE,
                                np.array([0.002, 0, 0]), self.inference.origin
                                + self.inference.points[c], np.eye(3).ravel(),
                                np.array([w, 0.2, 1.0 - w, 0.8], dtype=np.float32))
            scn.ngeom += 1
        return r.render().copy()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # --- pickling (MjModel/MjData are rebuilt, never pickled) -----------------------
    def __getstate__(self):
        state = {"kwargs": self._kwargs, "reset_called": self._reset_called}
        if self._reset_called:
            scene = self._scene(self.true_model)
            kind = mujoco.mjtState.mjSTATE_INTEGRATION
            sim = np.empty(mujoco.mj_stateSize(scene.model, kind))
            mujoco.mj_getState(scene.model, scene.data, sim, kind)
            state.update(
                rng=self.np_random.bit_generator.state, true_model=self.true_model,
                true_position=self.true_position, belief=self.belief.log.copy(),
                probs=np.array(self.belief._probs()),
                touches=self.touches, steps=self.steps, path_length=self.path_length,
                done=self._done, reading=self._last_reading, sim=sim)
        return state

    def __setstate__(self, state):
        self.__init__(**state["kwargs"])
        if not state["reset_called"]:
            return
        self.reset()
        self.np_random.bit_generator.state = state["rng"]
        self.true_model = state["true_model"]
        self.true_position = state["true_position"]
        self.belief._assign(state["belief"].copy(), state["probs"].copy())
        self._refresh_mask()
        self.touches, self.steps = state["touches"], state["steps"]
        self.path_length, self._done = state["path_length"], state["done"]
        self._last_reading = state["reading"]
        scene = self._scene(self.true_model)
        mujoco.mj_resetData(scene.model, scene.data)
        mujoco.mj_setState(scene.model, scene.data, state["sim"],
                           mujoco.mjtState.mjSTATE_INTEGRATION)
        mujoco.mj_forward(scene.model, scene.data)

    def __deepcopy__(self, memo):
        new = type(self).__new__(type(self))
        new.__setstate__(self.__getstate__())
        return new
