"""RGB, depth and instance-id images by ray casting (open3d ``RaycastingScene``).

One :class:`Renderer` per scene: the acceleration structure, the per-triangle colours, normals and
instance ids and the camera-frame ray directions are built once; a frame is one ``cast_rays`` call plus
vectorised shading. Shading is Lambertian: ambient + a fixed key light + a head light, from the
triangle's outward normal and the object's colour.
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
        intr = self.camera.intrinsics
        u, v = np.meshgrid(np.arange(intr.width_px, dtype=np.float32), np.arange(intr.height_px, dtype=np.float32))
        # Camera-frame directions with z = 1, so the ray parameter at a hit *is* the pinhole depth.
        self._dirs_cam = np.stack([(u - intr.cx_px) / intr.fx_px, (v - intr.cy_px) / intr.fy_px,
                                   np.ones_like(u)], axis=-1).reshape(-1, 3)
        self._inv_norm = (1.0 / np.linalg.norm(self._dirs_cam, axis=1)).astype(np.float32)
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
            prim = hit["primitive_ids"].numpy()
            dirs = self._rays[:, 3:].copy()
            self.frames += 1
        idx = np.where(prim == INVALID, self._n_tri, prim).astype(np.int64)
        h, w = cam.height_px, cam.width_px
        depth = np.where(np.isfinite(t), t, 0.0).astype(np.float32)
        n = self._normals[idx]
        view = -(dirs * self._inv_norm[:, None])
        head = np.abs(np.einsum("ij,ij->i", n, view))
        key = np.maximum(n @ _KEY_LIGHT, 0.0)
        shade = np.minimum(0.30 + 0.35 * key + 0.45 * head, 1.0)
        # Gentle fall-off with distance, like a room light.
        shade *= 1.0 / (1.0 + 0.03 * depth)
        rgb = (self._colors[idx] * (shade[:, None] * 255.0)).clip(0, 255).astype(np.uint8).reshape(h, w, 3)
        ids = self._ids[idx].reshape(h, w)
        depth = depth.reshape(h, w)
        depth[(depth < cam.depth_min_m) | (depth > cam.depth_max_m)] = 0.0
        return RenderedFrame(rgb, depth, ids, T)


def fov_rad(camera: CameraSpec) -> float:
    return math.radians(camera.hfov_deg)
