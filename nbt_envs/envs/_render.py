"""``render()`` of the touch tasks: the scene from its ``viewer`` camera, with the most
likely belief cells drawn in."""

from __future__ import annotations

import mujoco
import numpy as np

RENDER_SIZE = (360, 480)
"""Height and width (pixels) of a frame."""
RENDER_CELLS = 400
"""The most likely belief cells drawn into a frame."""


class SceneRenderer:
    """A ``mujoco.Renderer`` for whichever scene the episode uses: rebuilt whenever the
    scene's model changes (another radius, the cup after the mug), never drawing a model
    with another's data."""

    def __init__(self):
        self._renderer = None
        self._model = None

    def frame(self, scene, belief, origin: np.ndarray, points: np.ndarray) -> np.ndarray:
        """An RGB frame (height, width, 3) of ``scene`` with ``belief``'s most likely cells
        (offsets ``points`` from ``origin``) as spheres, red for the most likely."""
        if self._model is not scene.model:
            self.close()
            self._renderer = mujoco.Renderer(scene.model, *RENDER_SIZE)
            self._model = scene.model
        r = self._renderer
        r.update_scene(scene.data, camera="viewer")
        p = belief.position_marginal().ravel()
        top = np.argsort(p)[::-1][:RENDER_CELLS]
        top = top[p[top] > 0]
        scn = r.scene
        peak = float(p[top[0]]) if len(top) else 1.0
        for c in top:
            if scn.ngeom >= scn.maxgeom:
                break
            w = float(p[c]) / peak
            mujoco.mjv_initGeom(scn.geoms[scn.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE,
                                np.array([0.002, 0, 0]), origin + points[c], np.eye(3).ravel(),
                                np.array([w, 0.2, 1.0 - w, 0.8], dtype=np.float32))
            scn.ngeom += 1
        return r.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
        self._renderer = None
        self._model = None
