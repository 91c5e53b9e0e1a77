"""The task registry: one :class:`TaskSpec` per task, read by everything that lists tasks.

A task is one file under ``nbt_envs/envs/`` (its spec, its paper actions and its env
docstring) plus its MJCF. :func:`register` puts the spec here and registers its
Gymnasium id; the env ids, the command line's choices, ``nbt-bench compare``'s task list,
the training budgets, the scripted agent's probes and the speed benchmarks all read
:func:`tasks`. Task-specific behaviour is data or a hook of the spec, never a branch in
generic code.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

NAMESPACE = "nbt_envs"
"""Gymnasium namespace of the ids: ``nbt_envs/<env_id>``."""
ENV_REVISION = 3
"""The revision of what a trained policy depends on (the candidates, the belief's model,
the dynamics): a learned model records the revision it was trained on, and
``nbt-bench compare`` marks one trained on another as stale. 1: the first release;
2: Eq. 11 against the best-aligned normal near the contact, Eq. 1's diffusion, the
entropy reduction as the default reward; 3: the candidates re-aimed at the belief after
every touch."""


@dataclass(frozen=True)
class ModelParameter:
    """A physical quantity that tells a task's discrete models apart (the screwdriver's
    handle radius): its ``name``, its ``values`` per model (m), and the error (mm) within
    which an estimate counts as right."""

    name: str
    values: tuple
    tolerance_mm: float


READINGS = ("contact", "whole", "update")
"""The information gains NBT offers (:attr:`TaskSpec.nbt_reading`)."""
EXACT_READINGS = ("contact", "whole")
"""The exact ones among them (:attr:`TaskSpec.exact_reading`)."""


@dataclass(frozen=True)
class TaskSpec:
    """What a task is.

    * ``name``: registry key and cache prefix (``door_handle``); ``env_id``: the
      Gymnasium id without namespace (``DoorHandle-v0``).
    * ``scenes``: per discrete model (a radius bin, a class), ``(scene, parameter)``: a
      shipped scene name or an MJCF path, and the value of its build-time parameter
      (:class:`nbt_envs.world.scenes.SceneParameter`) or None. ``labels``: a name per model.
    * ``half_width``: the default prior's half-width per axis (m); ``table``: the object
      rests on a table (the hand never comes from below); ``approach``: the side the robot
      works from (None: any).
    * ``paper_actions(origin, half_width)``: the paper's actions, in the paper's order.
    * ``parameter``: the quantity the models stand for, if any (:class:`ModelParameter`;
      an episode resolves it when it lies within its tolerance of its posterior mean).
    * ``generator_model``: the model whose faces generate the candidates (the nominal
      one); ``clearance_model``: the model start poses are backed off from (the widest);
      ``reference_model``: the model whose nominal pose is the grid's origin (default:
      the middle one).
    * For the benchmark: ``benchmark`` (run by ``nbt-bench compare``), ``probes`` (the
      scripted agent's directions, cycled), ``train_steps`` (the shipped comparators'
      budget, with ``train_steps_longer`` per algorithm where a curve still rose),
      ``top`` and ``top_roll`` (a point on the object's top, offset from its nominal
      origin, and the fingertip roll of ``nbt-bench bench touch``'s typical poke).
    * ``diffusion``: the default of Eq. 1's per-touch displacement (m, per axis), calibrated
      from the object's measured displacement per touch (0 for a fixed object).
    * ``entry_point``: ``module:Class`` of the env (None: the generic
      :class:`nbt_envs.envs.base.TouchEnv` with ``task=name``).
    * ``model_prior``: the default prior's model probabilities (None: uniform over the
      models); ``accepts``: per model, the models an estimate of it counts as right for
      (None: itself only; the mug's yaw bins accept their neighbours).
    * ``extra_actions(origin, half_width)``: templates added to the generated set (the
      ring of pokes that finds a handle at any yaw); ``clear_of_all_models``: start poses
      are backed off from every model, not only ``clearance_model``.
    * ``nbt_reading``: the information NBT scores by default on this task (see
      :class:`baselines.agents.nbt.NBTAgent`): ``"update"`` (what the env's update delivers,
      sampled: :class:`nbt_envs.model.sampled.SampledInformationGain`), ``"contact"`` (the stop
      alone) or ``"whole"`` (the stop and the tactile reading's class; both exact,
      :class:`nbt_envs.model.information.InformationGain`). ``exact_reading``: the exact one
      (``"contact"`` or ``"whole"``) for the agents that score many touches and cannot
      sample each (continuous NBT): the one whose promise the update keeps best on
      this task (``nbt-bench diagnose calibration``).
    """

    name: str
    env_id: str
    scenes: tuple
    labels: tuple
    half_width: tuple
    table: bool
    approach: tuple | None
    paper_actions: Callable
    parameter: ModelParameter | None = None
    generator_model: int = 0
    clearance_model: int = 0
    reference_model: int | None = None
    benchmark: bool = False
    probes: tuple = ((0.0, 0.0, -1.0),)
    train_steps: int = 100_000
    train_steps_longer: tuple = ()
    top: tuple = (0.0, 0.0, 0.0)
    top_roll: float = 0.0
    diffusion: tuple = (0.0, 0.0, 0.0)
    entry_point: str | None = None
    model_prior: tuple | None = None
    accepts: tuple | None = None
    extra_actions: Callable | None = None
    clear_of_all_models: bool = False
    nbt_reading: str = "update"
    exact_reading: str = "contact"

    def __post_init__(self):
        if self.nbt_reading not in READINGS:
            raise ValueError(f"nbt_reading must be one of {READINGS}, got {self.nbt_reading!r}")
        if self.exact_reading not in EXACT_READINGS:
            raise ValueError(f"exact_reading must be one of {EXACT_READINGS}, got "
                             f"{self.exact_reading!r}")
        n = len(self.scenes)
        if n < 1 or len(self.labels) != n:
            raise ValueError(f"task {self.name!r}: scenes and labels must have the same "
                             f"length >= 1, got {n} and {len(self.labels)}")
        if len(self.half_width) != 3 or not all(h > 0 for h in self.half_width):
            raise ValueError(f"task {self.name!r}: half_width must be 3 positive numbers (m), "
                             f"got {self.half_width!r}")
        for key in ("generator_model", "clearance_model"):
            if not 0 <= getattr(self, key) < n:
                raise ValueError(f"task {self.name!r}: {key} must be in [0, {n - 1}]")
        if self.reference_model is None:
            object.__setattr__(self, "reference_model", n // 2)
        if self.parameter is not None and len(self.parameter.values) != n:
            raise ValueError(f"task {self.name!r}: parameter needs one value per model")
        if self.model_prior is not None and (len(self.model_prior) != n
                                             or min(self.model_prior) < 0
                                             or not sum(self.model_prior) > 0):
            raise ValueError(f"task {self.name!r}: model_prior needs {n} non-negative "
                             "numbers, not all zero")
        if self.accepts is not None and (len(self.accepts) != n or any(
                m not in row or not all(0 <= k < n for k in row)
                for m, row in enumerate(self.accepts))):
            raise ValueError(f"task {self.name!r}: accepts needs, per model, the model "
                             f"indices (0..{n - 1}) it counts as right for, itself among them")

    @property
    def id(self) -> str:
        """The Gymnasium id, ``nbt_envs/<env_id>``."""
        return f"{NAMESPACE}/{self.env_id}"

    @property
    def n_models(self) -> int:
        return len(self.scenes)

    def accept_matrix(self):
        """(models, models) bool: row m marks the true models for which reporting m is
        right (:attr:`accepts`; the identity without it)."""
        import numpy as np

        n = self.n_models
        A = np.eye(n, dtype=bool)
        if self.accepts is not None:
            for m, row in enumerate(self.accepts):
                A[m, list(row)] = True
        return A

    def estimated_model(self, pm) -> int:
        """The model an episode reports for model probabilities ``pm``: the one whose
        :attr:`accepts` hold the most mass (the most likely model, without ``accepts``)."""
        import numpy as np

        return int(np.argmax(self.accept_matrix().astype(float) @ np.asarray(pm)))

    def model_confidence(self, pm) -> float:
        """The probability that the reported model is right: with a ``parameter``, that it
        lies within its tolerance of its posterior mean (the estimate reported); else the
        mass :meth:`estimated_model` accepts (:meth:`model_confidences` of one row)."""
        import numpy as np

        return float(self.model_confidences(np.asarray(pm, dtype=float)[None])[0])

    def model_confidences(self, PM):
        """:meth:`model_confidence` of every row of ``PM`` (..., models) at once (the
        planner's look-ahead scores many posteriors)."""
        import numpy as np

        PM = np.asarray(PM, dtype=float)
        if self.parameter is not None:
            v = 1000 * np.asarray(self.parameter.values, dtype=float)
            near = np.abs(v - (PM @ v)[..., None]) <= self.parameter.tolerance_mm + 1e-9
            return np.where(near, PM, 0.0).sum(axis=-1)
        return (PM @ self.accept_matrix().astype(float).T).max(axis=-1)

    def identified(self, pm, truth: int) -> bool:
        """Whether model probabilities ``pm`` identify the true model ``truth`` by the
        task's rule: with a ``parameter``, its posterior mean within ``tolerance_mm`` of the
        truth's value; else :meth:`model_correct` of the :meth:`estimated_model`."""
        import numpy as np

        if self.parameter is None:
            return self.model_correct(self.estimated_model(pm), truth)
        values = np.array(self.parameter.values)
        error_mm = float(1000 * abs(float(np.asarray(pm) @ values) - values[truth]))
        return error_mm <= self.parameter.tolerance_mm

    def model_correct(self, estimate: int, truth: int) -> bool:
        """Whether reporting model ``estimate`` is right when the truth is ``truth``."""
        return bool(self.accept_matrix()[estimate, truth])

    def steps_for(self, algo: str) -> int:
        """The training steps of the shipped ``algo`` comparator on this task."""
        return dict(self.train_steps_longer).get(algo, self.train_steps)

    def scene_files(self) -> list[str]:
        """The task's MJCF files outside the package (user scenes given by path)."""
        return sorted({str(s) for s, _ in self.scenes
                       if isinstance(s, Path) or str(s).endswith(".xml")})

    def fingerprint_fields(self) -> tuple:
        """The spec's data that the inference tables depend on."""
        return (self.name, tuple((str(s), r) for s, r in self.scenes), self.half_width,
                self.table, self.approach, self.generator_model, self.clearance_model,
                self.reference_model, self.clear_of_all_models)


_TASKS: dict[str, TaskSpec] = {}


def register(spec: TaskSpec) -> TaskSpec:
    """Add ``spec`` to the registry and register its Gymnasium id (idempotent for the
    same spec; a different spec under a registered name or id is an error)."""
    from gymnasium.envs.registration import register as gym_register
    from gymnasium.envs.registration import registry

    if not isinstance(spec, TaskSpec):
        raise ValueError(f"spec must be a TaskSpec, got {type(spec).__name__}")
    known = _TASKS.get(spec.name)
    if known is not None and known != spec:
        raise ValueError(f"a different task is already registered as {spec.name!r}")
    clash = [t.name for t in _TASKS.values() if t.env_id == spec.env_id and t.name != spec.name]
    if clash:
        raise ValueError(f"env id {spec.id!r} is taken by task {clash[0]!r}")
    _TASKS[spec.name] = spec
    if spec.id not in registry:
        if spec.entry_point is None:
            gym_register(id=spec.id, entry_point="nbt_envs.envs.base:TouchEnv",
                         kwargs={"task": spec.name})
        else:
            gym_register(id=spec.id, entry_point=spec.entry_point)
    return spec


def tasks() -> tuple[TaskSpec, ...]:
    """Every registered task, in registration order."""
    return tuple(_TASKS.values())


def benchmark_tasks() -> tuple[TaskSpec, ...]:
    """The tasks ``nbt-bench compare`` runs."""
    return tuple(t for t in _TASKS.values() if t.benchmark)


def get(name: str) -> TaskSpec:
    """The task registered as ``name``, by its name (``door_handle``) or its id
    (``DoorHandle-v0`` or ``nbt_envs/DoorHandle-v0``)."""
    if isinstance(name, str):
        short = name.split("/", 1)[1] if name.startswith(f"{NAMESPACE}/") else name
        for t in _TASKS.values():
            if short in (t.name, t.env_id):
                return t
    raise ValueError(f"unknown task {name!r}: choose from "
                     f"{', '.join(t.env_id for t in _TASKS.values())}")


def env_ids() -> tuple[str, ...]:
    """The Gymnasium ids of every registered task."""
    return tuple(t.id for t in _TASKS.values())
