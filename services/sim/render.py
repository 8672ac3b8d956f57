"""RGB, depth and instance-id images by ray casting (open3d ``RaycastingScene``).

One :class:`Renderer` per scene: the acceleration structure, the per-triangle colours, normals and
instance ids and the camera-frame ray directions are built once; a frame is one ``cast_rays`` call plus
vectorised shading. Shading is flat Lambertian per triangle: ambient + a fixed key light + a head light
(from the triangle's outward normal, the direction to the camera and the object's colour), computed for
the few thousand triangles once per frame and gathered per pixel.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass

import numpy as np
import open3d as o3d

from services.common.geometry import Intrinsics, camera_pose
from services.sim.mesh import TriMesh

_KEY_LIGHT = np.array([0.35, 0.55, 0.76], dtype=np.float32) / np.linalg.norm([0.35, 0.55, 0.76])
INVALID = np.uint32(0xFFFFFFFF)  # open3d's "no hit" id


@dataclass(frozen=True)
class CameraSpec:
    """Pinhole camera: size in pixels, horizontal FOV, mounting height and the depth sensor's range."""

    width_px: int = 640
    height_px: int = 480
    hfov_deg: float = 79.0
    height_m: float = 0.88
    depth_min_m: float = 0.5
    depth_max_m: float = 5.0

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics.from_hfov(self.width_px, self.height_px, self.hfov_deg)


@dataclass
class RenderedFrame:
    """``rgb`` (H, W, 3) uint8; ``depth_m`` (H, W) float32 metres, 0 outside the sensor range;
    ``instance_ids`` (H, W) int32 (0 = walls, floor, ceiling); ``T_world_cam`` 4x4."""

    rgb: np.ndarray
    depth_m: np.ndarray
    instance_ids: np.ndarray
    T_world_cam: np.ndarray


class Renderer:
    """Renders one scene's mesh for a camera; thread-safe (one cast at a time)."""

    def __init__(self, mesh: TriMesh, camera: CameraSpec | None = None, threads: int = 0):
        self.camera = camera or CameraSpec()
        self._threads = int(threads)
        self._lock = threading.Lock()
        self._scene = o3d.t.geometry.RaycastingScene(nthreads=self._threads) if self._threads else \
            o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(mesh.vertices), o3d.core.Tensor(mesh.triangles.astype(np.uint32)))
        # One extra row so that "no hit" (mapped to the last index) reads as background.
        self._colors = np.vstack([mesh.colors, np.zeros((1, 3), np.float32)]).astype(np.float32)
        self._normals = np.vstack([mesh.normals, np.zeros((1, 3), np.float32)]).astype(np.float32)
        self._ids = np.concatenate([mesh.ids, np.zeros(1, np.int32)]).astype(np.int32)
        self._n_tri = len(mesh.triangles)
        cent = mesh.vertices[mesh.triangles].mean(axis=1)
        self._centroids = np.vstack([cent, np.zeros((1, 3))]).astype(np.float32)
        self._base_shade = (0.30 + 0.35 * np.maximum(self._normals @ _KEY_LIGHT, 0.0)).astype(np.float32)
        intr = self.camera.intrinsics
        u, v = np.meshgrid(np.arange(intr.width_px, dtype=np.float32), np.arange(intr.height_px, dtype=np.float32))
        # Camera-frame directions with z = 1, so the ray parameter at a hit *is* the pinhole depth.
        self._dirs_cam = np.stack([(u - intr.cx_px) / intr.fx_px, (v - intr.cy_px) / intr.fy_px,
                                   np.ones_like(u)], axis=-1).reshape(-1, 3)
        self._rays = np.empty((self._dirs_cam.shape[0], 6), dtype=np.float32)
        self.frames = 0
        # The first cast builds the BVH; do it now so frame timings are steady.
        self._cast(camera_pose(0.0, 0.0, 0.0, self.camera.height_m))

    def _cast(self, T: np.ndarray) -> dict:
        R = T[:3, :3].astype(np.float32)
        self._rays[:, :3] = T[:3, 3].astype(np.float32)
        np.matmul(self._dirs_cam, R.T, out=self._rays[:, 3:])
        return self._scene.cast_rays(o3d.core.Tensor.from_numpy(self._rays))

    def render(self, x_m: float, y_m: float, yaw_rad: float, pitch_rad: float = 0.0) -> RenderedFrame:
        """The view of an agent at (x_m, y_m) facing ``yaw_rad``."""
        cam = self.camera
        T = camera_pose(x_m, y_m, yaw_rad, cam.height_m, pitch_rad)
        with self._lock:
            hit = self._cast(T)
            t = hit["t_hit"].numpy()
            # "No hit" is 0xFFFFFFFF, i.e. -1 as int32: it indexes the trailing background row.
            prim = hit["primitive_ids"].numpy().view(np.int32)
            self.frames += 1
        h, w = cam.height_px, cam.width_px
        # Flat Lambert shading per triangle for this camera: ambient + key light + head light.
        to_cam = T[:3, 3].astype(np.float32) - self._centroids
        to_cam /= np.maximum(np.linalg.norm(to_cam, axis=1, keepdims=True), 1e-6)
        head = np.abs(np.einsum("ij,ij->i", self._normals, to_cam))
        shade = np.minimum(self._base_shade + 0.45 * head, 1.0)
        tri_rgb = (self._colors * (shade[:, None] * 255.0)).clip(0, 255).astype(np.uint8)
        rgb = np.take(tri_rgb, prim, axis=0).reshape(h, w, 3)
        ids = np.take(self._ids, prim).reshape(h, w)
        depth = t.reshape(h, w).copy()
        depth[~((depth >= cam.depth_min_m) & (depth <= cam.depth_max_m))] = 0.0
        return RenderedFrame(rgb, depth, ids, T)


def fov_rad(camera: CameraSpec) -> float:
    return math.radians(camera.hfov_deg)
