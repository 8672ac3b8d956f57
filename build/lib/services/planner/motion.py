"""Local motion: a point-goal planner on the navigable grid, turned into discrete actions.

Each step the planner builds a cost map from the mapping service's navigable grid on a coarser planning
grid (``plan_cell_m``, 0.1 m by default, which keeps fast marching to a few ms on a house-sized crop),
keeps the agent's centre ``agent_radius_m`` away from known obstacles, slows it near them (so paths keep
clearance), and runs fast marching (scikit-fmm) outward from the agent. That one travel-time field
answers every question of the step: the geodesic distance to each frontier, whether a goal is reachable,
and the path to it (steepest descent from the goal back to the agent). The path's look-ahead point
becomes ``forward`` (0.25 m) or ``turn_left``/``turn_right`` (30 degrees). A forward that did not move
the agent marks the cell ahead as blocked for the rest of the episode (stuck recovery), so the next
plan goes around it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import skfmm
from scipy import ndimage

from services.common.geometry import GridSpec, wrap_angle
from services.common.messages import ActionType

_NEIGHBOURS = [(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)]


@dataclass(frozen=True)
class MotionConfig:
    """Embodiment and planner parameters (metres, radians)."""

    agent_radius_m: float = 0.18
    # How far the planner keeps the agent's centre from known obstacles. None: the agent radius (for a
    # raw occupancy grid). A navigable grid that is already inflated by the radius (the mapping
    # service's) needs 0 here, or doorways shrink twice.
    inflate_m: float | None = None
    forward_m: float = 0.25
    turn_rad: float = math.radians(30.0)
    plan_cell_m: float = 0.10
    clearance_m: float = 0.25      # beyond the radius, speed ramps from slow to full over this band
    min_speed: float = 0.15
    lookahead_m: float = 0.6
    heading_tol_rad: float = math.radians(16.0)
    stuck_move_m: float = 0.05     # a forward that moved less than this counts as blocked
    blocked_radius_m: float = 0.12
    blocked_ttl_steps: int = 60    # a blocked-cell mark expires after this many steps (then re-tested)
    recovery_turns: int = 3        # turns of one stuck recovery before planning again
    fine_margin_m: float = 0.0     # extra clearance demanded of straight moves on the fine grid


class CostMap:
    """Traversability and speed on the planning grid, built from one navigable grid."""

    def __init__(self, navigable: np.ndarray, grid: GridSpec, cfg: MotionConfig = MotionConfig(),
                 explored: np.ndarray | None = None, blocked_xy: list[tuple[float, float]] | None = None):
        nav = np.asarray(navigable).astype(bool)
        if nav.shape != grid.shape:
            raise ValueError(f"navigable {nav.shape} != grid {grid.shape}")
        self.cfg = cfg
        self.fine = grid
        f = max(1, int(round(cfg.plan_cell_m / grid.cell_m)))
        self.factor = f
        rows, cols = -(-grid.rows // f), -(-grid.cols // f)
        self.grid = GridSpec(grid.origin_x_m, grid.origin_y_m, grid.cell_m * f, rows, cols)
        # Obstacles are what is known to be blocked: not navigable but explored. Unknown space is not
        # traversable either, but it does not push paths away (frontiers lie right next to it).
        known_obstacle = ~nav if explored is None else (~nav & np.asarray(explored).astype(bool))
        free_c = self._pool(nav, f, "mean") >= 0.5
        obst_c = self._pool(known_obstacle, f, "max")
        free_c &= ~obst_c
        if blocked_xy:
            pts = np.asarray(blocked_xy, dtype=np.float64).reshape(-1, 2)
            self._stamp(obst_c, pts, cfg.blocked_radius_m)
            free_c &= ~obst_c
        self.free = free_c
        self.obstacle = obst_c
        self.fine_nav = nav
        if blocked_xy:
            # Where a forward really failed counts as blocked on the fine grid too, or the straight-move
            # check would keep sending the robot into the same spot.
            self.fine_nav = nav.copy()
            fine_block = np.zeros_like(nav)
            self._stamp_on(fine_block, grid, np.asarray(blocked_xy, dtype=np.float64).reshape(-1, 2),
                           cfg.blocked_radius_m)
            self.fine_nav &= ~fine_block
        m = int(round(cfg.fine_margin_m / grid.cell_m))
        # A navigable grid from a mapper may be a cell more generous than the body's true clearance.
        self.fine_safe = ndimage.binary_erosion(nav, iterations=m, border_value=0) if m > 0 else nav
        self.predicted_block: tuple[float, float] | None = None
        clear = ndimage.distance_transform_edt(~obst_c) * self.grid.cell_m if obst_c.any() else \
            np.full(obst_c.shape, 1e3)
        # A coarse obstacle cell's centre may lie up to half a cell from the real wall face.
        self.clearance_m = clear + 0.5 * self.grid.cell_m
        inflate = cfg.agent_radius_m if cfg.inflate_m is None else cfg.inflate_m
        self.traversable = free_c & (self.clearance_m >= inflate)
        ramp = (self.clearance_m - inflate) / max(cfg.clearance_m, 1e-6)
        self.speed = np.clip(ramp, cfg.min_speed, 1.0)

    @staticmethod
    def _pool(a: np.ndarray, f: int, how: str) -> np.ndarray:
        if f == 1:
            return a.astype(np.float32) if how == "mean" else a.copy()
        r, c = a.shape
        pr, pc = (-r) % f, (-c) % f
        padded = np.pad(a.astype(np.float32), ((0, pr), (0, pc)), constant_values=0.0)
        blocks = padded.reshape(padded.shape[0] // f, f, padded.shape[1] // f, f)
        return blocks.mean(axis=(1, 3)) if how == "mean" else blocks.max(axis=(1, 3)) > 0

    def _stamp(self, mask: np.ndarray, pts_xy: np.ndarray, radius_m: float) -> None:
        self._stamp_on(mask, self.grid, pts_xy, radius_m)

    @staticmethod
    def _stamp_on(mask: np.ndarray, grid: GridSpec, pts_xy: np.ndarray, radius_m: float) -> None:
        n = int(math.ceil(radius_m / grid.cell_m))
        i, j = grid.to_cell(pts_xy[:, 0], pts_xy[:, 1])
        for di in range(-n, n + 1):
            for dj in range(-n, n + 1):
                if (di * di + dj * dj) * grid.cell_m ** 2 > radius_m ** 2 + 1e-9:
                    continue
                ii, jj = i + di, j + dj
                ok = grid.inside(ii, jj)
                mask[ii[ok], jj[ok]] = True

    def cell(self, x_m: float, y_m: float) -> tuple[int, int]:
        i, j = self.grid.to_cell(x_m, y_m)
        return int(i), int(j)

    def inside(self, i: int, j: int) -> bool:
        return 0 <= i < self.grid.rows and 0 <= j < self.grid.cols

    def segment_free(self, x0: float, y0: float, x1: float, y1: float, step_m: float = 0.05) -> bool:
        """Whether the agent's centre can slide from (x0, y0) to (x1, y1) on the fine navigable grid
        (sampled every ``step_m``; the start point itself is not checked, the agent stands there)."""
        length = math.hypot(x1 - x0, y1 - y0)
        n = max(1, int(math.ceil(length / step_m)))
        t = np.arange(1, n + 1) / n
        i, j = self.fine.to_cell(x0 + t * (x1 - x0), y0 + t * (y1 - y0))
        ok = self.fine.inside(i, j)
        if not ok.all():
            return False
        # Near the start the agent may already stand inside the margin: there the plain grid decides.
        far = t * length > 0.1
        return bool(self.fine_nav[i, j].all() and self.fine_safe[i[far], j[far]].all())

    def is_traversable(self, x_m: float, y_m: float) -> bool:
        i, j = self.cell(x_m, y_m)
        return self.inside(i, j) and bool(self.traversable[i, j])


@dataclass
class DistanceField:
    """Travel distance (metres, slowed near obstacles) from the agent over a cost map; inf = unreachable."""

    costmap: CostMap
    dist_m: np.ndarray
    start_cell: tuple[int, int]

    @classmethod
    def from_agent(cls, costmap: CostMap, x_m: float, y_m: float) -> "DistanceField":
        g = costmap.grid
        si, sj = costmap.cell(x_m, y_m)
        dist = np.full(g.shape, np.inf)
        if not costmap.inside(si, sj):
            return cls(costmap, dist, (si, sj))
        trav = costmap.traversable.copy()
        # The agent may stand closer to an obstacle than the radius (noise, a tight corner): let it
        # leave through free cells around itself so that the field is never empty.
        n = int(math.ceil((costmap.cfg.agent_radius_m + costmap.grid.cell_m) / g.cell_m))
        i0, i1, j0, j1 = max(0, si - n), min(g.rows, si + n + 1), max(0, sj - n), min(g.cols, sj + n + 1)
        trav[i0:i1, j0:j1] |= costmap.free[i0:i1, j0:j1]
        trav[si, sj] = True
        phi = np.ones(g.shape)
        phi[si, sj] = -1.0
        phi = np.ma.MaskedArray(phi, mask=~trav)
        try:
            tt = skfmm.travel_time(phi, costmap.speed, dx=g.cell_m, order=1)
        except ValueError:  # no zero contour reachable (an isolated cell): only the start is reachable
            dist[si, sj] = 0.0
            return cls(costmap, dist, (si, sj))
        dist = np.ma.filled(tt.astype(np.float64), np.inf)
        dist[~trav] = np.inf
        dist[si, sj] = 0.0
        return cls(costmap, dist, (si, sj))

    def at(self, x_m: float, y_m: float) -> float:
        i, j = self.costmap.cell(x_m, y_m)
        return float(self.dist_m[i, j]) if self.costmap.inside(i, j) else math.inf

    def nearest_reachable(self, x_m: float, y_m: float, max_m: float,
                          allowed: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None
                          ) -> tuple[float, float, float] | None:
        """The reachable cell closest (Euclidean) to ``(x_m, y_m)`` within ``max_m``: ``(x, y, travel)``;
        ties go to the shorter travel. ``allowed(xs, ys) -> bool mask`` filters candidate cells (e.g.
        to a room). None when no such cell is that close."""
        g = self.costmap.grid
        ci, cj = self.costmap.cell(x_m, y_m)
        n = int(math.ceil(max_m / g.cell_m)) + 1
        i0, i1, j0, j1 = max(0, ci - n), min(g.rows, ci + n + 1), max(0, cj - n), min(g.cols, cj + n + 1)
        if i0 >= i1 or j0 >= j1:
            return None
        sub = self.dist_m[i0:i1, j0:j1]
        ii, jj = np.nonzero(np.isfinite(sub))
        if ii.size == 0:
            return None
        xs, ys = g.to_world(ii + i0, jj + j0)
        d = np.hypot(xs - x_m, ys - y_m)
        keep = d <= max_m
        if allowed is not None:
            keep &= np.asarray(allowed(xs, ys), dtype=bool)
        if not keep.any():
            return None
        k = np.lexsort((sub[ii, jj][keep], np.round(d[keep], 3)))[0]
        idx = np.flatnonzero(keep)[k]
        return float(xs[idx]), float(ys[idx]), float(sub[ii[idx], jj[idx]])

    def path_to(self, x_m: float, y_m: float, max_cells: int = 20000) -> list[tuple[float, float]] | None:
        """Cell-centre waypoints from the agent to the goal cell (steepest descent), or None if unreachable."""
        g = self.costmap.grid
        i, j = self.costmap.cell(x_m, y_m)
        if not self.costmap.inside(i, j) or not math.isfinite(self.dist_m[i, j]):
            return None
        cells = [(i, j)]
        d = self.dist_m
        for _ in range(max_cells):
            if (i, j) == self.start_cell or d[i, j] <= 0.0:
                break
            best, bi, bj = d[i, j], i, j
            for di, dj in _NEIGHBOURS:
                ni, nj = i + di, j + dj
                if 0 <= ni < g.rows and 0 <= nj < g.cols and d[ni, nj] < best:
                    best, bi, bj = d[ni, nj], ni, nj
            if (bi, bj) == (i, j):
                break
            i, j = bi, bj
            cells.append((i, j))
        cells.reverse()
        xs, ys = g.to_world(np.array([c[0] for c in cells]), np.array([c[1] for c in cells]))
        return list(zip(xs.tolist(), ys.tolist()))


def lookahead_point(path: list[tuple[float, float]], x_m: float, y_m: float, lookahead_m: float,
                    costmap: CostMap | None = None) -> tuple[float, float]:
    """The farthest path point within ``lookahead_m`` of the agent that it can drive to in a straight
    line (on the fine navigable grid when ``costmap`` is given), so that corners are not cut."""
    best = None
    for px, py in path:
        d = math.hypot(px - x_m, py - y_m)
        if d > lookahead_m:
            break
        if d < 1e-6:
            continue
        if costmap is None or costmap.segment_free(x_m, y_m, px, py):
            best = (px, py)
    if best is not None:
        return best
    for px, py in path:   # nothing visible within reach: the first point beyond the agent's cell
        if math.hypot(px - x_m, py - y_m) >= 0.5 * lookahead_m:
            return px, py
    return path[-1]


def action_towards(x_m: float, y_m: float, yaw_rad: float, wx: float, wy: float, costmap: CostMap | None,
                   cfg: MotionConfig = MotionConfig()) -> ActionType:
    """Turn until the waypoint is within the heading tolerance, then go forward.

    A forward that the fine navigable grid says would collide becomes a turn towards the waypoint side,
    and the blocked point is left in ``costmap.predicted_block`` for the caller to avoid next time."""
    err = float(wrap_angle(math.atan2(wy - y_m, wx - x_m) - yaw_rad))
    if abs(err) > cfg.heading_tol_rad:
        return ActionType.TURN_LEFT if err > 0 else ActionType.TURN_RIGHT
    if costmap is not None:
        fx, fy = x_m + cfg.forward_m * math.cos(yaw_rad), y_m + cfg.forward_m * math.sin(yaw_rad)
        if not costmap.segment_free(x_m, y_m, fx, fy):
            costmap.predicted_block = (fx, fy)
            return ActionType.TURN_LEFT if err >= 0 else ActionType.TURN_RIGHT
    return ActionType.FORWARD


def turn_towards(x_m: float, y_m: float, yaw_rad: float, tx: float, ty: float,
                 cfg: MotionConfig = MotionConfig()) -> ActionType | None:
    """A turn that brings ``(tx, ty)`` into the heading tolerance, or None when it already is."""
    err = float(wrap_angle(math.atan2(ty - y_m, tx - x_m) - yaw_rad))
    if abs(err) <= cfg.heading_tol_rad:
        return None
    return ActionType.TURN_LEFT if err > 0 else ActionType.TURN_RIGHT


@dataclass
class StuckMonitor:
    """Remembers where forwards failed (collisions the map did not show) and for how long in a row.

    Marks are not forever: one 0.12 m disk, inflated by the body's radius, can close a doorway, and what
    stopped a forward once (a map a cell too generous, a pose estimate off by a few cm) may not stop it
    again. A mark expires ``blocked_ttl_steps`` steps after it was made, and :meth:`forget` drops them
    all (when exploration has nothing left, everything behind a mark deserves another try).
    """

    cfg: MotionConfig = field(default_factory=MotionConfig)
    marks: list[tuple[float, float, int]] = field(default_factory=list)   # (x_m, y_m, step made)
    steps: int = 0
    consecutive: int = 0
    total: int = 0
    recoveries: int = 0
    _recovery_left: int = 0
    _last: tuple[float, float, float, ActionType] | None = None

    @property
    def blocked_xy(self) -> list[tuple[float, float]]:
        """Positions of the marks still in force, m."""
        return [(x, y) for x, y, _ in self.marks]

    def mark(self, x_m: float, y_m: float) -> None:
        self.marks.append((x_m, y_m, self.steps))
        if len(self.marks) > 400:
            self.marks = self.marks[-400:]

    def forget(self) -> int:
        """Drop every mark; returns how many there were."""
        n, self.marks = len(self.marks), []
        return n

    def update(self, x_m: float, y_m: float, yaw_rad: float) -> bool:
        """Call with the new pose before deciding (once per step); True when the previous forward was
        blocked."""
        self.steps += 1
        ttl = self.cfg.blocked_ttl_steps
        self.marks = [m for m in self.marks if self.steps - m[2] <= ttl]
        stuck = False
        if self._last is not None and self._last[3] is ActionType.FORWARD:
            lx, ly, lyaw, _ = self._last
            if math.hypot(x_m - lx, y_m - ly) < self.cfg.stuck_move_m:
                stuck = True
                self.consecutive += 1
                self.total += 1
                d = self.cfg.forward_m * 0.8 + self.cfg.agent_radius_m * 0.5
                self.mark(lx + d * math.cos(lyaw), ly + d * math.sin(lyaw))
            else:
                self.consecutive = 0
        self._last = (x_m, y_m, yaw_rad, ActionType.STOP)
        return stuck

    def record(self, action: ActionType) -> None:
        if self._last is not None:
            self._last = (self._last[0], self._last[1], self._last[2], action)

    def recovery_action(self) -> ActionType | None:
        """After repeated blocked forwards, a few turns away (alternating sides between recoveries)
        before planning again around the cells now marked blocked."""
        if self.consecutive >= 3 and self._recovery_left == 0:
            self._recovery_left = self.cfg.recovery_turns
            self.consecutive = 0
            self.recoveries += 1
        if self._recovery_left > 0:
            self._recovery_left -= 1
            return ActionType.TURN_LEFT if self.recoveries % 2 == 1 else ActionType.TURN_RIGHT
        return None
