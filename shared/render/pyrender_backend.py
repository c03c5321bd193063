"""The pyrender adapter, the one :class:`fsnet.shared.render.renderer.Renderer`: renders a backend-free
:class:`Scene` seen in a :class:`View`.

CONVENTIONS
- Input poses follow shared/render/scene.py (world +Z up, OpenCV camera). **This module is
  the one place where the OpenCV camera becomes pyrender's OpenGL camera**:
  ``T_world_from_cam_gl = T_world_from_cam_cv @ diag(1, -1, -1, 1)`` (flip y and z), and the
  principal point moves by half a pixel, ``cx_gl = cx + 0.5``, ``cy_gl = cy + 0.5``, because
  pyrender samples pixel i at i + 0.5 while our pixel centre is i (docs/conventions.md).
- Outputs are OpenCV images: row 0 at the top, pixel (u, v) sampled at its centre.

Back faces: pyrender's depth and segmentation passes always cull back faces. A closed,
consistently wound mesh never shows a back face, so it is uploaded as is (turned outward
if its volume is negative); any other mesh gets a reversed copy of every face, so that
both sides exist and culling cannot open holes.

GPU residency: one pyrender scene lives as long as the backend. pyrender deletes a mesh's
GL buffers as soon as it leaves the scene, so cached meshes stay in it, hidden, until the
LRU cache evicts them; each cached mesh keeps one node, plus extra nodes while several
instances of it are on the table.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pyrender
import trimesh
from pyrender.constants import RenderFlags

from fsnet.shared.render.gl_renderer import CentreSampledOffscreenRenderer
from fsnet.shared.render.regions import PixelRegion, canvas_region, object_region
from fsnet.shared.render.renderer import RenderPasses, Silhouette
from fsnet.shared.render.scene import Light, Material, PlacedObject, Scene, View

#: Clipping planes of the GL camera, metres. Near: closer than any sensor measures. Far: beyond the table.
ZNEAR_M = 0.05
ZFAR_M = 20.0
_CV_TO_GL = np.diag([1.0, -1.0, -1.0, 1.0])
_HANDLE_BLUE = 1  # blue channel of handle pixels in the segmentation pass


@dataclass
class _Part:
    mesh: pyrender.Mesh
    is_handle: bool
    nodes: list[pyrender.Node] = field(default_factory=list)


@dataclass
class _CachedMesh:
    parts: list[_Part]
    used: int = 0  # instances drawn in the current view


def _double_sided(part: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    back = part.copy()
    back.invert()
    return [part, back]


def _renderable_parts(mesh: trimesh.Trimesh, handle_faces: np.ndarray | None
                      ) -> list[tuple[trimesh.Trimesh, bool]]:
    """Split off the handle faces, make every part safe under back-face culling, smooth-shade it."""
    closed = mesh.is_watertight and mesh.is_winding_consistent
    inward = closed and mesh.volume < 0
    groups = [(np.arange(len(mesh.faces)), False)]
    if handle_faces is not None and np.any(handle_faces):
        groups = [(np.flatnonzero(~handle_faces), False), (np.flatnonzero(handle_faces), True)]
    parts = []
    for faces, is_handle in groups:
        if faces.size == 0:
            continue
        part = mesh.submesh([faces], append=True)
        if inward:
            part.invert()
        sides = [part] if closed else _double_sided(part)
        # Smooth-shade each side on its own: merged front and back vertices would cancel normals.
        shaded = trimesh.util.concatenate([s.smooth_shaded for s in sides])
        parts.append((shaded, is_handle))
    return parts


def _pyrender_material(material: Material) -> pyrender.MetallicRoughnessMaterial:
    return pyrender.MetallicRoughnessMaterial(baseColorFactor=list(material.base_color_rgba),
                                              metallicFactor=material.metallic,
                                              roughnessFactor=material.roughness)


def _set_material(mesh: pyrender.Mesh, material: Material) -> None:
    for primitive in mesh.primitives:
        primitive.material.baseColorFactor = np.asarray(material.base_color_rgba, dtype=np.float32)
        primitive.material.metallicFactor = material.metallic
        primitive.material.roughnessFactor = material.roughness


def _pyrender_light(light: Light) -> pyrender.Light:
    if light.kind == "directional":
        return pyrender.DirectionalLight(color=light.color_rgb, intensity=light.intensity)
    if light.kind == "point":
        return pyrender.PointLight(color=light.color_rgb, intensity=light.intensity)
    return pyrender.SpotLight(color=light.color_rgb, intensity=light.intensity,
                              innerConeAngle=0.5 * light.spot_outer_cone_rad,
                              outerConeAngle=light.spot_outer_cone_rad)


def _table_mesh(scene: Scene) -> pyrender.Mesh:
    table = scene.table
    h = table.side_m / 2.0
    positions = np.array([[-h, -h, 0.0], [h, -h, 0.0], [h, h, 0.0], [-h, h, 0.0]])
    uv = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]) * table.tiles
    texture = pyrender.Texture(source=table.texture_rgb, source_channels="RGB")
    material = pyrender.MetallicRoughnessMaterial(
        baseColorTexture=texture, baseColorFactor=list(table.material.base_color_rgba),
        metallicFactor=table.material.metallic, roughnessFactor=table.material.roughness)
    # The camera is always above the table: its single upward-facing side is all that shows.
    primitive = pyrender.Primitive(positions=positions, normals=np.tile([0.0, 0.0, 1.0], (4, 1)),
                                   texcoord_0=uv, indices=np.array([[0, 1, 2], [0, 2, 3]]),
                                   material=material)
    return pyrender.Mesh([primitive])


class PyrenderBackend:
    """Renders views of scenes with one long-lived off-screen renderer (one per process).

    Args:
        width, height: the largest image size that will be rendered (pixels); smaller
            cameras work too.
        mesh_cache_size: how many distinct meshes stay uploaded between views.
    """

    def __init__(self, width: int, height: int, mesh_cache_size: int = 128):
        if mesh_cache_size < 1:
            raise ValueError(f"mesh_cache_size must be >= 1, got {mesh_cache_size}")
        self._renderer = CentreSampledOffscreenRenderer(width, height)
        self._scene = pyrender.Scene()
        self._camera = pyrender.IntrinsicsCamera(fx=1.0, fy=1.0, cx=0.0, cy=0.0, znear=ZNEAR_M, zfar=ZFAR_M)
        self._camera_node = self._scene.add(self._camera)
        self._cache: OrderedDict[str, _CachedMesh] = OrderedDict()
        self._cache_size = mesh_cache_size
        self._light_nodes: list[pyrender.Node] = []
        self._table_node: pyrender.Node | None = None
        self._table_of: object | None = None

    @property
    def pyrender_scene(self) -> pyrender.Scene:
        """The pyrender scene as set up by the last :meth:`render` (for the bare benchmark loop)."""
        return self._scene

    @property
    def offscreen_renderer(self) -> CentreSampledOffscreenRenderer:
        return self._renderer

    def close(self) -> None:
        """Free the GL context. The backend cannot render afterwards."""
        if self._renderer is not None:
            self._renderer.delete()
            self._renderer = None

    # --- scene set-up -----------------------------------------------------------------

    def setup(self, scene: Scene, view: View) -> tuple[dict[pyrender.Node, tuple[int, int, int]],
                                                          list[list[pyrender.Node]]]:
        """Put ``scene`` seen from ``view`` into the pyrender scene.

        Returns:
            seg_node_map: every drawn node -> its segmentation colour (objects:
                ``(id & 255, id >> 8, handle)``; table and distractors: black, so they occlude).
            object_nodes: per scene object, its nodes (body, handle).
        """
        for entry in self._cache.values():
            entry.used = 0
        seg_node_map: dict[pyrender.Node, tuple[int, int, int]] = {}
        object_nodes = []
        for obj in scene.objects:
            entry = self._cached(obj.shape.mesh_id, obj.shape.mesh, obj.shape.handle_faces)
            nodes = self._place(entry, obj.T_world_from_obj, obj.material)
            lo, hi = obj.instance_id & 0xFF, obj.instance_id >> 8
            for node, part in zip(nodes, entry.parts, strict=True):
                seg_node_map[node] = (lo, hi, _HANDLE_BLUE if part.is_handle else 0)
            object_nodes.append(nodes)
        for distractor in scene.distractors:
            entry = self._cached(distractor.mesh_id, distractor.mesh, None)
            for node in self._place(entry, distractor.T_world_from_obj, distractor.material):
                seg_node_map[node] = (0, 0, 0)
        self._park_unused()
        self._evict()
        self._set_table(scene)
        if self._table_node is not None:
            seg_node_map[self._table_node] = (0, 0, 0)
        self._set_view(scene, view)
        return seg_node_map, object_nodes

    def _cached(self, mesh_id: str, mesh: trimesh.Trimesh, handle_faces: np.ndarray | None) -> _CachedMesh:
        entry = self._cache.get(mesh_id)
        if entry is None:
            parts = [_Part(pyrender.Mesh.from_trimesh(m, material=_pyrender_material(Material((1, 1, 1, 1))),
                                                      smooth=True), is_handle)
                     for m, is_handle in _renderable_parts(mesh, handle_faces)]
            entry = _CachedMesh(parts)
            self._cache[mesh_id] = entry
        self._cache.move_to_end(mesh_id)
        return entry

    def _place(self, entry: _CachedMesh, T_world_from_obj: np.ndarray, material: Material
               ) -> list[pyrender.Node]:
        nodes = []
        for part in entry.parts:
            if entry.used < len(part.nodes):
                node = part.nodes[entry.used]
                self._scene.set_pose(node, T_world_from_obj)
            else:
                node = self._scene.add(part.mesh, pose=T_world_from_obj)
                part.nodes.append(node)
            part.mesh.is_visible = True
            # Instances of one mesh share its material: the last instance's colour wins.
            _set_material(part.mesh, material)
            nodes.append(node)
        entry.used += 1
        return nodes

    def _park_unused(self) -> None:
        for entry in self._cache.values():
            for part in entry.parts:
                # Keep one node per cached mesh so its GL buffers survive; drop the rest.
                keep = max(entry.used, 1)
                for node in part.nodes[keep:]:
                    self._scene.remove_node(node)
                del part.nodes[keep:]
                part.mesh.is_visible = entry.used > 0

    def _evict(self) -> None:
        while len(self._cache) > self._cache_size:
            mesh_id, entry = next(iter(self._cache.items()))
            if entry.used:
                break  # everything older is in use in this view; let the cache overflow for now
            for part in entry.parts:
                for node in part.nodes:
                    self._scene.remove_node(node)
            del self._cache[mesh_id]

    def _set_table(self, scene: Scene) -> None:
        if scene.table is self._table_of and self._table_node is not None:
            return
        if self._table_node is not None:
            self._scene.remove_node(self._table_node)
            self._table_node = None
        if scene.table is not None:
            self._table_node = self._scene.add(_table_mesh(scene))
        self._table_of = scene.table

    def _set_view(self, scene: Scene, view: View) -> None:
        for node in self._light_nodes:
            self._scene.remove_node(node)
        self._light_nodes = [self._scene.add(_pyrender_light(light), pose=light.T_world_from_light)
                             for light in view.lights]
        self._scene.ambient_light = np.asarray(view.ambient_rgb, dtype=np.float64)
        self._scene.bg_color = np.array([*scene.background_rgb, 1.0])
        self._scene.set_pose(self._camera_node, view.camera.T_world_from_cam @ _CV_TO_GL)
        self._aim(view.camera.intrinsics.matrix(), PixelRegion(0, 0, view.camera.intrinsics.width,
                                                               view.camera.intrinsics.height))

    def _aim(self, K: np.ndarray, region: PixelRegion) -> None:
        """Point the GL camera at the image ``region`` of an OpenCV camera ``K`` (viewport = region)."""
        self._camera.fx, self._camera.fy = K[0, 0], K[1, 1]
        self._camera.cx = K[0, 2] + 0.5 - region.u0
        self._camera.cy = K[1, 2] + 0.5 - region.v0
        self._renderer.viewport_width, self._renderer.viewport_height = region.width, region.height

    # --- passes -----------------------------------------------------------------------

    def render(self, scene: Scene, view: View, silhouettes: bool = True,
               on_depth: Callable[[np.ndarray], None] | None = None) -> RenderPasses:
        """Render colour, depth and instance ids of a view, and optionally each object alone.

        ``on_depth(depth_m)`` is called with the noise-free depth as soon as it exists, before the
        id and silhouette passes, so that a caller can work on it while they render.
        """
        seg_node_map, object_nodes = self.setup(scene, view)
        rgb, depth_m = self._renderer.render(self._scene)
        if on_depth is not None:
            on_depth(depth_m)
        seg, _ = self._renderer.render(self._scene, flags=RenderFlags.SEG, seg_node_map=seg_node_map)
        if len(scene.objects) <= 255:
            instance_ids = np.ascontiguousarray(seg[..., 0])  # the high byte is 0 everywhere
        else:
            instance_ids = seg[..., 0].astype(np.uint16) | (seg[..., 1].astype(np.uint16) << 8)
        handle = seg[..., 2] == _HANDLE_BLUE
        alone = None
        if silhouettes:
            alone = [self._silhouette(view, obj, nodes)
                     for obj, nodes in zip(scene.objects, object_nodes, strict=True)]
            # Leave the camera on the whole image, as setup() left it for anyone rendering next.
            intr = view.camera.intrinsics
            self._aim(intr.matrix(), PixelRegion(0, 0, intr.width, intr.height))
        return RenderPasses(rgb=np.ascontiguousarray(rgb), depth_m=depth_m, instance_ids=instance_ids,
                            handle=handle, silhouettes=alone)

    def _silhouette(self, view: View, obj: PlacedObject, nodes: list[pyrender.Node]) -> Silhouette:
        camera = view.camera
        intr = camera.intrinsics
        K = intr.matrix()
        T_cam_from_obj = camera.T_cam_from_world() @ obj.T_world_from_obj
        region = object_region(T_cam_from_obj, obj.shape.size_m, K, intr.height, intr.width)
        region = region.intersect(canvas_region(intr.height, intr.width))
        if region.is_empty():
            return Silhouette(region=PixelRegion(0, 0, 0, 0), mask=np.zeros((0, 0), dtype=bool))
        self._aim(K, region)
        seg, _ = self._renderer.render(self._scene, flags=RenderFlags.SEG,
                                       seg_node_map={node: (255, 255, 255) for node in nodes})
        return Silhouette(region=region, mask=seg[..., 0] > 0)


__all__ = ["ZFAR_M", "ZNEAR_M", "PyrenderBackend"]
