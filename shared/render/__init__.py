"""Synthetic RGB-D frames with exact labels: scene model, sampler, renderer protocol and its pyrender
adapter, sensor model.

See docs/rendering.md.
"""

import os

# PyOpenGL picks its platform when first imported (pyrender imports it): EGL renders headless,
# on CPU (Mesa llvmpipe) and GPU alike. Set here, before any submodule imports pyrender.
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")

from fsnet.shared.render.contact_sheet import contact_sheet, draw_frame  # noqa: E402
from fsnet.shared.render.depth_noise import DepthNoiseConfig, apply_depth_noise  # noqa: E402
from fsnet.shared.render.frames import FrameRenderer, RenderedView  # noqa: E402
from fsnet.shared.render.intrinsics import check_render_intrinsics, scaled_intrinsics  # noqa: E402
from fsnet.shared.render.pyrender_backend import PyrenderBackend  # noqa: E402
from fsnet.shared.render.renderer import Renderer, RenderPasses, Silhouette  # noqa: E402
from fsnet.shared.render.sampler import NothingFitsError, SceneConfig, SceneSampler, ShapePicker  # noqa: E402
from fsnet.shared.render.scene import (  # noqa: E402
    Camera,
    Distractor,
    Light,
    Material,
    PlacedObject,
    Scene,
    Table,
    View,
)
from fsnet.shared.render.seeds import FrameSeeds  # noqa: E402
from fsnet.shared.render.stream import StreamReport, stream_frames  # noqa: E402

__all__ = [
    "Camera", "DepthNoiseConfig", "Distractor", "FrameRenderer", "FrameSeeds", "Light", "Material",
    "NothingFitsError", "PlacedObject", "PyrenderBackend", "RenderPasses", "RenderedView", "Renderer", "Scene",
    "SceneConfig", "SceneSampler", "ShapePicker", "Silhouette", "StreamReport", "Table", "View",
    "apply_depth_noise", "check_render_intrinsics", "contact_sheet", "draw_frame", "scaled_intrinsics",
    "stream_frames",
]
