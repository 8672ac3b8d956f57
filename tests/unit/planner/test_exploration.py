"""Frontier policy: initial look, value vs nearest, the once-only room override, blacklisting."""

from __future__ import annotations

import math

from services.common.messages import Frontier
from services.planner.exploration import ExplorationConfig, Explorer


def fr(i: int, x: float, y: float, value: float, room: int = -1) -> Frontier:
    return Frontier(id=i, x_m=x, y_m=y, size_cells=10, value=value, room_id=room)


def euclid(agent=(0.0, 0.0), unreachable=()):
    def reach(x: float, y: float):
        if any(math.hypot(x - ux, y - uy) < 0.1 for ux, uy in unreachable):
            return math.inf, None
        return math.hypot(x - agent[0], y - agent[1]), (x, y)
    return reach


def test_initial_look_is_twelve_turns() -> None:
    ex = Explorer()
    assert sum(ex.look_turn() for _ in range(20)) == 12 and not ex.looking


def test_value_mode_picks_highest_value_nearest_mode_nearest() -> None:
    fs = [fr(0, 1, 0, 0.2), fr(1, 5, 0, 0.9), fr(2, 3, 0, 0.5)]
    g = Explorer(ExplorationConfig(mode="value")).choose(fs, euclid(), (0, 0), 0)
    assert (g.x_m, g.reason) == (5, "highest-value frontier")
    g = Explorer(ExplorationConfig(mode="nearest")).choose(fs, euclid(), (0, 0), 0)
    assert g.x_m == 1


def test_goal_is_kept_until_reached_or_clearly_beaten() -> None:
    ex = Explorer()
    fs = [fr(0, 5, 0, 0.5), fr(1, -5, 0, 0.4)]
    assert ex.choose(fs, euclid(), (0, 0), 0).x_m == 5
    fs2 = [fr(0, 5, 0, 0.5), fr(1, -5, 0, 0.53)]   # within the switch margin: keep
    assert ex.choose(fs2, euclid((1, 0)), (1, 0), 1).x_m == 5
    fs3 = [fr(0, 5, 0, 0.5), fr(1, -5, 0, 0.8)]    # clearly better: switch
    assert ex.choose(fs3, euclid((1, 0)), (1, 0), 2).x_m == -5
    # reached: a new goal is chosen
    assert ex.choose([fr(0, 5, 0, 0.5), fr(1, -5, 0, 0.8)], euclid((-4.8, 0)), (-4.8, 0), 3).x_m == 5


def test_room_override_fires_exactly_once() -> None:
    ex = Explorer()
    fs = [fr(0, 8, 0, 0.9, room=1), fr(1, 2, 1, 0.1, room=4), fr(2, 3, 3, 0.2, room=4)]
    g = ex.choose(fs, euclid(), (0, 0), 0, override_room=4)
    assert g.override and g.x_m == 2 and ex.override_used        # nearest frontier of room 4
    g = ex.choose(fs, euclid((2, 1)), (2, 1), 5, override_room=4)  # reached: flag consumed
    assert not g.override and g.x_m == 8
    ex.goal = None
    g = ex.choose(fs, euclid((2, 1)), (2, 1), 6, override_room=4)  # asked again: value policy
    assert not g.override and g.x_m == 8


def test_override_needs_a_frontier_in_that_room_and_can_be_switched_off() -> None:
    fs = [fr(0, 8, 0, 0.9, room=1)]
    ex = Explorer()
    assert not ex.choose(fs, euclid(), (0, 0), 0, override_room=4).override and not ex.override_used
    ex = Explorer(ExplorationConfig(room_override=False))
    fs = [fr(0, 8, 0, 0.9, room=1), fr(1, 2, 1, 0.1, room=4)]
    assert ex.choose(fs, euclid(), (0, 0), 0, override_room=4).x_m == 8


def test_unreachable_frontier_is_blacklisted_after_k_tries() -> None:
    ex = Explorer(ExplorationConfig(max_tries=3))
    fs = [fr(0, 5, 0, 0.9), fr(1, 1, 0, 0.1)]
    reach = euclid(unreachable=[(5, 0)])
    for step in range(3):
        assert ex.choose(fs, reach, (0, 0), step).x_m == 1
        ex.goal = None
    assert ex.blacklisted(5, 0) and not ex.blacklisted(1, 0)
    assert ex.choose(fs, euclid(), (0, 0), 4).x_m == 1   # even reachable again, it stays blacklisted


def test_stalled_goal_costs_tries() -> None:
    ex = Explorer(ExplorationConfig(max_tries=2, stall_steps=5))
    fs = [fr(0, 5, 0, 0.9), fr(1, -3, 0, 0.2)]
    step = 0
    while not ex.blacklisted(5, 0) and step < 50:
        ex.choose(fs, euclid((0, 0)), (0, 0), step)  # the agent never gets closer
        step += 1
    assert ex.blacklisted(5, 0) and step < 20
    assert ex.choose(fs, euclid(), (0, 0), step).x_m == -3


def test_no_frontier_left() -> None:
    assert Explorer().choose([], euclid(), (0, 0), 0) is None
