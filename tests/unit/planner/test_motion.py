"""Point-goal planner: reaches goals on building-like grids with discrete actions and no collisions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import ndimage

from services.common.geometry import GridSpec
from services.common.messages import ActionType
from services.planner.motion import (CostMap, DistanceField, MotionConfig, StuckMonitor, action_towards,
                                     lookahead_point)

CELL = 0.05
TRUE_RADIUS_M = 0.15   # the simulated body; the planner plans with its (larger) configured radius


def building(seed: int) -> tuple[np.ndarray, GridSpec]:
    """Two rooms side by side, 0.1 m walls, a 0.9 m doorway, a few boxes of furniture."""
    rng = np.random.default_rng(seed)
    grid = GridSpec(0.0, 0.0, CELL, 120, 200)            # 6 m x 10 m
    free = np.ones(grid.shape, bool)
    free[:2, :] = free[-2:, :] = False
    free[:, :2] = free[:, -2:] = False
    wall_j = 100
    free[:, wall_j - 1:wall_j + 1] = False
    door_i = int(rng.integers(20, 80))
    free[door_i:door_i + 18, wall_j - 1:wall_j + 1] = True
    for _ in range(6):
        i, j = int(rng.integers(10, 100)), int(rng.integers(10, 180))
        if abs(j - wall_j) < 14:
            continue
        free[i:i + int(rng.integers(6, 16)), j:j + int(rng.integers(6, 16))] = False
    return free, grid


def clearance_ok(free: np.ndarray, grid: GridSpec, x: float, y: float) -> bool:
    dist = ndimage.distance_transform_edt(free) * CELL
    i, j = grid.to_cell(x, y)
    return bool(grid.inside(i, j)) and dist[int(i), int(j)] >= TRUE_RADIUS_M


def simulate(free: np.ndarray, grid: GridSpec, start, goal, max_steps: int = 400):
    dist = ndimage.distance_transform_edt(free) * CELL
    cfg = MotionConfig()
    x, y, yaw = start
    stuck = StuckMonitor(cfg)
    collisions = 0
    for step in range(max_steps):
        stuck.update(x, y, yaw)
        cm = CostMap(free, grid, cfg, blocked_xy=stuck.blocked_xy)
        field = DistanceField.from_agent(cm, x, y)
        near = field.nearest_reachable(goal[0], goal[1], 0.5)
        assert near is not None, "goal unreachable"
        if math.hypot(x - near[0], y - near[1]) < 0.25:
            return step, collisions
        path = field.path_to(near[0], near[1])
        wx, wy = lookahead_point(path, x, y, cfg.lookahead_m)
        act = action_towards(x, y, yaw, wx, wy, cm, cfg)
        stuck.record(act)
        if act is ActionType.TURN_LEFT:
            yaw += cfg.turn_rad
        elif act is ActionType.TURN_RIGHT:
            yaw -= cfg.turn_rad
        elif act is ActionType.FORWARD:
            nx, ny = x + cfg.forward_m * math.cos(yaw), y + cfg.forward_m * math.sin(yaw)
            ok = True
            for t in np.linspace(0, 1, 6):
                i, j = grid.to_cell(x + t * (nx - x), y + t * (ny - y))
                if not grid.inside(i, j) or dist[int(i), int(j)] < TRUE_RADIUS_M:
                    ok = False
            if ok:
                x, y = nx, ny
            else:
                collisions += 1
    return None, collisions


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_reaches_goal_through_the_doorway_without_collisions(seed: int) -> None:
    free, grid = building(seed)
    rng = np.random.default_rng(100 + seed)

    def sample(x0: float, x1: float):
        while True:
            x, y = rng.uniform(x0, x1), rng.uniform(0.5, 5.5)
            if clearance_ok(free, grid, x, y) and ndimage.distance_transform_edt(free)[grid.to_cell(x, y)] * CELL > 0.3:
                return x, y

    sx, sy = sample(0.5, 4.0)
    gx, gy = sample(6.0, 9.5)
    steps, collisions = simulate(free, grid, (sx, sy, float(rng.uniform(-3, 3))), (gx, gy))
    assert steps is not None, "goal not reached within 400 steps"
    assert collisions == 0
    # Not absurdly long: within 2.5x of the straight-line count of forwards plus turns.
    assert steps < 2.5 * math.hypot(gx - sx, gy - sy) / 0.25 + 40


def test_distance_field_is_geodesic_and_blocks_walls() -> None:
    free, grid = building(0)
    cm = CostMap(free, grid)
    field = DistanceField.from_agent(cm, 2.0, 3.0)
    assert field.at(2.0, 3.0) == 0.0
    straight = math.hypot(8.0 - 2.0, 0.0)
    assert field.at(8.0, 3.0) >= straight - 0.2          # never shorter than straight-line
    assert not math.isfinite(field.at(5.0, 0.02))       # the outer wall
    sealed = free.copy()
    sealed[:, 99:101] = False
    f2 = DistanceField.from_agent(CostMap(sealed, grid), 2.0, 3.0)
    assert not math.isfinite(f2.at(8.0, 3.0)) and f2.path_to(8.0, 3.0) is None


def test_unknown_space_is_not_an_obstacle_for_clearance() -> None:
    grid = GridSpec(0.0, 0.0, CELL, 60, 60)
    nav = np.zeros(grid.shape, bool)
    nav[:, :30] = True
    explored = nav.copy()             # right half unknown, not a wall
    cm = CostMap(nav, grid, explored=explored)
    assert cm.is_traversable(1.42, 1.5)   # next to unknown space, still drivable
    cm2 = CostMap(nav, grid)              # without the explored layer unknown counts as obstacle
    assert not cm2.is_traversable(1.42, 1.5)


def test_stuck_monitor_marks_the_cell_ahead_and_recovers() -> None:
    st = StuckMonitor()
    st.update(1.0, 1.0, 0.0)
    for _ in range(3):
        st.record(ActionType.FORWARD)
        assert st.update(1.0, 1.0, 0.0) is True or st.consecutive == 0
    assert st.consecutive == 3 and len(st.blocked_xy) == 3
    bx, by = st.blocked_xy[0]
    assert bx > 1.0 and abs(by - 1.0) < 1e-9
    turns = [st.recovery_action() for _ in range(4)]
    assert turns[:3] == [ActionType.TURN_LEFT] * 3 and turns[3] is None   # bounded, then re-plan
    st.record(ActionType.FORWARD)
    assert st.update(1.25, 1.0, 0.0) is False and st.consecutive == 0


def test_action_turns_towards_the_waypoint() -> None:
    assert action_towards(0, 0, 0.0, 1, 0, None) is ActionType.FORWARD
    assert action_towards(0, 0, 0.0, 0, 1, None) is ActionType.TURN_LEFT
    assert action_towards(0, 0, 0.0, 0, -1, None) is ActionType.TURN_RIGHT
    assert action_towards(0, 0, math.pi, 1, 0.01, None) in (ActionType.TURN_LEFT, ActionType.TURN_RIGHT)


def test_blocked_points_close_the_fine_grid_too() -> None:
    grid = GridSpec(0.0, 0.0, CELL, 40, 40)
    nav = np.ones(grid.shape, bool)
    assert CostMap(nav, grid).segment_free(1.0, 1.0, 1.25, 1.0)
    cm = CostMap(nav, grid, blocked_xy=[(1.2, 1.0)])
    assert not cm.segment_free(1.0, 1.0, 1.25, 1.0)
    assert not cm.is_traversable(1.2, 1.0) and cm.is_traversable(1.0, 1.6)


def test_blocked_marks_expire() -> None:
    st = StuckMonitor(MotionConfig(blocked_ttl_steps=5))
    st.update(1.0, 1.0, 0.0)
    st.mark(1.3, 1.0)
    for _ in range(5):
        st.update(1.0, 1.0, 0.0)
    assert st.blocked_xy == [(1.3, 1.0)]                  # still in force after 5 steps
    st.update(1.0, 1.0, 0.0)
    assert st.blocked_xy == []                            # re-tested from the 6th on
    st.mark(2.0, 2.0)
    assert st.forget() == 1 and st.blocked_xy == []


def test_block_pooling_matches_the_plain_block_mean_and_max() -> None:
    from services.planner.motion import CostMap

    rng = np.random.default_rng(1)
    for shape in [(301, 341), (7, 5), (64, 64)]:
        a = rng.random(shape) > 0.4
        for f in (1, 2, 3):
            r, c = a.shape
            pad = np.pad(a.astype(np.float32), ((0, (-r) % f), (0, (-c) % f)))
            blocks = pad.reshape(pad.shape[0] // f, f, pad.shape[1] // f, f)
            np.testing.assert_allclose(CostMap._pool(a, f, "mean"), blocks.mean(axis=(1, 3)), atol=1e-6)
            np.testing.assert_array_equal(CostMap._pool(a, f, "max"), blocks.max(axis=(1, 3)) > 0)
