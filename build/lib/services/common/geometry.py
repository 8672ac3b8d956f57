"""Camera, pose and grid geometry shared by every service.

Conventions (used everywhere in the stack):

* World frame: metres, ``x``/``y`` on the floor plane, ``z`` up, floor at ``z = 0``.
* Agent pose: ``(x_m, y_m, yaw_rad)``; ``yaw = 0`` faces ``+x``, positive yaw turns left (counter-clockwise
  seen from above).
* Camera frame: OpenCV optical convention, ``x`` right, ``y`` down, ``z`` forward.
* ``T_world_cam``: 4x4 homogeneous transform taking camera-frame points to the world frame.
* Grid: row ``i`` grows with world ``y``, column ``j`` with world ``x``; cell ``(i, j)`` covers
  ``[origin_x + j*cell, origin_x + (j+1)*cell) x [origin_y + i*cell, ...)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Intrinsics:
    """Pinhole intrinsics in pixels."""

    width_px: int
    height_px: int
    fx_px: float
    fy_px: float
    cx_px: float
    cy_px: float

    @classmethod
    def from_hfov(cls, width_px: int, height_px: int, hfov_deg: float) -> "Intrinsics":
        """Square pixels, principal point at the image centre, horizontal field of view ``hfov_deg``."""
        if not 1.0 <= hfov_deg < 179.0:
            raise ValueError(f"hfov_deg {hfov_deg} must be in [1, 179)")
        fx = (width_px / 2.0) / math.tan(math.radians(hfov_deg) / 2.0)
        return cls(int(width_px), int(height_px), fx, fx, (width_px - 1) / 2.0, (height_px - 1) / 2.0)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx_px, 0.0, self.cx_px], [0.0, self.fy_px, self.cy_px], [0.0, 0.0, 1.0]])

    def scaled(self, factor: float) -> "Intrinsics":
        """Intrinsics of the image resized by ``factor`` (e.g. 0.5 for half resolution)."""
        w, h = int(round(self.width_px * factor)), int(round(self.height_px * factor))
        sx, sy = w / self.width_px, h / self.height_px
        return Intrinsics(w, h, self.fx_px * sx, self.fy_px * sy,
                          (self.cx_px + 0.5) * sx - 0.5, (self.cy_px + 0.5) * sy - 0.5)


# Columns: camera x (right), y (down), z (forward) expressed in an agent frame whose x is forward,
# y left and z up.
_CAM_IN_AGENT = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])


def camera_pose(x_m: float, y_m: float, yaw_rad: float, height_m: float, pitch_rad: float = 0.0) -> np.ndarray:
    """``T_world_cam`` of a camera at ``height_m`` on an agent at ``(x_m, y_m, yaw_rad)``.

    ``pitch_rad`` > 0 tilts the optical axis up.
    """
    cy, sy = math.cos(yaw_rad), math.sin(yaw_rad)
    r_yaw = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    cp, sp = math.cos(pitch_rad), math.sin(pitch_rad)
    # Pitch about the agent's y (left) axis; positive lifts the forward axis.
    r_pitch = np.array([[cp, 0.0, -sp], [0.0, 1.0, 0.0], [sp, 0.0, cp]])
    T = np.eye(4)
    T[:3, :3] = r_yaw @ r_pitch @ _CAM_IN_AGENT
    T[:3, 3] = (x_m, y_m, height_m)
    return T


def yaw_of(T_world_cam: np.ndarray) -> float:
    """Heading (rad) of the optical axis projected on the floor plane."""
    fwd = np.asarray(T_world_cam)[:3, 2]
    return math.atan2(fwd[1], fwd[0])


def transform_points(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Apply the 4x4 rigid transform ``T`` to points (N, 3).

    Written as three multiply-adds per axis rather than an ``(N, 3) @ (3, 3)`` product: OpenBLAS spends
    tens of milliseconds starting threads for such skinny products, the element-wise form a few.
    """
    T = np.asarray(T, np.float64)
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    out = np.empty((len(points), 3), np.float64)
    for k in range(3):
        out[:, k] = T[k, 0] * x + T[k, 1] * y + T[k, 2] * z + T[k, 3]
    return out


def pixels_to_world(rows: np.ndarray, cols: np.ndarray, depth_m: np.ndarray, intr: Intrinsics,
                    T_world_cam: np.ndarray | None) -> np.ndarray:
    """Points (N, 3) of pixels ``(rows, cols)`` at camera depth ``depth_m`` (N,), metres; world frame when
    ``T_world_cam`` is given, camera frame otherwise."""
    d = np.asarray(depth_m, np.float64)
    pc = np.empty((len(d), 3), np.float64)
    pc[:, 0] = (np.asarray(cols) - intr.cx_px) * d / intr.fx_px
    pc[:, 1] = (np.asarray(rows) - intr.cy_px) * d / intr.fy_px
    pc[:, 2] = d
    return pc if T_world_cam is None else transform_points(pc, T_world_cam)


def backproject(depth_m: np.ndarray, intr: Intrinsics, T_world_cam: np.ndarray | None = None,
                stride: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Depth image (metres, 0 or non-finite = no return) to 3D points.

    Returns ``(points, pixel_index)``: ``points`` (N, 3) in the world frame when ``T_world_cam`` is
    given (camera frame otherwise), and the flat indices into the *full-resolution* image of each point
    (so ``depth_m.ravel()[pixel_index]`` is each point's camera depth). ``stride`` sub-samples rows and
    columns.
    """
    depth = np.asarray(depth_m, dtype=np.float32)
    if depth.shape != (intr.height_px, intr.width_px):
        raise ValueError(f"depth shape {depth.shape} != intrinsics {(intr.height_px, intr.width_px)}")
    d = depth[::stride, ::stride]
    valid = np.isfinite(d) & (d > 0)
    rr, cc = np.nonzero(valid)
    rows, cols = rr * stride, cc * stride
    pts = pixels_to_world(rows, cols, d[rr, cc], intr, T_world_cam)
    return pts, rows * intr.width_px + cols


def project(points_world: np.ndarray, intr: Intrinsics, T_world_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World points (N, 3) to pixel coordinates (N, 2) ``(u, v)`` and camera depth (N,) in metres."""
    T = np.asarray(T_world_cam, dtype=np.float64)
    pc = transform_points(np.asarray(points_world, dtype=np.float64), np.linalg.inv(T))
    z = pc[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = intr.fx_px * pc[:, 0] / z + intr.cx_px
        v = intr.fy_px * pc[:, 1] / z + intr.cy_px
    return np.stack((u, v), axis=1), z


def wrap_angle(a_rad: float | np.ndarray) -> float | np.ndarray:
    """Wrap to ``[-pi, pi)``."""
    return (np.asarray(a_rad) + np.pi) % (2 * np.pi) - np.pi if isinstance(a_rad, np.ndarray) else \
        (a_rad + math.pi) % (2 * math.pi) - math.pi


@dataclass(frozen=True)
class GridSpec:
    """A top-down grid: the one owner of resolution, origin and metre<->cell conversion."""

    origin_x_m: float
    origin_y_m: float
    cell_m: float
    rows: int
    cols: int

    @classmethod
    def centered(cls, center_x_m: float, center_y_m: float, size_m: float, cell_m: float = 0.05) -> "GridSpec":
        n = int(math.ceil(size_m / cell_m))
        return cls(center_x_m - n * cell_m / 2.0, center_y_m - n * cell_m / 2.0, cell_m, n, n)

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    def to_cell(self, x_m: np.ndarray | float, y_m: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        """World metres to integer ``(row, col)`` (unclipped; check with :meth:`inside`)."""
        j = np.floor((np.asarray(x_m) - self.origin_x_m) / self.cell_m).astype(np.int64)
        i = np.floor((np.asarray(y_m) - self.origin_y_m) / self.cell_m).astype(np.int64)
        return i, j

    def to_world(self, i: np.ndarray | int, j: np.ndarray | int) -> tuple[np.ndarray, np.ndarray]:
        """Cell ``(row, col)`` to the world coordinates of its centre, metres."""
        x = self.origin_x_m + (np.asarray(j) + 0.5) * self.cell_m
        y = self.origin_y_m + (np.asarray(i) + 0.5) * self.cell_m
        return x, y

    def inside(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        i, j = np.asarray(i), np.asarray(j)
        return (i >= 0) & (i < self.rows) & (j >= 0) & (j < self.cols)

    def as_dict(self) -> dict[str, float | int]:
        return {"origin_x_m": self.origin_x_m, "origin_y_m": self.origin_y_m, "cell_m": self.cell_m,
                "rows": self.rows, "cols": self.cols}
