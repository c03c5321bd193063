"""pyrender's off-screen renderer, made exact: single-sample framebuffers and cropped read-back.

CONVENTIONS
- Everything here is pyrender/OpenGL-side: window coordinates have their origin at the
  bottom-left and pyrender samples pixel ``i`` at ``i + 0.5``. Images returned are flipped
  to row 0 = top, like pyrender's. The OpenCV conversion lives in shared/render/pyrender_backend.py.
- Depth images are z-depth in metres, float32, 0 where nothing was drawn.

Why a subclass of pyrender 0.1.45 (pinned ``<0.2``):
- pyrender draws into a 4x multisampled framebuffer. Its segmentation pass disables
  multisampling (ids at pixel centres) but its colour pass does not, and the depth it
  reads is blitted from the multisampled buffer with GL_NEAREST, i.e. one sample *off* the
  pixel centre. Depth and mask then disagree along every edge (6 of 716 pixels on a 30-px
  sphere here). With one sample per pixel, colour, depth and ids are all taken at the
  pixel centre.
- Its framebuffer is re-created whenever the viewport changes size. Object-alone renders
  use small viewports (the object's box), so the framebuffer here only grows.
- Segmentation renders need no depth, but pyrender reads and linearises a full float depth
  image for them too; here they read colour only.
- Its draw order sorts every mesh node by distance each pass, parked invisible ones
  included; here invisible nodes are skipped first. Only opaque materials are used, so the
  order does not matter with the depth test on.
"""

from __future__ import annotations

import numpy as np
import pyrender
from OpenGL import GL
from pyrender.constants import RenderFlags


class CentreSampledRenderer(pyrender.Renderer):
    """A pyrender ``Renderer`` with one sample per pixel and a framebuffer that only grows."""

    def __init__(self, viewport_width: int, viewport_height: int):
        super().__init__(viewport_width, viewport_height)
        self._capacity = (0, 0)

    def _configure_main_framebuffer(self) -> None:
        width, height = self.viewport_width, self.viewport_height
        if self._main_fb is not None and width <= self._capacity[0] and height <= self._capacity[1]:
            self._main_fb_dims = (width, height)
            return
        capacity = (max(width, self._capacity[0]), max(height, self._capacity[1]))
        self._delete_main_framebuffer()
        self._main_cb, self._main_db = GL.glGenRenderbuffers(2)
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self._main_cb)
        GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_RGBA8, *capacity)
        GL.glBindRenderbuffer(GL.GL_RENDERBUFFER, self._main_db)
        GL.glRenderbufferStorage(GL.GL_RENDERBUFFER, GL.GL_DEPTH_COMPONENT24, *capacity)
        self._main_fb = GL.glGenFramebuffers(1)
        GL.glBindFramebuffer(GL.GL_DRAW_FRAMEBUFFER, self._main_fb)
        GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_COLOR_ATTACHMENT0, GL.GL_RENDERBUFFER,
                                     self._main_cb)
        GL.glFramebufferRenderbuffer(GL.GL_DRAW_FRAMEBUFFER, GL.GL_DEPTH_ATTACHMENT, GL.GL_RENDERBUFFER,
                                     self._main_db)
        # pyrender draws into ``_main_fb_ms``; pointing it at the single-sample buffer is
        # what removes multisampling.
        self._main_fb_ms, self._main_cb_ms, self._main_db_ms = self._main_fb, self._main_cb, self._main_db
        self._capacity = capacity
        self._main_fb_dims = (width, height)

    def _delete_main_framebuffer(self) -> None:
        if self._main_fb is not None:
            GL.glDeleteFramebuffers(1, [self._main_fb])
            GL.glDeleteRenderbuffers(2, [self._main_cb, self._main_db])
        self._main_fb = self._main_cb = self._main_db = None
        self._main_fb_ms = self._main_cb_ms = self._main_db_ms = None
        self._main_fb_dims = (None, None)
        self._capacity = (0, 0)

    def _sorted_mesh_nodes(self, scene: pyrender.Scene) -> list[pyrender.Node]:
        return [node for node in scene.mesh_nodes if node.mesh.is_visible]

    def _read_main_framebuffer(self, scene: pyrender.Scene, flags: int
                               ) -> tuple[np.ndarray, np.ndarray | None] | np.ndarray:
        width, height = self._main_fb_dims
        GL.glBindFramebuffer(GL.GL_READ_FRAMEBUFFER, self._main_fb)
        # Crops have arbitrary widths: rows of 3-byte pixels are not 4-byte aligned.
        GL.glPixelStorei(GL.GL_PACK_ALIGNMENT, 1)
        depth = None
        if not flags & RenderFlags.SEG:
            camera = scene.main_camera_node.camera
            depth = _read_depth_m(width, height, camera.znear, camera.zfar)
            if flags & RenderFlags.DEPTH_ONLY:
                return depth
        raw = GL.glReadPixels(0, 0, width, height, GL.GL_RGB, GL.GL_UNSIGNED_BYTE)
        color = np.frombuffer(raw, dtype=np.uint8).reshape(height, width, 3)[::-1]
        return color, depth


def _read_depth_m(width: int, height: int, znear: float, zfar: float) -> np.ndarray:
    """Read the depth buffer as z-depth in metres (float32, 0 where the far plane was kept).

    Window depth ``d = (1/n - 1/z) / (1/n - 1/f)`` for a perspective projection, hence
    ``z = 1 / (1/n - d (1/n - 1/f))``. At 1 m with n = 0.05 m the 24-bit buffer resolves ~1 um.
    """
    raw = GL.glReadPixels(0, 0, width, height, GL.GL_DEPTH_COMPONENT, GL.GL_FLOAT)
    d = np.frombuffer(raw, dtype=np.float32).reshape(height, width)[::-1]
    inv_n = np.float32(1.0 / znear)
    span = np.float32(1.0 / znear - 1.0 / zfar)
    with np.errstate(divide="ignore"):
        z = np.float32(1.0) / (inv_n - d * span)
    z[d >= np.float32(1.0)] = 0.0
    return z


class CentreSampledOffscreenRenderer(pyrender.OffscreenRenderer):
    """``pyrender.OffscreenRenderer`` whose renderer is a :class:`CentreSampledRenderer`.

    Create one per process and keep it: re-creating EGL contexts leaks and eventually fails
    in long runs (pyrender#148, #223).
    """

    def _create(self) -> None:
        super()._create()
        self._renderer = CentreSampledRenderer(self.viewport_width, self.viewport_height)


__all__ = ["CentreSampledOffscreenRenderer", "CentreSampledRenderer"]
