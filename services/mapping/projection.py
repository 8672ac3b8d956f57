"""Depth back-projection for the mapper, written with element-wise numpy.

Same conventions and result as :func:`services.common.geometry.backproject`, but the rotation is
applied as three multiply-adds per axis instead of an ``(N, 3) @ (3, 3)`` product: on this machine's
OpenBLAS such skinny products take ~85 ms for 77k points (thread start-up), the element-wise form ~3 ms.
"""

from __future__ import annotations

import numpy as np

from services.common.geometry import Intrinsics


def transform(points: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Apply the 4x4 rigid transform ``T`` to points (N, 3)."""
    T = np.asarray(T, np.float64)
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    out = np.empty((len(points), 3), np.float64)
    for k in range(3):
        out[:, k] = T[k, 0] * x + T[k, 1] * y + T[k, 2] * z + T[k, 3]
    return out


def pixels_to_world(rows: np.ndarray, cols: np.ndarray, depth_m: np.ndarray, intr: Intrinsics,
                    T_world_cam: np.ndarray) -> np.ndarray:
    """World points (N, 3) of pixels ``(rows, cols)`` with camera depth ``depth_m`` (N,), metres."""
    d = np.asarray(depth_m, np.float64)
    pc = np.empty((len(d), 3), np.float64)
    pc[:, 0] = (cols - intr.cx_px) * d / intr.fx_px
    pc[:, 1] = (rows - intr.cy_px) * d / intr.fy_px
    pc[:, 2] = d
    return transform(pc, T_world_cam)


def backproject_fast(depth_m: np.ndarray, intr: Intrinsics, T_world_cam: np.ndarray,
                     stride: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Valid depth pixels (> 0, finite) on a ``stride`` lattice to world points.

    Returns ``(points (N, 3), flat full-resolution pixel index (N,), camera depth (N,))``.
    """
    d = np.asarray(depth_m, np.float32)[::stride, ::stride]
    valid = np.isfinite(d) & (d > 0)
    rr, cc = np.nonzero(valid)
    z = d[rr, cc]
    rows, cols = rr * stride, cc * stride
    pts = pixels_to_world(rows, cols, z, intr, T_world_cam)
    return pts, rows * intr.width_px + cols, z.astype(np.float64)
