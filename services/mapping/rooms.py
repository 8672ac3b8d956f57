"""Rooms: connected components of explored space bounded by the wall layer only.

Furniture never splits a room because only the wall-only layer bounds free space (paper, Sec. 3.2).

Doorway rule (door-width rule, directional): a door is a gap between two collinear pieces of wall. For
each wall direction bin, the wall cells of that direction are closed morphologically with a *line*
structuring element along that direction whose length is the largest door width (``door_max_m``).
This joins collinear wall pieces across gaps up to that width (doors, and wall stretches hidden behind
furniture), while it never fills space *between* walls (a corridor or a room narrower than a door stays
open, unlike an isotropic closing). Openings wider than ``door_max_m`` stay open: open-plan spaces are
one room. Door tops (lintels) seen by the wall layer bound rooms too.

Room ids are kept stable from one step to the next by matching each new component to the previous
labelling by largest overlap.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import cv2
import numpy as np

from services.common.geometry import GridSpec
from services.mapping.grid import area_m2, cells_of, component_box
from services.mapping.walls import N_ORIENT_BINS, NO_ORIENT


def _line_kernel(length_cells: int, angle_rad: float) -> np.ndarray:
    n = max(3, length_cells | 1)  # odd, so the anchor is the centre
    k = np.zeros((n, n), np.uint8)
    c = n // 2
    dx, dy = math.cos(angle_rad) * c, math.sin(angle_rad) * c
    # Image x = column (world x), image y = row (world y): the grid is not flipped here.
    cv2.line(k, (int(round(c - dx)), int(round(c - dy))), (int(round(c + dx)), int(round(c + dy))), 1, 1)
    return k


def close_doorways(barrier: np.ndarray, orient: np.ndarray, door_max_cells: int) -> np.ndarray:
    """The barrier (uint8 0/1) with collinear gaps up to ``door_max_cells`` closed, per wall direction."""
    out = barrier.copy()
    if door_max_cells < 2 or not barrier.any():
        return out
    pad = door_max_cells + 2  # so closing near the border behaves as inside
    for b in np.unique(orient[(barrier > 0) & (orient != NO_ORIENT)]).tolist():
        sel = ((barrier > 0) & (orient == b)).astype(np.uint8)
        # Neighbouring direction bins belong to the same physical wall when the fit wobbles.
        for nb in ((b - 1) % N_ORIENT_BINS, (b + 1) % N_ORIENT_BINS):
            sel |= ((barrier > 0) & (orient == nb)).astype(np.uint8)
        angle = b * math.pi / N_ORIENT_BINS
        k = _line_kernel(door_max_cells + 1, angle)
        padded = cv2.copyMakeBorder(sel, pad, pad, pad, pad, cv2.BORDER_CONSTANT, value=0)
        closed = cv2.morphologyEx(padded, cv2.MORPH_CLOSE, k)[pad:-pad, pad:-pad]
        out |= closed
    return out


@dataclass
class RoomSegmentation:
    """Room labels of a window (int32, -1 = none) with per-room area and centroid."""

    spec: GridSpec
    labels: np.ndarray
    areas_m2: dict[int, float] = field(default_factory=dict)
    centroids_m: dict[int, tuple[float, float]] = field(default_factory=dict)
    # Answers of room_at: a segmentation kept over several steps is asked about the same landmark
    # centres every step. The labels are never written after the segmentation is made.
    _memo: dict[tuple[float, float, float], int] = field(default_factory=dict, repr=False, compare=False)

    def room_at(self, x_m: float, y_m: float, search_m: float = 0.5) -> int:
        """Room id at a point; if the point is on a wall or unexplored, the most common room within
        ``search_m`` (objects stand against walls); -1 if none."""
        key = (x_m, y_m, search_m)
        got = self._memo.get(key)
        if got is None:
            if len(self._memo) > 4096:
                self._memo.clear()
            got = self._memo[key] = self._room_at(x_m, y_m, search_m)
        return got

    def _room_at(self, x_m: float, y_m: float, search_m: float) -> int:
        i, j = self.spec.to_cell(x_m, y_m)
        i, j = int(i), int(j)
        if self.spec.inside(i, j) and self.labels[i, j] >= 0:
            return int(self.labels[i, j])
        r = cells_of(self.spec, search_m)
        i0, i1 = max(0, i - r), min(self.spec.rows, i + r + 1)
        j0, j1 = max(0, j - r), min(self.spec.cols, j + r + 1)
        if i0 >= i1 or j0 >= j1:
            return -1
        patch = self.labels[i0:i1, j0:j1]
        vals = patch[patch >= 0]
        if len(vals) == 0:
            return -1
        ids, counts = np.unique(vals, return_counts=True)
        return int(ids[np.argmax(counts)])


def room_barrier(barrier: np.ndarray, orient: np.ndarray, spec: GridSpec, door_max_m: float) -> np.ndarray:
    """What bounds rooms in a window (uint8 0/1): the barrier with its doorways closed, grown by a cell.

    It depends on the wall layer only, and lies inside the walls' bounding box grown by a cell (a line
    closing fills only between wall cells), so it can be kept while the walls do not change.
    """
    closed = close_doorways(barrier, orient, cells_of(spec, door_max_m))
    # One cell of dilation seals diagonal pin-holes between sparse wall samples (free space is 4-connected).
    return cv2.dilate(closed, np.ones((3, 3), np.uint8))


def segment_rooms(explored: np.ndarray, barrier: np.ndarray, orient: np.ndarray, spec: GridSpec,
                  door_max_m: float, room_min_m2: float, previous: np.ndarray | None = None,
                  next_id: int = 0, closed: np.ndarray | None = None) -> tuple[RoomSegmentation, int]:
    """Label rooms in a window.

    ``explored``/``barrier`` uint8 masks and ``orient`` wall-direction bins of the window; ``previous``
    the labels the same window had last time (-1 none), used to keep ids stable; ``next_id`` the first
    unused id; ``closed`` the window's :func:`room_barrier` when the caller kept it (computed here
    otherwise). Returns the segmentation and the next unused id.
    """
    if closed is None:
        closed = room_barrier(barrier, orient, spec, door_max_m)
    free = ((explored > 0) & (closed == 0)).astype(np.uint8)
    n, comp, stats, cents = cv2.connectedComponentsWithStats(free, connectivity=4)
    min_cells = room_min_m2 / (spec.cell_m * spec.cell_m)
    keep = [c for c in range(1, n) if stats[c, cv2.CC_STAT_AREA] >= min_cells]
    labels = np.full(free.shape, -1, np.int32)
    if not keep:
        return RoomSegmentation(spec, labels), next_id
    # Stable ids: each component takes the previous id it overlaps most, larger components first.
    assign: dict[int, int] = {}
    if previous is not None and previous.shape == free.shape:
        used: set[int] = set()
        for c in sorted(keep, key=lambda c: -stats[c, cv2.CC_STAT_AREA]):
            box = component_box(stats, c)
            prev = previous[box][comp[box] == c]
            prev = prev[prev >= 0]
            if len(prev):
                ids, counts = np.unique(prev, return_counts=True)
                for k in np.argsort(-counts):
                    cand = int(ids[k])
                    if cand not in used:
                        assign[c] = cand
                        used.add(cand)
                        break
    for c in keep:
        if c not in assign:
            assign[c] = next_id
            next_id += 1
    lut = np.full(n, -1, np.int32)
    for c, rid in assign.items():
        lut[c] = rid
    labels = lut[comp]
    seg = RoomSegmentation(spec, labels)
    for c, rid in assign.items():
        a = int(stats[c, cv2.CC_STAT_AREA])
        cx, cy = cents[c]      # mean (column, row) of the component's cells
        x, y = spec.to_world(cy, cx)
        seg.areas_m2[rid] = float(area_m2(spec, a))
        seg.centroids_m[rid] = (float(x), float(y))
    return seg, next_id


def same_room(seg: RoomSegmentation, a_xy: tuple[float, float], b_xy: tuple[float, float]) -> bool:
    """Both points in one wall-bounded room (False when either is in none)."""
    ra, rb = seg.room_at(*a_xy), seg.room_at(*b_xy)
    return ra >= 0 and ra == rb


def line_of_sight(walls: np.ndarray, spec: GridSpec, a_xy: tuple[float, float], b_xy: tuple[float, float],
                  end_clearance_m: float = 0.1) -> bool:
    """True when the straight segment a-b crosses no wall cell (walls only: furniture never blocks).

    Cells within ``end_clearance_m`` of either end are not tested: an object hung on a wall (a picture)
    has its centre on a wall cell and must still be visible from its own room.
    """
    ia, ja = spec.to_cell(*a_xy)
    ib, jb = spec.to_cell(*b_xy)
    ia, ja, ib, jb = int(ia), int(ja), int(ib), int(jb)
    n = max(abs(ib - ia), abs(jb - ja)) + 1
    t = np.linspace(0.0, 1.0, 2 * n + 1)
    ii = np.round(ia + (ib - ia) * t).astype(np.int64)
    jj = np.round(ja + (jb - ja) * t).astype(np.int64)
    c = cells_of(spec, end_clearance_m)
    far = (np.maximum(np.abs(ii - ia), np.abs(jj - ja)) > c) & (np.maximum(np.abs(ii - ib), np.abs(jj - jb)) > c)
    ok = spec.inside(ii, jj) & far
    return not bool(np.any(walls[ii[ok], jj[ok]] > 0))
