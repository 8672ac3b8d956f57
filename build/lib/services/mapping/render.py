"""Colour-mapped PNG pictures of map layers (headless; tests call these directly).

Images are drawn north-up: world +y is the top of the picture, +x to the right (the grid's row 0 is
the lowest y, so rows are flipped). Unknown space is dark grey everywhere.
"""

from __future__ import annotations

import cv2
import numpy as np

from services.common.geometry import GridSpec

UNKNOWN_BGR = (40, 40, 40)
SCALE_MAX = 4  # upscale small grids so labels stay legible


def _palette(k: int) -> tuple[int, int, int]:
    """A distinct, stable colour per id (golden-angle hues)."""
    hue = int((k * 137.508) % 180)
    hsv = np.uint8([[[hue, 170, 230]]])
    b, g, r = cv2.cvtColor(hsv, cv2.COLOR_HSV2BGR)[0, 0]
    return int(b), int(g), int(r)


def _png(img_bgr: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", img_bgr)
    if not ok:
        raise RuntimeError("png encoding failed")
    return buf.tobytes()


def _scale_of(shape: tuple[int, int]) -> int:
    return int(max(1, min(SCALE_MAX, 800 // max(1, max(shape)))))


def _finish(img: np.ndarray, scale: int) -> np.ndarray:
    img = np.ascontiguousarray(img[::-1])  # north up
    if scale > 1:
        img = cv2.resize(img, (img.shape[1] * scale, img.shape[0] * scale), interpolation=cv2.INTER_NEAREST)
    return img


def mask_image(mask: np.ndarray, explored: np.ndarray | None, on_bgr: tuple[int, int, int]) -> np.ndarray:
    img = np.full(mask.shape + (3,), UNKNOWN_BGR, np.uint8)
    if explored is not None:
        img[explored > 0] = (200, 200, 200)
    img[mask > 0] = on_bgr
    return img


def value_image(value: np.ndarray, explored: np.ndarray | None) -> np.ndarray:
    v = np.clip(np.nan_to_num(value.astype(np.float32)), 0.0, 1.0)
    img = cv2.applyColorMap((v * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
    if explored is not None:
        img[explored == 0] = UNKNOWN_BGR
    return img


def labels_image(labels: np.ndarray, explored: np.ndarray | None, walls: np.ndarray | None = None) -> np.ndarray:
    img = np.full(labels.shape + (3,), UNKNOWN_BGR, np.uint8)
    if explored is not None:
        img[explored > 0] = (200, 200, 200)
    for k in np.unique(labels[labels >= 0]).tolist():
        img[labels == k] = _palette(k)
    if walls is not None:
        img[walls > 0] = (0, 0, 0)
    return img


def render_layer(name: str, data: np.ndarray, *, explored: np.ndarray | None = None,
                 walls: np.ndarray | None = None, spec: GridSpec | None = None,
                 boxes: list[tuple[str, float, float, float, float]] | None = None,
                 points: list[tuple[str, float, float]] | None = None) -> bytes:
    """PNG bytes of one layer.

    ``boxes``: (label, x_min, y_min, x_max, y_max) in metres drawn with their labels (``instances``);
    ``points``: (label, x, y) metres drawn as marked waypoints (``frontiers``). Both need ``spec``.
    """
    if name == "value":
        img = value_image(data, explored)
    elif name in ("rooms", "instances", "frontiers"):
        img = labels_image(data, explored, walls if name == "rooms" else None)
    elif name == "obstacle":
        img = mask_image(data, explored, (30, 30, 200))
    elif name == "walls":
        img = mask_image(data, explored, (0, 0, 0))
    elif name == "explored":
        img = mask_image(data, None, (200, 200, 200))
    else:
        raise KeyError(name)
    scale = _scale_of(data.shape)
    img = _finish(img, scale)
    if spec is not None:
        rows = data.shape[0]

        def px(x: float, y: float) -> tuple[int, int]:
            i, j = spec.to_cell(x, y)
            return int(j) * scale + scale // 2, (rows - 1 - int(i)) * scale + scale // 2

        for label, x0, y0, x1, y1 in boxes or []:
            p0, p1 = px(x0, y1), px(x1, y0)
            cv2.rectangle(img, p0, p1, (255, 255, 255), 1)
            cv2.putText(img, label, (p0[0], max(10, p0[1] - 3)), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1,
                        cv2.LINE_AA)
        for label, x, y in points or []:
            c = px(x, y)
            cv2.circle(img, c, 4, (0, 0, 255), -1)
            cv2.putText(img, label, (c[0] + 5, c[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 255, 255), 1, cv2.LINE_AA)
    return _png(img)
