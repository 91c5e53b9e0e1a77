"""Build the task scenes (MjModel) from MJCF, and move their objects.

A scene is a shipped name (``nbt_envs/xml/<name>.xml``) or the path of an MJCF file of
the user's, which may ``<include>`` the package's ``hand.xml`` and ``common/*.xml`` by
those names. A scene may have one continuous parameter set at build time (the
screwdriver's handle radius, the mug's handle yaw), registered by its task with
:func:`register_scene_parameter`: the code that edits the MJCF lives with the task.

Composition uses MuJoCo's native ``mujoco.MjSpec``, not ``dm_control.mjcf``: both
compose these files (``<include>`` of the hand and of ``common/``), but a screwdriver
radius variant takes ~7 ms with ``MjSpec.copy()`` + ``compile()`` against ~26 ms with
``mjcf`` (edit, ``to_xml_string``, recompile) on the reference machine, and ``MjSpec``
handles the ``touch_grid`` plugin natively. ``nbt-bench bench scenes`` measures both
(the ``mjcf`` column needs ``pip install dm-control``, which the package does not use).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import mujoco
import numpy as np

SCENES: tuple[str, ...] = ("door_handle", "screwdriver", "mug", "cup")
"""Names of the shipped scenes (files ``nbt_envs/xml/<name>.xml``)."""

SETTLE_TIME = 0.3
"""Simulated seconds a free object rests on the table when a scene is built."""


def xml_dir() -> Path:
    """Directory of the shipped MJCF files (inside the installed package)."""
    return Path(str(resources.files("nbt_envs") / "xml"))


def scene_path(name) -> Path:
    """Path of the MJCF file of scene ``name`` (a shipped name, or a path to an existing
    ``.xml`` file); ``ValueError`` for an unknown name."""
    if isinstance(name, Path) or (isinstance(name, str) and name.endswith(".xml")):
        return Path(name)
    if not isinstance(name, str) or name not in SCENES:
        raise ValueError(f"scene name {name!r} is unknown; allowed: {', '.join(SCENES)}, "
                         "or the path of an MJCF file")
    return xml_dir() / f"{name}.xml"


def scene_label(name) -> str:
    """A short name of a scene: its shipped name, or its file's stem."""
    return Path(name).stem if isinstance(name, Path) or str(name).endswith(".xml") else name


@functools.lru_cache(maxsize=1)
def _package_includes() -> dict[str, bytes]:
    # The package's shared MJCF, for user scenes that include it by name.
    root = xml_dir()
    files = [root / "hand.xml", *sorted((root / "common").glob("*.xml"))]
    return {str(f.relative_to(root)): f.read_bytes() for f in files}


def load_spec(path: str | Path) -> mujoco.MjSpec:
    """Parse an MJCF file into an ``MjSpec``; errors name the file.

    The hand's contacts are made explicit (:func:`explicit_hand_contacts`). Raises
    ``ValueError`` for a missing file, and re-raises MuJoCo's parse error as
    ``ValueError`` with the file name in front.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"MJCF file {str(path)!r} does not exist")
    try:
        if path.resolve().parent == xml_dir().resolve():
            spec = mujoco.MjSpec.from_file(str(path))
        else:
            spec = mujoco.MjSpec.from_file(str(path), include=_package_includes())
    except ValueError as err:  # MuJoCo reports XML errors as ValueError
        raise ValueError(f"{path}: {err}") from err
    explicit_hand_contacts(spec)
    return spec


HAND_BODY = "hand"
"""The root body of the hand (``xml/hand.xml``): its subtree is the hand."""

HAND_SOLREF_WEIGHT = 100.0
"""Weight of the hand's ``solref`` / ``solimp`` against the touched geom's (1) in a hand
contact: the hand's stiff contact (solref 4 ms) dominates, keeping penetration well below
a millimetre. (MuJoCo 4.0's geom ``solmix="100"`` on the hand, which 4.1 removed.)"""


def _hand_subtree(spec: mujoco.MjSpec) -> set[str]:
    # The names of the hand's bodies (those of xml/hand.xml are all named).
    root = spec.body(HAND_BODY)
    if root is None:
        return set()
    names, stack = set(), [root]
    while stack:
        b = stack.pop()
        if not b.name:
            raise ValueError(f"every body of the hand (body {HAND_BODY!r}) must be named")
        names.add(b.name)
        stack.extend(b.bodies)
    return names


def explicit_hand_contacts(spec: mujoco.MjSpec) -> int:
    """Make every contact of the hand an explicit ``<pair>`` with its parameters spelled
    out, so that the contact is the same on every MuJoCo 4.x (no mixing rule decides it).

    For each collision geom of the hand (the subtree of body ``hand``) and each geom
    elsewhere that the contype/conaffinity filter lets it touch, a pair is added with:
    ``condim`` the larger of the two (the higher ``priority``'s where they differ);
    ``friction`` elementwise the larger (sliding, torsional, rolling; the higher
    priority's where they differ); ``solref`` and ``solimp`` the hand's and the geom's
    averaged with weights :data:`HAND_SOLREF_WEIGHT` : 1; ``margin`` and ``gap`` the
    larger. These are the values MuJoCo 4.0 gave these contacts by its mixing rule
    (tested against contacts it simulated). The hand's geoms then collide through
    the pairs only (contype = conaffinity = 0). Unnamed geoms the pairs need are named
    ``nbt_geom_<n>``. Returns the number of pairs added; a spec without a hand, or whose
    hand already collides through pairs, is left as it is (0).
    """
    hand = _hand_subtree(spec)
    if not hand:
        return 0
    geoms = list(spec.geoms)
    mine = [g for g in geoms if g.parent.name in hand and (g.contype or g.conaffinity)]
    others = [g for g in geoms if g.parent.name not in hand]
    touching = [(h, o) for h in mine for o in others
                if (h.contype & o.conaffinity) or (o.contype & h.conaffinity)]
    needed = {id(g) for pair in touching for g in pair}
    for n, g in enumerate(geoms):
        if not g.name and id(g) in needed:
            g.name = f"nbt_geom_{n}"
    pairs = 0
    w = HAND_SOLREF_WEIGHT
    for h, o in touching:
        if h.priority != o.priority:
            top = h if h.priority > o.priority else o
            condim, fr = top.condim, np.array(top.friction)
        else:
            condim = max(h.condim, o.condim)
            fr = np.maximum(h.friction, o.friction)
        spec.add_pair(
            geomname1=h.name, geomname2=o.name, condim=int(condim),
            friction=[fr[0], fr[0], fr[1], fr[2], fr[2]],
            solref=(w * np.array(h.solref) + np.array(o.solref)) / (w + 1),
            solimp=(w * np.array(h.solimp) + np.array(o.solimp)) / (w + 1),
            margin=max(h.margin, o.margin), gap=max(h.gap, o.gap))
        pairs += 1
    for h in mine:
        h.contype = 0
        h.conaffinity = 0
    return pairs


def compile_spec(spec: mujoco.MjSpec, path: str | Path) -> mujoco.MjModel:
    """Compile ``spec``; a MuJoCo compile error is re-raised naming ``path``."""
    try:
        return spec.compile()
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err


def load_model(path: str | Path) -> mujoco.MjModel:
    """Load any MJCF file as an ``MjModel`` (errors name the file)."""
    return compile_spec(load_spec(path), path)


@dataclass(frozen=True)
class SceneParameter:
    """A continuous parameter of a scene, set when the scene is built: ``name`` (the
    keyword, e.g. ``radius``), its allowed ``range`` (inclusive), the ``nominal`` value
    of the MJCF as written, and ``apply(spec, value)``, which edits the ``MjSpec``."""

    name: str
    range: tuple[float, float]
    nominal: float
    apply: Callable[[mujoco.MjSpec, float], None]

    def check(self, value) -> float:
        """``value`` as a float, or a ``ValueError`` naming the parameter and its range."""
        lo, hi = self.range
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{self.name} must be a number in [{lo}, {hi}], got "
                             f"{value!r}") from None
        if not (lo <= v <= hi):  # also rejects NaN
            raise ValueError(f"{self.name} must be in [{lo}, {hi}], got {value!r}")
        return v


_PARAMETERS: dict[str, SceneParameter] = {}


def register_scene_parameter(scene: str, parameter: SceneParameter) -> None:
    """Give scene ``scene`` its build-time parameter (called by the scene's task module)."""
    if not isinstance(parameter, SceneParameter):
        raise ValueError(f"parameter must be a SceneParameter, got {type(parameter).__name__}")
    _PARAMETERS[scene_label(scene)] = parameter


def scene_parameter(name) -> SceneParameter | None:
    """The build-time parameter of scene ``name``, if it has one."""
    return _PARAMETERS.get(scene_label(name))


_BASE_SPECS: dict[str, mujoco.MjSpec] = {}


def _base_spec(name) -> mujoco.MjSpec:
    # Parse each file once per process; variants are cheap copies.
    path = scene_path(name)
    key = str(path)
    if key not in _BASE_SPECS:
        _BASE_SPECS[key] = load_spec(path)
    return _BASE_SPECS[key]


def build_spec(name, value: float | None = None) -> mujoco.MjSpec:
    """The ``MjSpec`` of scene ``name`` with its build-time parameter (the screwdriver's
    handle radius, the mug's handle yaw) set to ``value``, if given."""
    spec = _base_spec(name).copy()
    param = scene_parameter(name)
    if param is not None:
        v = param.nominal if value is None else param.check(value)
        param.apply(spec, v)
    elif value is not None:
        having = ", ".join(sorted(_PARAMETERS)) or "none"
        raise ValueError(f"scene {scene_label(name)!r} has no build-time parameter, got "
                         f"{value!r} (the scenes with one: {having})")
    return spec


def build_model(name, value: float | None = None) -> mujoco.MjModel:
    """Compile scene ``name`` (see :func:`build_spec`)."""
    return compile_spec(build_spec(name, value), scene_path(name))


@dataclass
class Scene:
    """A compiled task scene with its ``MjData`` and the handles to move the object.

    The object is the body named ``object``. Fixed objects (the door) are mocap
    bodies; free objects (mug, cup, screwdriver) rest on the mocap ``table`` and
    move with it. :meth:`set_object_offset` places the object (and table) at
    ``nominal + offset``, the hidden state of the tasks.
    """

    name: str
    model: mujoco.MjModel
    data: mujoco.MjData
    value: float | None = None        # the scene parameter's value, if it has one
    object_body: int = field(init=False)
    free_object: bool = field(init=False)
    _qpos_adr: int = field(init=False, default=-1)
    _dof_adr: int = field(init=False, default=-1)
    _mocap_object: int = field(init=False, default=-1)
    _mocap_table: int = field(init=False, default=-1)
    _rest_qpos: np.ndarray = field(init=False, repr=False)
    _table_nominal: np.ndarray | None = field(init=False, default=None, repr=False)
    _object_nominal: np.ndarray = field(init=False, repr=False)

    @classmethod
    def build(cls, name, value: float | None = None) -> "Scene":
        """Build scene ``name`` (with its parameter at ``value``, if it has one), object
        at rest."""
        model = build_model(name, value)
        param = scene_parameter(name)
        if param is not None and value is None:
            value = param.nominal
        return cls(name=scene_label(name), model=model, data=mujoco.MjData(model),
                   value=value)

    def __post_init__(self) -> None:
        m = self.model
        self.object_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
        if self.object_body < 0:
            raise ValueError(f"scene {self.name!r} has no body named 'object'")
        jnt = m.body_jntadr[self.object_body]
        self.free_object = bool(m.body_jntnum[self.object_body] == 1
                                and m.jnt_type[jnt] == mujoco.mjtJoint.mjJNT_FREE)
        table = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "table")
        if table >= 0:
            self._mocap_table = int(m.body_mocapid[table])
            self._table_nominal = m.body_pos[table].copy()
        if self.free_object:
            self._qpos_adr = int(m.jnt_qposadr[jnt])
            self._dof_adr = int(m.jnt_dofadr[jnt])
            self._settle()
            self._object_nominal = self._rest_qpos[:3].copy()
        else:
            self._mocap_object = int(m.body_mocapid[self.object_body])
            if self._mocap_object < 0:
                raise ValueError(f"scene {self.name!r}: 'object' must be a free or a mocap body")
            self._object_nominal = m.body_pos[self.object_body].copy()
            mujoco.mj_forward(m, self.data)

    def _settle(self) -> None:
        # Let the free object find its resting contact once; later placements
        # translate this resting state (the table is flat, so it stays at rest).
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        mujoco.mj_step(m, d, nstep=max(1, round(SETTLE_TIME / m.opt.timestep)))
        self._rest_qpos = d.qpos[self._qpos_adr:self._qpos_adr + 7].copy()
        mujoco.mj_resetData(m, d)
        self.set_object_offset(np.zeros(3))

    @property
    def nominal_position(self) -> np.ndarray:
        """World position of the object origin at zero offset (m)."""
        return self._object_nominal.copy()

    def set_object_offset(self, offset) -> None:
        """Place the object (and its table) at ``nominal_position + offset`` (m), at rest."""
        try:
            off = np.asarray(offset, dtype=float)
        except (TypeError, ValueError):
            off = np.full(1, np.nan)
        if off.shape != (3,) or not np.all(np.isfinite(off)):
            raise ValueError(f"offset must be 3 finite numbers (m), got {offset!r}")
        m, d = self.model, self.data
        if self._mocap_table >= 0:
            d.mocap_pos[self._mocap_table] = self._table_nominal + off
        if self.free_object:
            q = self._rest_qpos.copy()
            q[:3] += off
            d.qpos[self._qpos_adr:self._qpos_adr + 7] = q
            d.qvel[self._dof_adr:self._dof_adr + 6] = 0.0
        else:
            d.mocap_pos[self._mocap_object] = self._object_nominal + off
        mujoco.mj_forward(m, d)

    def object_position(self) -> np.ndarray:
        """Current world position of the object origin (m)."""
        return self.data.xpos[self.object_body].copy()
