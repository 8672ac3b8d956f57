"""Mask and box geometry in pixel coordinates (x right, y down; boxes are x0, y0, x1, y1 in px).

A box from a mask spans pixel edges: a single pixel at (x, y) has the box (x, y, x + 1, y + 1).
"""

from __future__ import annotations

import cv2
import numpy as np


def bbox_of_mask(mask: np.ndarray) -> list[float] | None:
    """Tight box (x0, y0, x1, y1) px around the mask's set pixels; None for an empty mask."""
    m = np.asarray(mask).astype(np.uint8, copy=False)
    x, y, w, h = cv2.boundingRect(m)
    if w == 0 or h == 0:
        return None
    return [float(x), float(y), float(x + w), float(y + h)]


def box_iou(a: list[float] | np.ndarray, b: list[float] | np.ndarray) -> float:
    """Intersection over union of two xyxy boxes (0 when either is degenerate)."""
    ix = max(0.0, min(a[2], b[2]) - max(a[0], b[0]))
    iy = max(0.0, min(a[3], b[3]) - max(a[1], b[1]))
    inter = ix * iy
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - inter
    return float(inter / union) if union > 0 else 0.0


def box_iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pairwise IoU of (N, 4) and (M, 4) xyxy boxes -> (N, M)."""
    a = np.asarray(a, dtype=np.float64).reshape(-1, 4)
    b = np.asarray(b, dtype=np.float64).reshape(-1, 4)
    ix = np.clip(np.minimum(a[:, None, 2], b[None, :, 2]) - np.maximum(a[:, None, 0], b[None, :, 0]), 0, None)
    iy = np.clip(np.minimum(a[:, None, 3], b[None, :, 3]) - np.maximum(a[:, None, 1], b[None, :, 1]), 0, None)
    inter = ix * iy
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.where(union > 0, inter / np.maximum(union, 1e-12), 0.0)


def nms(boxes: np.ndarray, scores: np.ndarray, iou: float) -> list[int]:
    """Greedy non-maximum suppression; indices kept, best score first."""
    order = list(np.argsort(-np.asarray(scores), kind="stable"))
    keep: list[int] = []
    ious = box_iou_matrix(boxes, boxes)
    while order:
        i = order.pop(0)
        keep.append(int(i))
        order = [j for j in order if ious[i, j] <= iou]
    return keep


def clip_box(box: list[float], width_px: int, height_px: int) -> list[float]:
    """Box clipped to the image, ordered so x0 <= x1 and y0 <= y1."""
    x0, x1 = sorted((float(np.clip(box[0], 0, width_px)), float(np.clip(box[2], 0, width_px))))
    y0, y1 = sorted((float(np.clip(box[1], 0, height_px)), float(np.clip(box[3], 0, height_px))))
    return [x0, y0, x1, y1]


def erode(mask: np.ndarray, radius_px: int) -> np.ndarray:
    """Binary erosion by a (2r+1)^2 ellipse, computed in the mask's bbox (cheap for small objects)."""
    m = np.asarray(mask, dtype=bool)
    if radius_px <= 0:
        return m
    box = bbox_of_mask(m)
    if box is None:
        return m
    h, w = m.shape
    pad = radius_px + 1
    x0, y0 = max(0, int(box[0]) - pad), max(0, int(box[1]) - pad)
    x1, y1 = min(w, int(box[2]) + pad), min(h, int(box[3]) + pad)
    k = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius_px + 1, 2 * radius_px + 1))
    crop = cv2.erode(m[y0:y1, x0:x1].astype(np.uint8), k, borderType=cv2.BORDER_REPLICATE)
    out = np.zeros_like(m)
    out[y0:y1, x0:x1] = crop.astype(bool)
    return out


def box_mask(box: list[float], height_px: int, width_px: int) -> np.ndarray:
    """A filled (H, W) bool mask of a box."""
    x0, y0, x1, y1 = clip_box(box, width_px, height_px)
    m = np.zeros((height_px, width_px), dtype=bool)
    m[int(np.floor(y0)):int(np.ceil(y1)), int(np.floor(x0)):int(np.ceil(x1))] = True
    return m


def border_fraction(mask: np.ndarray, margin_px: int) -> float:
    """Share of the mask's bbox perimeter that lies within ``margin_px`` of the image border, in [0, 1].

    A mask cut by the image edge cannot be judged as a whole (its colour or shape may continue).
    """
    box = bbox_of_mask(mask)
    if box is None:
        return 0.0
    h, w = np.asarray(mask).shape
    x0, y0, x1, y1 = box
    bw, bh = x1 - x0, y1 - y0
    cut = 0.0
    cut += bh if x0 <= margin_px else 0.0
    cut += bh if x1 >= w - margin_px else 0.0
    cut += bw if y0 <= margin_px else 0.0
    cut += bw if y1 >= h - margin_px else 0.0
    return float(cut / (2 * (bw + bh)))


def pack_masks(masks: list[np.ndarray], height_px: int, width_px: int) -> np.ndarray:
    """Stack (H, W) masks into the wire array (N, H, W) uint8 of 0/1."""
    if not masks:
        return np.zeros((0, height_px, width_px), dtype=np.uint8)
    return np.stack([np.asarray(m, dtype=bool) for m in masks]).astype(np.uint8)
