"""The belief's model of a task configuration: the model the env keeps and the agents plan on.

It knows nothing of Gymnasium or of the simulation it estimates. A configuration (a
task, a grid spacing, an action set) has :class:`~nbt_envs.model.tables.Tables`, computed once by
:func:`nbt_envs.model.precompute.tables_for`: the state grid, the candidates and the first-contact
travel of every candidate for every cell and model (predicted by :mod:`nbt_envs.model.geometry`
from the belief's own compiled copy of the task's MJCF). :class:`InferenceModel` adds the
measurement model the belief assumes (:class:`nbt_envs.model.sensing.MeasurementModel`) and
answers, for a :class:`~nbt_envs.model.belief.Belief`: which candidates are feasible
(:meth:`~InferenceModel.masks`), how a touch's :class:`~nbt_envs.world.sensors.Measurement`
updates it (:meth:`~InferenceModel.update`, one compiled pass;
:meth:`~InferenceModel.log_likelihood` is its numpy reference), and the per-candidate
step weights the information gain (:mod:`nbt_envs.model.information`) needs.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from nbt_envs._checks import check_bool, check_choice, check_diffusion, check_number
from nbt_envs.model._kernels import (
    run_sums_below,
    shifted_run_sums,
    tactile_factor_all,
    touch_update_q,
)
from nbt_envs.model.belief import Belief, diffusion_share
from nbt_envs.model.candidates import LIFT_QUANTILE, reaim_projection, reaim_shift
from nbt_envs.model.paths import path_flags
from nbt_envs.model.primitives import surface_terms
from nbt_envs.model.sensing import (
    TRAVEL_QUANTUM,
    MeasurementModel,
    step_weights,
    travel_range,
)
from nbt_envs.model.tables import ACTION_SETS, Tables
from nbt_envs.world.actions import TouchAction
from nbt_envs.world.sensors import Measurement, SensorNoise

MAX_BLOCKED = 0.01
"""A candidate is masked when more belief mass than this has its start pose in contact."""


def blocked_mass_reference(travel: np.ndarray, p: np.ndarray) -> np.ndarray:
    """Per candidate, the belief mass of the joint cells whose start pose is in contact
    (first-contact travel <= 0), summed directly: the reference of :meth:`InferenceModel.
    blocked_mass`."""
    K = travel.shape[0]
    blocked = travel.reshape(K, -1) <= 0
    flat = np.asarray(p, dtype=float).ravel()
    return np.array([flat[row].sum() for row in blocked])


class AimedCandidates(Sequence):
    """The candidates at their current aim: item ``k`` is template ``k`` translated by
    its shift (grid cells x spacing), made when it is read (the last one kept), so that
    re-aiming every template at every step makes no Python object per template."""

    def __init__(self, templates, spacing: float):
        self._templates = list(templates)
        self._spacing = float(spacing)
        self._shifts = np.zeros((len(self._templates), 3), dtype=np.int64)
        self._made: dict[int, tuple[tuple, TouchAction]] = {}

    def aim(self, shifts: np.ndarray) -> None:
        """Aim template k by ``shifts[k]`` grid cells (K x 3 int)."""
        self._shifts = np.array(shifts, dtype=np.int64)

    def __len__(self) -> int:
        return len(self._templates)

    def __getitem__(self, k):
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        k = range(len(self))[k]          # IndexError past the end; negative from the end
        shift = tuple(self._shifts[k].tolist())
        made = self._made.get(k)
        if made is None or made[0] != shift:
            action = self._templates[k].translated(np.array(shift, float) * self._spacing)
            made = self._made[k] = (shift, action)
        return made[1]

    def __repr__(self) -> str:
        return f"AimedCandidates({len(self)} templates)"


@dataclass(frozen=True)
class BeliefConfig:
    """The configuration of the belief's model of a task, every field checked here: the
    grid (``grid_spacing``, m), the candidates (``action_set``), the sensor noise the
    measurement model assumes (``noise``), re-aiming (``reaim``), Eq. 1's per-touch
    ``diffusion`` (None: the task's), the stopping rule (``threshold`` on the position
    std, m; ``model_threshold`` on the model's confidence), path pruning (``path_share``,
    None: off; :mod:`nbt_envs.model.paths`) and the memory the tables may take
    (``max_memory_gb``). The env's keywords of the same names, with their defaults."""

    grid_spacing: float = 0.0025
    action_set: str = "generated"
    noise: SensorNoise = field(default_factory=SensorNoise)
    reaim: bool = True
    diffusion: object = None
    threshold: float = 0.003
    model_threshold: float = 0.95
    path_share: float | None = None
    max_memory_gb: float = 1.0

    def __post_init__(self):
        spacing = check_number("grid_spacing", self.grid_spacing, 0.001, 0.02)
        fields = {
            "grid_spacing": spacing,
            "action_set": check_choice("action_set", self.action_set, ACTION_SETS),
            "reaim": check_bool("reaim", self.reaim),
            "diffusion": None if self.diffusion is None else check_diffusion(self.diffusion,
                                                                             spacing),
            "threshold": check_number("threshold", self.threshold, 0.0, 0.1, lo_open=True),
            "model_threshold": check_number("model_threshold", self.model_threshold, 0.0,
                                            1.0, lo_open=True),
            "path_share": None if self.path_share is None else check_number(
                "path_share", self.path_share, 0.0, 1.0),
            "max_memory_gb": check_number("max_memory_gb", self.max_memory_gb, 0.0, 1e4,
                                          lo_open=True)}
        if not isinstance(self.noise, SensorNoise):
            raise ValueError(f"noise must be a SensorNoise, got {type(self.noise).__name__}")
        for k, v in fields.items():
            object.__setattr__(self, k, v)


class InferenceModel:
    """The belief's model of one configuration with one measurement model (see the module
    docstring). ``tables`` from :func:`nbt_envs.model.precompute.tables_for`;
    ``measurement`` the belief's :class:`~nbt_envs.model.sensing.MeasurementModel`;
    ``n_models`` the discrete models."""

    def __init__(self, tables: Tables, measurement: MeasurementModel, n_models: int,
                 reaim: bool = True, spec=None, config: BeliefConfig | None = None):
        if not isinstance(measurement, MeasurementModel):
            raise ValueError(f"measurement must be a MeasurementModel, got "
                             f"{type(measurement).__name__}")
        if (spec is None) != (config is None):
            raise ValueError("spec and config go together: a task's model has both "
                             "(nbt_envs.model.precompute.inference_model), a bare one neither")
        if config is not None and not isinstance(config, BeliefConfig):
            raise ValueError(f"config must be a BeliefConfig, got {type(config).__name__}")
        # The task's configuration: Eq. 1's diffusion, the stopping rule, path pruning.
        self.spec, self.config = spec, config
        self.diffusion = (0.0, 0.0, 0.0) if config is None else (
            config.diffusion if config.diffusion is not None
            else check_diffusion(spec.diffusion, tables.spacing))
        self.diffusion_shares = tuple(diffusion_share(d, tables.spacing) for d in self.diffusion)
        self._paths = None if self.path_share is None else path_flags(tables)
        self.tables = tables
        self.measurement = measurement
        self.n_models = int(n_models)
        self.shape = (self.n_models, *(len(a) for a in tables.axes))
        self.reaims = bool(reaim)
        self._scratch = None
        self._volume = None           # the masks' summed volume (scratch)
        K = len(tables.candidates)
        self._proj = np.stack([reaim_projection(c) for c in tables.candidates])
        self._lifted = np.array([c.kind == "pinch" for c in tables.candidates])
        self._cands = AimedCandidates(tables.candidates, tables.spacing)
        self._travel = None                # the re-aimed tables, materialized on demand
        self._readings = None
        self.shifts = np.zeros((K, 3), dtype=np.int64)

    threshold = property(lambda self: None if self.config is None else self.config.threshold,
                         doc="The position std (m) of the stopping rule (None: a bare model).")
    model_threshold = property(
        lambda self: None if self.config is None else self.config.model_threshold,
        doc="The model confidence of the stopping rule (None: a bare model).")
    path_share = property(lambda self: None if self.config is None else self.config.path_share,
                          doc="Path pruning's share of the belief (None: off).")

    # --- the prediction step (Eq. 1) and the stopping rule ------------------------------------
    def predict(self, belief: Belief) -> None:
        """Eq. 1, before every touch after the first: the belief diffused by the task's
        per-touch displacement (the last touch may have moved the object)."""
        belief.diffuse(self.diffusion_shares)

    def model_confidence(self, belief: Belief) -> float:
        """P(the reported model is right) of ``belief``
        (:meth:`nbt_envs.envs.task.TaskSpec.model_confidence`)."""
        return self._configured().model_confidence(belief.model_probabilities())

    def model_confidences(self, PM) -> np.ndarray:
        """:meth:`model_confidence` of every row of model probabilities ``PM`` (..., models)
        (:meth:`nbt_envs.envs.task.TaskSpec.model_confidences`)."""
        return self._configured().model_confidences(PM)

    def meets_rule(self, std, confidence):
        """The stopping rule on a position std (m) and a model confidence (scalars or
        arrays alike): std within :attr:`threshold` and confidence at least
        :attr:`model_threshold`."""
        return (std <= self.threshold) & (confidence >= self.model_threshold)

    def resolves(self, belief: Belief) -> bool:
        """The stopping rule (:meth:`meets_rule`) for ``belief``: its position std (the root
        of its covariance's trace) and its :meth:`model_confidence`."""
        std = math.sqrt(max(float(np.trace(belief.covariance())), 0.0))
        return bool(self.meets_rule(std, self.model_confidence(belief)))

    def _configured(self):
        if self.spec is None:
            raise ValueError("this model has no task configuration: build it with "
                             "nbt_envs.model.precompute.inference_model")
        return self.spec

    # --- the grid and the candidates ------------------------------------------------------
    @property
    def axes(self) -> list:
        """Cell centres per axis (m, offsets from the nominal pose)."""
        return self.tables.axes

    @property
    def points(self) -> np.ndarray:
        """(cells, 3): the offset of every position cell."""
        return self.tables.points

    @property
    def origin(self) -> np.ndarray:
        """The nominal object origin (world, m)."""
        return self.tables.origin

    @property
    def candidates(self) -> AimedCandidates:
        """The candidates at their current aim (the templates translated by :attr:`shifts`
        grid cells): a sequence whose items are made when read."""
        return self._cands

    @property
    def templates(self) -> list[TouchAction]:
        """The candidates at their nominal aim (the prior's mean)."""
        return self.tables.candidates

    @property
    def travel(self) -> np.ndarray:
        """(K, models, cells) int16: each candidate's first contact at its current aim, in
        1/16 steps (read-only; materialized from the extended tables when asked for: the
        compiled paths read those directly)."""
        if self._travel is None:
            t = self.tables
            self._travel = np.stack([t.table(a, g).reshape(self.n_models, -1)
                                     for a, g in enumerate(self.shifts)])
            self._travel.setflags(write=False)
        return self._travel

    @property
    def readings(self) -> np.ndarray:
        """(K, models, cells) uint8: the class of the tactile reading of each candidate's
        first contact at its current aim (its template's own ids,
        :func:`nbt_envs.model.geometry.first_contact_reading`), like :attr:`travel`."""
        if self._readings is None:
            t = self.tables
            self._readings = np.stack([t.table(a, g, reading=True).reshape(self.n_models, -1)
                                       for a, g in enumerate(self.shifts)])
            self._readings.setflags(write=False)
        return self._readings

    def table_row(self, a: int) -> np.ndarray:
        """Flat int16 (models x cells): candidate ``a``'s first contact at its current aim."""
        return np.ascontiguousarray(self.tables.table(a, self.shifts[a])).reshape(-1)

    @property
    def offsets(self) -> np.ndarray:
        """(K, 3): where the grid reads each extended table (extent - shift)."""
        return self.tables.extent - self.shifts

    # --- re-aiming (paper Section III-C, at every step) -------------------------------------
    def reaim(self, belief: Belief) -> np.ndarray:
        """Aim every candidate at ``belief``: translate template k by the grid vector
        nearest the posterior mean's offset across its direction
        (:func:`nbt_envs.model.candidates.reaim_shift`); its table becomes a slice of the
        extended table (:meth:`Tables.table`). Returns the indices that moved. A model
        built with ``reaim=False`` keeps the nominal aim."""
        if not self.reaims:
            return np.zeros(0, dtype=np.int64)
        shifts = self.aim(belief, belief.mean())
        moved = np.flatnonzero(np.any(shifts != self.shifts, axis=1))
        if len(moved):
            self.shifts = shifts
            self._cands.aim(shifts)
            self._travel = None
            self._readings = None
        return moved

    def aim(self, probs: np.ndarray, mean) -> np.ndarray:
        """(K, 3) int: the shifts :meth:`reaim` would give for a belief with probabilities
        ``probs`` (shape :attr:`shape`, or the :class:`Belief`) and mean offset ``mean``
        (m), without moving anything (a planner's hypothetical posteriors; the nominal aim
        for a model built with ``reaim=False``)."""
        if not self.reaims:
            return np.zeros_like(self.shifts)
        return reaim_shift(self._proj, self.tables.extent, mean, self.tables.spacing,
                           self._lifted, self._top(probs))

    def blocked_mass_at(self, probs: np.ndarray, shifts: np.ndarray,
                        which: np.ndarray | None = None) -> np.ndarray:
        """:meth:`blocked_mass` of the belief ``probs`` (shape :attr:`shape`) with the
        candidates aimed by ``shifts`` (from :meth:`aim`): (K,), or for the candidates
        ``which`` only, (len(which),)."""
        t = self.tables
        base, ptr, z0s, z1s = t.z_runs()
        lo = t.extent - shifts
        dims = t.dims
        if which is not None:
            which = np.asarray(which, dtype=np.int64)
            lo, dims, base = lo[which], dims[which], base[which]
        mass = np.empty(len(lo))
        shifted_run_sums(np.ascontiguousarray(probs), np.ascontiguousarray(dims),
                         np.ascontiguousarray(lo), np.ascontiguousarray(base), ptr, z0s, z1s,
                         mass)
        return mass

    def _top(self, probs) -> float:
        """The z offset (m) below which :data:`nbt_envs.model.candidates.LIFT_QUANTILE` of the
        belief (a :class:`Belief` or its probabilities) lies (the pinches close above it)."""
        if not self._lifted.any():
            return 0.0
        if isinstance(probs, Belief):       # its marginal is kept (the mean reads it too)
            pz = probs.position_marginal().sum(axis=(0, 1))
        else:
            pz = np.asarray(probs).reshape(self.shape).sum(axis=0).sum(axis=(0, 1))
        i = int(np.searchsorted(np.cumsum(pz), LIFT_QUANTILE * pz.sum()))
        return float(self.axes[2][min(i, len(pz) - 1)])

    @property
    def n_cells(self) -> int:
        """Joint cells (models x positions)."""
        return int(np.prod(self.shape))

    def new_belief(self, log_prior=None) -> Belief:
        """A belief over this model's grid and models."""
        return Belief(self.axes, self.n_models, log_prior)

    # --- masks ------------------------------------------------------------------------------
    def blocked_mass(self, belief: Belief) -> np.ndarray:
        """(K,): the belief mass whose start pose is in contact, per candidate (runs of
        blocked cells through one prefix sum)."""
        mass = np.empty(len(self.candidates))
        t = self.tables
        shifted_run_sums(belief.probs, t.dims, self.offsets, *t.z_runs(), mass)
        return mass

    def masks(self, belief: Belief) -> np.ndarray:
        """Bool (K,): candidates whose start pose is in contact for at most
        :data:`MAX_BLOCKED` of the belief: ``blocked_mass(belief) <= MAX_BLOCKED``, the
        runs summed only for the candidates whose blocked cells' bounding boxes hold more
        (:func:`nbt_envs.model._kernels.run_sums_below`); with :attr:`path_share`, also those
        whose path meets something else for at most that share
        (:class:`nbt_envs.model.paths.PathFlags`)."""
        t = self.tables
        if self._volume is None:
            self._volume = np.empty((self.shape[0], *(n + 1 for n in self.shape[1:])))
        out = np.zeros(len(self.candidates), dtype=bool)
        run_sums_below(belief.probs, t.dims, self.offsets, *t.z_runs(), t.blocked_boxes(),
                       MAX_BLOCKED, self._volume, out)
        if self._paths is not None:
            out &= self._paths.clear(belief.probs, self.offsets, self.path_share)
        return out

    # --- the contact model ------------------------------------------------------------------
    def spread(self, a: int) -> float:
        """Half-width (in steps of candidate ``a``) of the window over which a cell's first
        contact varies (:attr:`MeasurementModel.contact_spread`)."""
        return self.measurement.contact_spread / float(self.tables.step_length[a])

    def step_weights(self, a: int) -> np.ndarray:
        """P(first-contact step k | cell) per quantized travel of candidate ``a``
        (:func:`nbt_envs.model.sensing.step_weights` at the candidate's spread; read-only)."""
        w = self.tables.weights.get(a)
        if w is None:
            w = step_weights(self.spread(a), self.candidates[a].T)
            w.setflags(write=False)
            self.tables.weights[a] = w
        return w

    # --- the update -------------------------------------------------------------------------
    def update(self, belief: Belief, a: int, z: Measurement) -> None:
        """Eq. 2 for one touch of candidate ``a`` in one compiled pass
        (:func:`nbt_envs.model._kernels.touch_update_q`): equal to Bayes' rule with
        :meth:`log_likelihood`, its reference."""
        cand = self.candidates[a]
        mm = self.measurement
        table = mm.stop_log_likelihood(np.arange(cand.T + 1), z.stop_index, z.stopped, cand.T)
        e = np.exp(table - table.max())
        W = self.step_weights(a)
        if z.stopped:
            ks = np.arange(cand.T + 1)
            A = W @ np.where(ks <= z.stop_index, e, 0.0)
            B = W @ np.where(ks > z.stop_index, e, 0.0)
            R, P = self.tactile_factor(z)
        else:
            A, B, R, P = W @ e, np.zeros(1), np.ones(1), 0.0
        n = belief.n_cells
        new_log, new_p = np.empty(n), np.empty(n)
        code = touch_update_q(belief.log.reshape(-1), belief.probs.reshape(-1),
                              self.table_row(a), travel_range(cand.T)[0],
                              A, B, R, P, bool(z.stopped), new_log, new_p)
        if code == 1:
            raise ValueError("the belief has no mass left: the readings are impossible under "
                             "the measurement model")
        belief.assign(new_log, new_p)

    def tactile_factor(self, z: Measurement) -> tuple[np.ndarray, float]:
        """Eqs. 10-11 in linear form: (exp(density) per joint cell, exp(false-positive
        density)) over every flagged surface of ``z``; the normal scored against the
        best-aligned normal of the surfaces near the contact (faces, edges, curved sides
        over the cell's extent), not the nearest face's alone."""
        mm = self.measurement
        out = np.ones(self.n_cells)
        if self._scratch is None:
            self._scratch = (np.empty(self.shape), np.empty(self.shape))
        best, nterm = self._scratch
        prims, axes = self.tables.packed.arrays, tuple(self.axes)
        for point, nrm in zip(z.points, z.normals, strict=True):
            tactile_factor_all(prims, point, nrm, axes, mm.kernel_params, best, nterm, out)
        return out, math.exp(mm.phantom_log_density(len(z.points)))

    def log_likelihood(self, a: int, z: Measurement, shift=None) -> np.ndarray:
        """The log-likelihood of ``z`` per joint cell (shape :attr:`shape`) in numpy, the
        reference of :meth:`update`: Eq. 9 integrated over each cell
        (:func:`nbt_envs.model.sensing.cell_contact_log_likelihood`), the tactile term from the
        surface distance and the best-aligned normal (:func:`nbt_envs.model.primitives.
        surface_terms`, :func:`nbt_envs.model.sensing.tactile_log_density`). ``shift``: the
        aim (grid cells) candidate ``a`` was executed at (default: its current aim)."""
        cand = self.candidates[a]
        mm = self.measurement
        table = self.travel[a] if shift is None else self.tables.table(a, shift)
        u = table.reshape(self.n_models, -1) / TRAVEL_QUANTUM     # (models, cells), steps
        tactile = self.tactile_log_likelihood(z) if z.stopped else None
        ll = mm.cell_log_likelihood(u, self.spread(a), z.stop_index, z.stopped, cand.T,
                                    tactile)
        return ll.reshape(self.shape)

    def tactile_log_likelihood(self, z: Measurement) -> tuple[np.ndarray, float]:
        """Eqs. 10-11 for every flagged surface: ``(real, phantom)`` log densities, numpy.
        ``real`` (models, cells): the reading's density if the cell's contact is real,
        floored at :attr:`MeasurementModel.tactile_floor`; ``phantom``: that floor, the
        density of a false positive."""
        mm = self.measurement
        out = np.zeros(self.shape)
        for point, nrm in zip(z.points, z.normals, strict=True):
            for m, prims in enumerate(self.tables.prims):
                d, nterm = surface_terms(prims, point, nrm, self.axes, mm.cutoff,
                                         mm.surface_reach, mm.normal_window)
                out[m] += mm.tactile_log_density(d, nterm)
        return out.reshape(self.n_models, -1), mm.phantom_log_density(len(z.points))
