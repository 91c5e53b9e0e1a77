"""The hand's drive in a simulation: its ids and addresses in a compiled scene, read once,
and the ``MjData`` slices it writes (servo targets) and reads (touch, wrist, taxels).
:mod:`nbt_envs.sim.touch` drives it along a touch.
"""

from __future__ import annotations

import mujoco
import numpy as np

from nbt_envs.world.hand import OPENING_RANGE, SURFACE_GEOMS, SURFACES, TAXEL_PADS, TAXEL_SHAPE

_JOINTS = ("hand_x", "hand_y", "hand_z", "finger_left", "finger_right")


class Hand:
    """Addresses of the hand in a compiled scene, and its drive.

    The palm origin's world position is ``home + q[0:3]``; its orientation is
    ``model.body_quat[palm]`` (the carriage does not rotate). Each finger sits
    at ``opening / 2`` from the palm's centre plane.
    """

    def __init__(self, model: mujoco.MjModel):
        def ident(kind, name):
            i = mujoco.mj_name2id(model, kind, name)
            if i < 0:
                raise ValueError(f"the model has no {kind.name[6:].lower()} {name!r}: "
                                 "is xml/hand.xml included?")
            return i

        B, J, S, G, A, X = (mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_JOINT,
                            mujoco.mjtObj.mjOBJ_SENSOR, mujoco.mjtObj.mjOBJ_GEOM,
                            mujoco.mjtObj.mjOBJ_ACTUATOR, mujoco.mjtObj.mjOBJ_SITE)
        self.model = model
        self.carriage = ident(B, "hand")
        self.palm = ident(B, "palm")
        self.home = model.body_pos[self.carriage].copy()
        joints = [ident(J, n) for n in _JOINTS]
        self.qpos_adr = np.array([model.jnt_qposadr[j] for j in joints])
        self.dof_adr = np.array([model.jnt_dofadr[j] for j in joints])
        servo = [ident(A, n) for n in _JOINTS]
        feed = [ident(A, n) for n in ("hand_vx", "hand_vy", "hand_vz",
                                      "finger_vleft", "finger_vright")]
        self.servo = np.array(servo)
        self.feed = np.array(feed)
        self.act_adr = np.array([model.actuator_actadr[a] for a in servo])
        if np.any(self.act_adr < 0):
            raise ValueError("hand servos must be integrated-velocity actuators")
        touch = [ident(S, n) for n in SURFACES]
        adr = model.sensor_adr[touch]
        if not np.array_equal(adr, np.arange(adr[0], adr[0] + len(SURFACES))):
            raise ValueError("the hand's touch sensors must be contiguous in sensordata")
        self.touch = slice(int(adr[0]), int(adr[0]) + len(SURFACES))
        f, t = ident(S, "wrist_force"), ident(S, "wrist_torque")
        self.wrist_force = slice(int(model.sensor_adr[f]), int(model.sensor_adr[f]) + 3)
        self.wrist_torque = slice(int(model.sensor_adr[t]), int(model.sensor_adr[t]) + 3)
        ntax = TAXEL_SHAPE[0] * TAXEL_SHAPE[1]
        self.taxels = []
        for pad in TAXEL_PADS:
            s = ident(S, f"{pad}_taxels")
            if model.sensor_dim[s] != ntax:
                raise ValueError(f"taxel pad {pad!r} has {model.sensor_dim[s]} values, "
                                 f"expected {ntax}")
            self.taxels.append(slice(int(model.sensor_adr[s]), int(model.sensor_adr[s]) + ntax))
        self.surface_sites = np.array([ident(X, f"{n}_touch") for n in SURFACES])
        self.surface_bodies = model.site_bodyid[self.surface_sites]
        self.surface_geoms = np.array([ident(G, n) for n in SURFACE_GEOMS])
        bodies = {self.carriage, self.palm, *self.surface_bodies.tolist()}
        self.geoms = np.array([g for g in range(model.ngeom) if model.geom_bodyid[g] in bodies])
        self.is_hand_geom = np.zeros(model.ngeom, dtype=bool)
        self.is_hand_geom[self.geoms] = True

    def place(self, data: mujoco.MjData, position, quat, opening: float,
              velocity=(0.0, 0.0, 0.0), opening_rate: float = 0.0) -> None:
        """Teleport the hand: palm origin at ``position`` (world, m) with orientation
        ``quat``, fingers at ``opening`` (m), moving at ``velocity`` (m/s) and
        ``opening_rate`` (m/s), servo targets on the spot. Call ``mj_forward`` after."""
        self.model.body_quat[self.palm] = quat
        q = np.empty(5)
        q[:3] = np.asarray(position) - self.home
        q[3:] = 0.5 * opening
        data.qpos[self.qpos_adr] = q
        data.act[self.act_adr] = q
        self.command(data, velocity, opening_rate)
        data.qvel[self.dof_adr] = data.ctrl[self.servo]
        data.qacc_warmstart[self.dof_adr] = 0.0

    def command(self, data: mujoco.MjData, velocity, opening_rate: float) -> None:
        """Set the velocity of the servo targets (and of the feed-forward)."""
        v = np.empty(5)
        v[:3] = velocity
        v[3:] = 0.5 * opening_rate
        data.ctrl[self.servo] = v
        data.ctrl[self.feed] = v

    def park(self, data: mujoco.MjData) -> None:
        """Move the hand back to its home pose, fingers open, at rest."""
        self.place(data, self.home, (1.0, 0.0, 0.0, 0.0), OPENING_RANGE[1])

    def palm_pose(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """World position and orientation (w, x, y, z) of the palm frame."""
        return data.xpos[self.palm].copy(), data.xquat[self.palm].copy()
