"""Random scenes and views: objects on a textured table, distractors, camera and lights.

Everything is drawn from the generator passed in (shared/render/seeds.py names them), so a
scene depends only on its seed. Conventions are those of shared/render/scene.py.
"""

from __future__ import annotations

import colorsys
from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from fsnet.shared.categories import Category, check_category
from fsnet.shared.geometry.transforms import make_transform
from fsnet.shared.messages import Intrinsics
from fsnet.shared.render.contact import hull_footprint_m, place_touching
from fsnet.shared.render.placement import (
    about_vertical,
    footprint_radius_m,
    place_footprint,
    rest_height_m,
    rest_rotation,
    stable_rotations,
)
from fsnet.shared.render.scene import Camera, Distractor, Light, Material, PlacedObject, Scene, Table, View
from fsnet.shared.render.textures import table_texture
from fsnet.shared.render.viewpoint import aim_T_world_from_light, look_at_T_world_from_cam, spherical_offset_m
from fsnet.shared.shapes.base import ObjectShape

#: Picks one instance of a category: ``pick_shape(category, rng) -> ObjectShape``.
ShapePicker = Callable[[Category, np.random.Generator], ObjectShape]

_DISTRACTOR_KINDS = ("box", "cylinder", "sphere", "cone", "capsule")
_EXTRA_PICKS = 10
_STABLE_CACHE = 512


class NothingFitsError(ValueError):
    """No object of a scene fits on the table; the message names the shapes and the area."""


@dataclass(frozen=True)
class SceneConfig:
    """How scenes and views are sampled. Ranges are (low, high), inclusive for counts.

    Attributes:
        objects: number of annotated objects per scene (fewer when they do not all fit).
        distractors: number of unannotated clutter shapes.
        placement_radius_m: objects' footprints lie inside this disc around the table centre.
        footprint_gap_m: clearance between footprints.
        tilt_probability: chance that an object leans instead of standing upright.
        max_tilt_deg: largest lean.
        stable_pose_probability: chance that an object rests in one of its mesh's stable poses (on its
            side, its back, upside down, ...), drawn by how likely each is (``stable_rotations``),
            instead of standing upright or leaning.
        touching_probability: chance that an object after the first is placed against an object already
            on the table (their hull footprints 0.5-1 mm apart, shared/render/contact.py) instead of at
            least ``footprint_gap_m`` from all; where no such place is found it is placed as usual.
        table_side_m: edge length of the square table.
        camera_distance_m: camera to look-at point.
        camera_elevation_deg: camera height angle above the table plane.
        camera_roll_std_deg: standard deviation of the roll about the optical axis.
        look_at_jitter_m: standard deviation of the look-at point around the objects' centroid.
        lights: number of lights per view.
    """

    objects: tuple[int, int] = (1, 5)
    distractors: tuple[int, int] = (0, 2)
    placement_radius_m: float = 0.35
    footprint_gap_m: float = 0.01
    tilt_probability: float = 0.15
    max_tilt_deg: float = 20.0
    stable_pose_probability: float = 0.0
    touching_probability: float = 0.0
    table_side_m: tuple[float, float] = (2.0, 4.0)
    camera_distance_m: tuple[float, float] = (0.4, 1.2)
    camera_elevation_deg: tuple[float, float] = (20.0, 75.0)
    camera_roll_std_deg: float = 4.0
    look_at_jitter_m: float = 0.03
    lights: tuple[int, int] = (1, 3)

    def __post_init__(self) -> None:
        for name in ("objects", "distractors", "table_side_m", "camera_distance_m", "camera_elevation_deg",
                     "lights"):
            lo, hi = getattr(self, name)
            if not 0 <= lo <= hi:
                raise ValueError(f"scene setting {name} = {(lo, hi)} must be a range 0 <= low <= high")
        if self.objects[0] < 1:
            raise ValueError(f"scene setting objects = {self.objects}: a scene needs at least one object")
        if self.objects[1] > 65535:
            raise ValueError(f"scene setting objects = {self.objects}: at most 65535 instances fit a "
                             "uint16 mask")
        for name in ("stable_pose_probability", "touching_probability"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)}")
        if self.placement_radius_m <= 0:
            raise ValueError(f"placement_radius_m must be > 0, got {self.placement_radius_m}")
        if self.camera_distance_m[0] <= 0.1:
            raise ValueError(f"camera_distance_m {self.camera_distance_m} must start above 0.1 m")
        if not 0 < self.camera_elevation_deg[0] <= self.camera_elevation_deg[1] <= 90:
            raise ValueError(f"camera_elevation_deg {self.camera_elevation_deg} must lie in (0, 90]: "
                             "the camera looks down at the table")
        if self.table_side_m[0] < 2 * self.placement_radius_m:
            raise ValueError(f"table_side_m {self.table_side_m} is smaller than the placement area "
                             f"(radius {self.placement_radius_m} m)")


def _random_material(rng: np.random.Generator) -> Material:
    r, g, b = colorsys.hsv_to_rgb(rng.random(), rng.uniform(0.2, 0.9), rng.uniform(0.25, 0.95))
    metallic = float(rng.uniform(0.0, 0.5)) if rng.random() < 0.3 else 0.0
    return Material((r, g, b, 1.0), metallic, float(rng.uniform(0.25, 0.9)))


def _distractor_mesh(kind: str, dims_cm: np.ndarray) -> trimesh.Trimesh:
    a, b, c = (dims_cm / 100.0).tolist()
    if kind == "box":
        return trimesh.creation.box((a, b, c))
    if kind == "cylinder":
        return trimesh.creation.cylinder(radius=a / 2, height=c, sections=24)
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=a / 2)
    if kind == "cone":
        return trimesh.creation.cone(radius=a / 2, height=c, sections=24)
    return trimesh.creation.capsule(height=c, radius=a / 4, count=[12, 12])


class SceneSampler:
    """Samples scenes of the given categories and views of them.

    Args:
        config: sampling ranges.
        categories: the categories objects are drawn from (uniformly).
        pick_shape: returns an instance of a category (procedural or user mesh).
    """

    def __init__(self, config: SceneConfig, categories: Sequence[str], pick_shape: ShapePicker):
        if not categories:
            raise ValueError("no categories to sample objects from")
        self.config = config
        self.categories = tuple(check_category(c) for c in categories)
        self._pick_shape = pick_shape
        self._stable: OrderedDict[str, tuple[np.ndarray, np.ndarray]] = OrderedDict()  # by mesh_id, LRU

    # --- scenes -----------------------------------------------------------------------

    def sample_scene(self, rng: np.random.Generator) -> Scene:
        """A table with 1..N objects standing on it and optional distractors.

        Raises:
            NothingFitsError: when not a single object fits in the placement area.
        """
        cfg = self.config
        wanted = int(rng.integers(cfg.objects[0], cfg.objects[1] + 1))
        objects: list[PlacedObject] = []
        footprints: list[tuple[float, float, float]] = []
        hulls: list[np.ndarray] = []
        tried: list[str] = []
        attempts = 0
        # A scene needs one object: a few extra picks before giving up (a lean can tip the balance).
        while attempts < wanted or (not objects and attempts < wanted + _EXTRA_PICKS):
            attempts += 1
            category = self.categories[int(rng.integers(len(self.categories)))]
            shape = self._pick_shape(category, rng)
            placed = self._stand(shape, footprints, hulls, rng)
            if placed is None:
                size = " x ".join(f"{s:.3g}" for s in shape.size_m)
                if f"{shape.mesh_id} (size {size} m)" not in tried:
                    tried.append(f"{shape.mesh_id} (size {size} m)")
                continue
            objects.append(PlacedObject(shape=shape, instance_id=len(objects) + 1, T_world_from_obj=placed,
                                        material=_random_material(rng)))
        if not objects:
            raise NothingFitsError(
                f"no object fits on the table: {', '.join(tried)} did not fit in the placement disc of "
                f"radius {cfg.placement_radius_m} m (are the mesh units right?)")
        distractors = self._distractors(footprints, rng)
        table = Table(side_m=float(rng.uniform(*cfg.table_side_m)), texture_rgb=table_texture(rng),
                      tiles=float(rng.uniform(2.0, 8.0)),
                      material=Material((*(rng.uniform(0.7, 1.0, 3).tolist()), 1.0), 0.0,
                                        float(rng.uniform(0.4, 0.95))))
        background = tuple(float(x) for x in rng.uniform(0.0, 0.6) * rng.uniform(0.6, 1.0, 3))
        return Scene(table=table, objects=objects, distractors=distractors, background_rgb=background)

    def _stand(self, shape: ObjectShape, footprints: list[tuple[float, float, float]], hulls: list[np.ndarray],
               rng: np.random.Generator) -> np.ndarray | None:
        """``T_world_from_obj`` of the shape resting on the table clear of ``footprints``, or None.

        The new footprint disc is appended to ``footprints``, and with ``touching_probability`` > 0 its
        hull footprint (world x, y; shared/render/contact.py) to ``hulls``.
        """
        cfg = self.config
        R = self._rest_rotation(shape, rng)
        vertices = np.asarray(shape.mesh.vertices)
        radius = footprint_radius_m(shape.size_m, R)
        hull = hull_footprint_m(vertices, R) if cfg.touching_probability else None
        xy = None
        # Drawn only when enabled and there is an object to touch: the default keeps its random stream.
        if hull is not None and hulls and rng.random() < cfg.touching_probability:
            xy = place_touching(hull, radius, hulls, footprints, cfg.placement_radius_m, cfg.footprint_gap_m, rng)
        if xy is None:
            xy = place_footprint(radius, footprints, cfg.placement_radius_m, cfg.footprint_gap_m, rng)
        if xy is None:
            return None
        footprints.append((xy[0], xy[1], radius))
        if hull is not None:
            hulls.append(hull + np.asarray(xy))
        return make_transform(R, [xy[0], xy[1], rest_height_m(vertices, R)])

    def _rest_rotation(self, shape: ObjectShape, rng: np.random.Generator) -> np.ndarray:
        """``R_world_from_obj``: a stable pose, or upright and maybe leaning, under a uniform yaw."""
        cfg = self.config
        # Drawn only when enabled: scenes of the default configuration keep their random stream.
        stable = cfg.stable_pose_probability and rng.random() < cfg.stable_pose_probability
        rotations, probabilities = self._stable_rotations(shape) if stable else (None, None)
        if rotations is not None and len(rotations):  # a mesh trimesh finds no stable pose for stands upright
            yaw = about_vertical(rng.uniform(0.0, 2 * np.pi))  # drawn before the pose, as it always was
            return yaw @ rotations[rng.choice(len(probabilities), p=probabilities)]
        tilt = np.radians(rng.uniform(0.0, cfg.max_tilt_deg)) if rng.random() < cfg.tilt_probability else 0.0
        return rest_rotation(rng.uniform(0.0, 2 * np.pi), rng.uniform(0.0, 2 * np.pi), tilt)

    def _stable_rotations(self, shape: ObjectShape) -> tuple[np.ndarray, np.ndarray]:
        # compute_stable_poses costs 30-700 ms a mesh: once per mesh while it is among the recent ones.
        if shape.mesh_id not in self._stable:
            self._stable[shape.mesh_id] = stable_rotations(shape.mesh)
            if len(self._stable) > _STABLE_CACHE:
                self._stable.popitem(last=False)
        self._stable.move_to_end(shape.mesh_id)
        return self._stable[shape.mesh_id]

    def _distractors(self, footprints: list[tuple[float, float, float]], rng: np.random.Generator
                     ) -> list[Distractor]:
        cfg = self.config
        out = []
        for _ in range(int(rng.integers(cfg.distractors[0], cfg.distractors[1] + 1))):
            kind = _DISTRACTOR_KINDS[int(rng.integers(len(_DISTRACTOR_KINDS)))]
            # Whole centimetres: a small set of distinct meshes, so the renderer's mesh cache hits.
            dims_cm = rng.integers(3, 13, 3).astype(float)
            mesh = _distractor_mesh(kind, dims_cm)
            size = mesh.bounds[1] - mesh.bounds[0]
            R = rest_rotation(rng.uniform(0.0, 2 * np.pi))
            # Distractor meshes are built about their own centre with +Z up: stand them on that axis.
            R = R @ np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
            radius = footprint_radius_m(size, R)
            xy = place_footprint(radius, footprints, 1.4 * cfg.placement_radius_m, cfg.footprint_gap_m, rng)
            if xy is None:
                continue
            footprints.append((xy[0], xy[1], radius))
            T = make_transform(R, [xy[0], xy[1], rest_height_m(np.asarray(mesh.vertices), R)])
            mesh_id = f"distractor/{kind}/{'x'.join(str(int(d)) for d in dims_cm)}"
            out.append(Distractor(mesh_id=mesh_id, mesh=mesh, T_world_from_obj=T,
                                  material=_random_material(rng)))
        return out

    # --- views ------------------------------------------------------------------------

    def sample_view(self, rng: np.random.Generator, scene: Scene, intrinsics: Intrinsics) -> View:
        """A camera looking at the scene's objects from above, with random lights."""
        cfg = self.config
        centres = np.array([o.T_world_from_obj[:3, 3] for o in scene.objects])
        target = centres.mean(axis=0) + rng.normal(0.0, cfg.look_at_jitter_m, 3)
        eye = target + spherical_offset_m(rng.uniform(*cfg.camera_distance_m),
                                          np.radians(rng.uniform(*cfg.camera_elevation_deg)),
                                          rng.uniform(0.0, 2 * np.pi))
        roll = np.radians(rng.normal(0.0, cfg.camera_roll_std_deg))
        T_world_from_cam = look_at_T_world_from_cam(eye, target, roll)
        count = int(rng.integers(cfg.lights[0], cfg.lights[1] + 1))
        lights = [self._light(rng, target) for _ in range(count)]
        ambient = tuple(float(x) for x in rng.uniform(0.05, 0.35) * rng.uniform(0.8, 1.0, 3))
        return View(camera=Camera(intrinsics, T_world_from_cam), lights=lights, ambient_rgb=ambient)

    @staticmethod
    def _light(rng: np.random.Generator, target: np.ndarray) -> Light:
        kind = ("directional", "point", "spot")[int(rng.choice(3, p=[0.5, 0.35, 0.15]))]
        color = tuple(float(c) for c in 1.0 - rng.uniform(0.0, 0.25, 3))
        position = target + spherical_offset_m(rng.uniform(0.8, 2.0), np.radians(rng.uniform(30.0, 90.0)),
                                               rng.uniform(0.0, 2 * np.pi))
        pose = aim_T_world_from_light(position, target)
        if kind == "directional":
            return Light(kind, color, float(rng.uniform(1.5, 4.5)), pose)
        return Light(kind, color, float(rng.uniform(4.0, 15.0)), pose,
                     spot_outer_cone_rad=float(rng.uniform(0.4, 0.9)))


__all__ = ["NothingFitsError", "SceneConfig", "SceneSampler", "ShapePicker"]
