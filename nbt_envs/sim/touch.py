"""Touching actions (:class:`nbt_envs.world.actions.TouchAction`) executed in MuJoCo as
guarded moves.

:func:`execute_touch` drives the compliant hand along an action and stops at the first
step whose contact detector fires (a touch sensor above the force threshold, through
the noise model of :mod:`nbt_envs.model.sensing`), or at the end.

Between two samples of tau the hand's servo targets move at constant velocity inside
MuJoCo; the force is checked after every physics step (so a brief impact between two
samples is not missed) and the noisy detector is read once per sample. The hand thus
reaches the commanded pose of step k when step k is checked, which is what the
belief's contact prediction assumes.

Through free space the hand need not be stepped (``TouchConfig(physics="fast")``, the
default): while the hand tracks its command exactly (no force on it) and everything
else in the scene is at rest, a translation of the hand by less than the smallest
signed distance between its geoms and the scene's (``mj_geomDistance``) cannot make
a contact, so the hand is advanced there kinematically, to the state MuJoCo's own
integration reaches in free space (conservative advancement). The last
:attr:`TouchConfig.clearance` before anything, and the contact itself, are simulated
step by step as in ``physics="dynamic"``, the full simulation kept for reference. The
detector's noise is drawn for every sample passed (a phantom contact, alpha, stops the
move there), so the readings' distribution is the dynamic touch's.

The readings at the stop come from :mod:`nbt_envs.sim.readings` (:class:`TouchReading`,
re-exported here), the free space and the kinematic advance through it from
:mod:`nbt_envs.sim.free_space`.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass

import mujoco
import numpy as np

from nbt_envs.sim.drive import Hand
from nbt_envs.sim.free_space import FreeSpace, Glide
from nbt_envs.sim.readings import TouchReading, penetrating, read_touch, surface_contacts
from nbt_envs.world.actions import KINDS, TouchAction
from nbt_envs.world.scenes import Scene
from nbt_envs.world.sensors import SensorNoise

__all__ = ["KINDS", "PHYSICS", "TouchAction", "TouchConfig", "TouchReading", "Toucher",
           "execute_touch"]

PHYSICS: tuple[str, ...] = ("fast", "dynamic")
"""How a guarded move is simulated: ``fast`` advances the hand kinematically through free
space (conservative advancement) and steps the rest; ``dynamic`` steps all of it."""


@dataclass(frozen=True)
class TouchConfig:
    """How a guarded move is executed.

    ``force_threshold`` (N): a surface is in contact when its touch sensor reads
    more. ``speed`` (m/s): palm speed; ``finger_speed`` (m/s): rate of change of
    the opening. The physics timestep is the model's. The approach speed bounds what a
    touch does to a free object (the impulse of the hand's moving mass): at 0.05 m/s the
    screwdriver moves less than 1 mm in more than 99% of random touches (``nbt-bench
    diagnose motion``).

    ``physics``: ``"fast"`` or ``"dynamic"`` (:data:`PHYSICS`). ``clearance`` (m): with
    ``fast``, the distance from anything at which the kinematic advance hands over to
    the simulation; ``rest_speed`` (m/s or rad/s): the scene counts as at rest (nothing
    but the hand moves) while every other joint velocity is below it.
    """

    force_threshold: float = 0.05
    speed: float = 0.05
    finger_speed: float = 0.1
    physics: str = "fast"
    clearance: float = 0.0002
    rest_speed: float = 1e-6

    def __post_init__(self):
        for name in ("force_threshold", "speed", "finger_speed", "clearance", "rest_speed"):
            v = getattr(self, name)
            number = isinstance(v, (int, float)) and not isinstance(v, bool)
            if not number or not math.isfinite(v) or v <= 0:
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not isinstance(self.physics, str) or self.physics not in PHYSICS:
            raise ValueError(f"physics must be one of {', '.join(map(repr, PHYSICS))}, "
                             f"got {self.physics!r}")


class Toucher:
    """Executes touching actions in one :class:`~nbt_envs.world.scenes.Scene`.

    Holds what does not change between touches (hand addresses, the free space's geom
    pairs, the plans of the actions run).
    """

    def __init__(self, scene: Scene, config: TouchConfig | None = None):
        if not isinstance(scene, Scene):
            raise ValueError("scene must be an nbt_envs.world.scenes.Scene, "
                             f"got {type(scene).__name__}")
        if config is not None and not isinstance(config, TouchConfig):
            raise ValueError(f"config must be a TouchConfig, got {type(config).__name__}")
        self.scene = scene
        self.config = config or TouchConfig()
        self.hand = Hand(scene.model)
        self._plans: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
        self._space = FreeSpace(scene, self.hand, self.config.clearance)

    def sphere_bounds(self, moves: np.ndarray, now: int = 0) -> np.ndarray:
        """Per clearance pair, the step (from step ``now``) before which the bounding spheres
        of its geoms stay ``config.clearance`` apart, each hand geom moving by ``moves``
        (pairs x 3, m per step); ``-inf`` for a plane or height field (no sphere)
        (:meth:`nbt_envs.sim.free_space.FreeSpace.sphere_bounds`)."""
        return self._space.sphere_bounds(moves, now)

    def free_steps(self, moves: np.ndarray, horizon: int, known: np.ndarray | None = None,
                   now: int = 0) -> int:
        """How many steps (at most ``horizon``) the hand can move, each hand geom of the
        clearance pairs by ``moves`` (pairs x 3, m per step), from the current geom poses
        while staying ``config.clearance`` clear of everything it can touch; ``known``
        and ``now`` as in :meth:`nbt_envs.sim.free_space.FreeSpace.free_steps`."""
        return self._space.free_steps(moves, horizon, known, now)

    def clearance(self, distmax: float = 1.0) -> float:
        """The smallest signed distance (m) between the hand's geoms and the geoms they can
        touch, less the contact margin, at the scene's current geom poses; ``distmax`` if
        nothing is closer (``mj_geomDistance``, bounding spheres first)."""
        return self._space.distance(distmax)

    def surface_contacts(self):
        """MuJoCo's current hand-object contacts, sorted by sensing surface
        (:func:`nbt_envs.sim.readings.surface_contacts`): ``(surface, force, point,
        normal, geom)``."""
        return surface_contacts(self.scene, self.hand)

    def steps_per_segment(self, action: TouchAction) -> np.ndarray:
        """MuJoCo steps between consecutive action steps (>= 1 each)."""
        dt = self.scene.model.opt.timestep
        dist = np.linalg.norm(np.diff(action.positions, axis=0), axis=1)
        dopen = np.abs(np.diff(action.openings))
        duration = np.maximum(dist / self.config.speed, dopen / self.config.finger_speed)
        return np.maximum(1, np.ceil(duration / dt - 1e-9)).astype(int)

    def _plan(self, action: TouchAction):
        # What the move needs besides the state, computed once per action.
        plan = self._plans.get(action)
        if plan is None:
            dt = self.scene.model.opt.timestep
            nsub = self.steps_per_segment(action)
            vel = np.diff(action.positions, axis=0) / (nsub * dt)[:, None]
            orate = np.diff(action.openings) / (nsub * dt)
            # Where consecutive segments share a velocity the servo command stays
            # as it is: the targets integrate exactly (act += dt * ctrl), so they
            # arrive on each sample without re-anchoring.
            # (Equal up to rounding: a straight line sampled by linspace.)
            change = np.ones(len(nsub), dtype=bool)
            scale = max(float(np.abs(vel).max()), float(np.abs(orate).max()), 1e-12)
            change[1:] = (np.any(np.abs(vel[1:] - vel[:-1]) > 1e-9 * scale, axis=1)
                          | (np.abs(orate[1:] - orate[:-1]) > 1e-9 * scale))
            # The physics step at which each sample is reached.
            first = np.concatenate([[0], np.cumsum(nsub)])
            plan = (nsub.tolist(), vel, orate, change.tolist(), first)
            self._plans[action] = plan
        return plan

    def execute(self, action: TouchAction, noise: SensorNoise | None = None,
                rng: np.random.Generator | None = None, observer=None) -> TouchReading:
        """Run ``action`` as a guarded move and return the readings.

        ``noise`` defaults to noise-free; a noisy model needs ``rng`` (a
        ``numpy.random.Generator``: all randomness comes from it). ``observer(k)``, if
        given, is called at the start pose (k = 0) and after each sample k of the motion,
        with the scene's data live (for frames of the motion; it must not change it).
        """
        noise = self._checked(action, noise, rng, observer)
        nsub, vel, orate, change, first = self._plan(action)
        # One uniform draw per step for the detector (Eq. 9), drawn up front.
        u = rng.random(action.T).tolist() if noise.has_detector_noise else None
        blocked, fired = self._start(action, vel, orate, u, noise)
        if observer is not None:
            observer(0)
        glide = None if self.config.physics == "dynamic" else Glide(
            self._space, first, change, self.config.rest_speed)
        steps = 0
        k = 0
        last = action.T - 1
        while not fired and k < last:
            if change[k]:
                self._command(action, k, vel, orate, glide)
            if glide is not None and observer is None:
                # Through free space, several samples at once: up to the first sample
                # whose detector fires without contact (alpha), if one comes first.
                to = glide.samples(k, u, noise)
                if to > k:
                    steps += 1
                    k = to
                    fired = _detected(self._touching(), u, k, noise)
                    continue
            n = nsub[k]
            k += 1
            fired, taken = self._segment(k, n, glide, u, noise)
            steps += taken
            if glide is not None and not fired:
                glide.stepped(k)
            if observer is not None:
                observer(k)
        return read_touch(self.scene, self.hand, action, noise, rng,
                          self.config.force_threshold, stop_index=k, stopped=fired,
                          physics_steps=steps, start_blocked=blocked,
                          glided_steps=0 if glide is None else glide.glided)

    @staticmethod
    def _checked(action, noise, rng, observer) -> SensorNoise:
        """:meth:`execute`'s arguments checked; the noise model (noise-free for None)."""
        if observer is not None and not callable(observer):
            raise ValueError(f"observer must be callable or None, got {observer!r}")
        if not isinstance(action, TouchAction):
            raise ValueError(f"action must be a TouchAction, got {type(action).__name__}")
        noise = SensorNoise() if noise is None else noise
        if not isinstance(noise, SensorNoise):
            raise ValueError(f"noise must be a SensorNoise, got {type(noise).__name__}")
        if rng is None:
            if not noise.is_noise_free:
                raise ValueError("rng (a numpy.random.Generator) is required with sensor noise")
        elif not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        return noise

    def _start(self, action: TouchAction, vel, orate, u, noise: SensorNoise
               ) -> tuple[bool, bool]:
        """Put the hand at the start pose, moving along the first segment. Returns whether
        the start is blocked and whether the detector fired there."""
        m, d = self.scene.model, self.scene.data
        self.hand.place(d, action.positions[0], action.quat, action.openings[0], vel[0],
                        orate[0])
        mujoco.mj_forward(m, d)
        # A start pose that already penetrates something is a planning error: the
        # move never starts (stepping would fling what the hand was put into).
        blocked = penetrating(self.scene, self.hand)
        return blocked, blocked or _detected(self._touching(), u, 0, noise)

    def _command(self, action: TouchAction, k: int, vel, orate, glide: Glide | None) -> None:
        """Re-anchor the servo targets on sample ``k`` and command segment ``k``'s
        velocity."""
        d, hand = self.scene.data, self.hand
        d.act[hand.act_adr[:3]] = action.positions[k] - hand.home
        d.act[hand.act_adr[3:]] = 0.5 * action.openings[k]
        hand.command(d, vel[k], orate[k])
        if glide is not None:
            glide.anchor(k)

    def _segment(self, k: int, n: int, glide: Glide | None, u, noise: SensorNoise
                 ) -> tuple[bool, int]:
        """Run the ``n`` physics steps from sample ``k - 1`` to sample ``k`` (gliding into
        them as far as the clearance allows), stopping at a contact the detector sees.
        Returns whether the detector fired at ``k`` and the physics steps taken.

        The force is monitored at every physics step, so a brief impact (a hand grazing
        an edge bounces off it) is not missed between samples. The detector's noisy
        reading is drawn once per sample of tau: a contact seen during the segment is
        detected with probability 1 - beta and the move stops right there; a miss lets
        the segment run out.
        """
        m, d = self.scene.model, self.scene.data
        step = mujoco.mj_step
        contact = False
        done = 0
        steps = 0
        if glide is not None:
            jump = glide.within(k - 1, n)
            if jump:
                done = jump
                steps += 1
                contact = self._touching()
        while done < n and not contact:
            step(m, d)
            done += 1
            steps += 1
            if self._touching():
                contact = True
        fired = _detected(contact, u, k, noise)
        if contact and not fired and done < n:
            step(m, d, n - done)
            steps += n - done
        return fired, steps

    def _touching(self) -> bool:
        """Whether a touch sensor reads more than the force threshold."""
        d = self.scene.data
        return max(d.sensordata[self.hand.touch].tolist()) > self.config.force_threshold


def _detected(contact: bool, u, k: int, noise: SensorNoise) -> bool:
    """The detector's reading at sample ``k`` (Eq. 9, from the draw ``u[k]``), given the
    true ``contact``; the contact itself without detector noise (``u`` None)."""
    return contact if u is None else noise.detect(contact, u[k])


def execute_touch(scene: Scene, action: TouchAction, noise: SensorNoise | None = None,
                  rng: np.random.Generator | None = None,
                  config: TouchConfig | None = None) -> TouchReading:
    """Execute ``action`` in ``scene`` as a guarded move (see :class:`Toucher`)."""
    return Toucher(scene, config).execute(action, noise, rng)
