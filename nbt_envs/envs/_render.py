"""``render()`` of the touch tasks: the scene from a camera, with the belief drawn in as
a density.

The belief is drawn as the smallest set of grid cells that holds ``MASS`` (95%) of the
position marginal, each a translucent box of its cell's size coloured by its probability
density on viridis (a perceptually uniform map), dark for the least likely drawn cell,
yellow for the most likely. Where that set has more than ``MAX_BLOCKS`` cells (a broad
belief) the grid is pooled into blocks of f x f x f cells first (the smallest f that fits),
so a uniform prior shows as the box it fills, not as a few arbitrary cells. The boxes
are drawn in a pass of their own and blended over the scene (``OVERLAY`` opacity), so the
object does not hide them: the position of a cell is the object's reference point (its
nominal origin, offset), which sits inside the object. A colour strip at the frame's right
edge shows the map: bottom the least, top the most likely.
"""

from __future__ import annotations

import contextlib
import os
import threading

import mujoco
import numpy as np

RENDER_SIZE = (360, 480)
"""Default height and width (pixels) of a frame."""
MASS = 0.95
"""The share of the belief's mass the drawn cells hold."""
MAX_BLOCKS = 1500
"""The most boxes drawn into a frame (the grid is pooled beyond it)."""
STRIP = 12
"""Width (pixels) of the colour strip."""
OVERLAY = 0.7
"""Opacity of the belief's boxes over the scene."""
VIRIDIS = np.array([
    [0.2670, 0.0049, 0.3294], [0.2770, 0.0503, 0.3757], [0.2823, 0.0950, 0.4173],
    [0.2829, 0.1359, 0.4534], [0.2788, 0.1755, 0.4834], [0.2706, 0.2141, 0.5071],
    [0.2590, 0.2515, 0.5247], [0.2450, 0.2877, 0.5373], [0.2297, 0.3224, 0.5457],
    [0.2143, 0.3556, 0.5512], [0.1994, 0.3876, 0.5546], [0.1856, 0.4186, 0.5568],
    [0.1727, 0.4488, 0.5579], [0.1607, 0.4785, 0.5581], [0.1490, 0.5081, 0.5573],
    [0.1378, 0.5375, 0.5549], [0.1276, 0.5669, 0.5506], [0.1206, 0.5964, 0.5436],
    [0.1206, 0.6258, 0.5335], [0.1323, 0.6550, 0.5197], [0.1579, 0.6838, 0.5017],
    [0.1966, 0.7118, 0.4792], [0.2461, 0.7389, 0.4520], [0.3041, 0.7647, 0.4199],
    [0.3692, 0.7889, 0.3829], [0.4401, 0.8111, 0.3410], [0.5160, 0.8312, 0.2943],
    [0.5958, 0.8487, 0.2433], [0.6785, 0.8637, 0.1895], [0.7624, 0.8764, 0.1371],
    [0.8456, 0.8873, 0.0997], [0.9261, 0.8973, 0.1041], [0.9932, 0.9062, 0.1439]])
"""Viridis (matplotlib's perceptually uniform map) at 0, 1/32, ..., 1, interpolated
linearly between (within 0.015 of it everywhere, tested)."""


def viridis(w) -> np.ndarray:
    """RGB (..., 3) of viridis at ``w`` in [0, 1]."""
    w = np.clip(np.asarray(w, dtype=float), 0.0, 1.0) * (len(VIRIDIS) - 1)
    i = np.minimum(w.astype(int), len(VIRIDIS) - 2)
    t = (w - i)[..., None]
    return VIRIDIS[i] * (1 - t) + VIRIDIS[i + 1] * t


def _pool(p: np.ndarray, f: int) -> np.ndarray:
    n = np.array(p.shape)
    m = -(-n // f)
    pad = np.zeros(m * f)
    pad[:n[0], :n[1], :n[2]] = p
    return pad.reshape(m[0], f, m[1], f, m[2], f).sum(axis=(1, 3, 5))


def density_boxes(p: np.ndarray, axes, mass: float = MASS, max_blocks: int = MAX_BLOCKS):
    """The boxes that draw the position marginal ``p`` (nx, ny, nz) over the grid ``axes``
    (three arrays of cell centres, evenly spaced): ``(centres (n, 3), half_sizes (n, 3),
    weight (n,) in [0, 1], f)``: the fewest boxes (of f^3 pooled cells, f the smallest
    that keeps them within ``max_blocks``) that hold ``mass`` of the total, weight the
    box's density over the densest drawn one's."""
    total = float(p.sum())
    if not total > 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), 1
    spacing = np.array([a[1] - a[0] if len(a) > 1 else 1.0 for a in axes], dtype=float)
    f = 1
    while True:
        q = _pool(p, f)
        flat = q.ravel()
        order = np.argsort(flat, kind="stable")[::-1]
        cum = np.cumsum(flat[order])
        keep = order[:int(np.searchsorted(cum, mass * total * (1 - 1e-12))) + 1]
        keep = keep[flat[keep] > 0]
        if len(keep) <= max_blocks or f >= max(p.shape):
            break
        f += 1
    idx = np.array(np.unravel_index(keep, q.shape)).T          # (n, 3) block indices
    n = np.array(p.shape)
    lo = idx * f
    hi = np.minimum(lo + f, n)                                   # exclusive
    count = np.prod(hi - lo, axis=1)
    first = np.stack([np.asarray(axes[d])[lo[:, d]] for d in range(3)], axis=1)
    last = np.stack([np.asarray(axes[d])[hi[:, d] - 1] for d in range(3)], axis=1)
    centres = (first + last) / 2
    halves = (last - first + spacing) / 2
    density = flat[keep] / count
    return centres, halves, density / density.max(), f


def _release_context() -> None:
    # EGL: a context current in one thread cannot be made current in another; released
    # after every frame, it can be made current by whichever thread draws the next one.
    if os.environ.get("MUJOCO_GL", "").lower() != "egl":
        return
    try:
        import mujoco.egl as mj_egl
    except ImportError:
        return
    if mj_egl.EGL_DISPLAY is not None:
        egl = mj_egl.EGL
        egl.eglMakeCurrent(mj_egl.EGL_DISPLAY, egl.EGL_NO_SURFACE, egl.EGL_NO_SURFACE,
                           egl.EGL_NO_CONTEXT)


class SceneRenderer:
    """A ``mujoco.Renderer`` for whichever scene the episode uses: rebuilt whenever the
    scene's model or the frame size changes (another radius, the cup after the mug),
    never drawing a model with another's data."""

    def __init__(self, height: int = RENDER_SIZE[0], width: int = RENDER_SIZE[1],
                 camera: str | int = "viewer"):
        self.height, self.width, self.camera = int(height), int(width), camera
        self._renderer = None
        self._model = None
        self._empty = None
        self._lock = threading.Lock()

    def frame(self, scene, belief, origin: np.ndarray, axes=None) -> np.ndarray:
        """An RGB frame (height, width, 3) of ``scene`` with ``belief`` drawn as a density
        (:func:`density_boxes` over ``axes``, offsets from ``origin``) and its colour
        strip; ``belief`` None draws the scene alone. Any thread may ask, one at a time
        (the GL context is released after each frame)."""
        with self._lock:
            try:
                return self._frame(scene, belief, origin, axes)
            finally:
                with contextlib.suppress(Exception):
                    _release_context()

    def _frame(self, scene, belief, origin, axes) -> np.ndarray:
        if self._model is not scene.model:
            self.close()
            self._renderer = mujoco.Renderer(scene.model, self.height, self.width,
                                             max_geom=MAX_BLOCKS + 1000)
            self._model = scene.model
        r = self._renderer
        r.update_scene(scene.data, camera=self.camera)
        img = r.render().copy()
        if belief is None:
            return img
        # The belief in a pass of its own: the scene's geoms dropped (the lights stay),
        # rendered once empty and once with the boxes; the pixels that differ are the
        # boxes', blended over the scene.
        scn = r.scene
        scn.ngeom = 0
        cam = scn.camera[0]
        key = (np.concatenate([cam.pos, cam.forward, cam.up]).tobytes(),)
        if self._empty is None or self._empty[0] != key:
            self._empty = (key, r.render().copy())
        empty = self._empty[1]
        centres, halves, weight, _ = density_boxes(belief.position_marginal(),
                                                   axes if axes is not None else belief.axes)
        for c, h, col in zip(centres, halves, viridis(weight), strict=True):
            if scn.ngeom >= scn.maxgeom:
                break
            mujoco.mjv_initGeom(scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_BOX, h,
                                origin + c, np.eye(3).ravel(),
                                np.array([*col, 1.0], dtype=np.float32))
            scn.ngeom += 1
        boxes = r.render()
        hit = np.any(boxes != empty, axis=2)
        img[hit] = (OVERLAY * boxes[hit] + (1 - OVERLAY) * img[hit]).astype(np.uint8)
        strip = (viridis(np.linspace(1, 0, self.height))[:, None, :] * 255).astype(np.uint8)
        img[:, -STRIP:] = strip
        img[:, -STRIP - 1] = 0
        return img

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
        self._renderer = None
        self._model = None
        self._empty = None


class Frames:
    """What ``render()`` returns for ``env``'s render mode. ``rgb_array``: the frame now,
    (height, width, 3) uint8 from ``camera_name``, the belief drawn as a density.
    ``rgb_array_list``: the frames since the last call: at reset one, then per touch up to
    ``touch_frames`` of the hand moving and stopping (the belief before the touch) and one
    after the update (a masked no-op adds one), so a video shows the touches themselves.
    Rendering reads the scene and never changes it."""

    def __init__(self, env, width: int, height: int, camera_name: str, touch_frames: int):
        from nbt_envs._checks import check_int

        self.env = env
        self.width = check_int("width", width, 16, 4096)
        self.height = check_int("height", height, 16, 4096)
        self.touch_frames = check_int("touch_frames", touch_frames, 1, 1000)
        if not isinstance(camera_name, str) or not camera_name:
            raise ValueError(f"camera_name must be a camera's name, got {camera_name!r}")
        self.camera_name = camera_name
        self.renderer = SceneRenderer(self.height, self.width, camera_name)
        self.pending: list = []

    @property
    def listing(self) -> bool:
        return self.env.render_mode == "rgb_array_list"

    def frame(self) -> np.ndarray:
        e = self.env
        return self.renderer.frame(e._scene(e.true_model), e.belief, e.inference.origin,
                                   e.inference.axes)

    def start(self) -> None:
        """At reset."""
        self.pending = [self.frame()] if self.listing else []

    def add(self) -> None:
        """After a step."""
        if self.listing:
            self.pending.append(self.frame())

    def observer(self, action):
        """The touch's ``observer`` (None unless listing): a frame every few samples."""
        if not self.listing:
            return None
        every = max(1, (action.T - 1) // self.touch_frames)

        def observe(k):
            if k % every == 0:
                self.pending.append(self.frame())
        return observe

    def render(self):
        if self.listing:
            frames, self.pending = self.pending, []
            return frames
        return self.frame()

    def close(self) -> None:
        self.renderer.close()
