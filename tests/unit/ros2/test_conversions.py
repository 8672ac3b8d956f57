"""Map layers -> OccupancyGrid, instances -> MarkerArray, status -> JSON, goal strings -> POST bodies."""

from __future__ import annotations

import json

import numpy as np
import pytest

from services.common.messages import EpisodeState, EpisodeStatus, GridInfo, InstanceSummary, Rejection
from services.ros2 import cdr, maps, markers
from services.ros2.goals import goal_body
from tests.helpers import eventually


def test_occupancy_values_and_axes() -> None:
    obstacle = np.zeros((3, 4), np.uint8)
    explored = np.zeros((3, 4), np.uint8)
    explored[0, :] = 1
    obstacle[0, 3] = 1      # row 0 (lowest y), column 3 (largest x)
    obstacle[2, 0] = 1      # an obstacle outside the explored area stays an obstacle
    cells = maps.occupancy(obstacle, explored)
    assert cells.dtype == np.int8
    assert cells.tolist() == [[0, 0, 0, 100], [-1, -1, -1, -1], [100, -1, -1, -1]]
    grid = GridInfo(origin_x_m=-1.0, origin_y_m=2.0, cell_m=0.05, rows=3, cols=4)
    msg = maps.grid_message(cells, grid, 12.25, "odom")
    assert (msg.info.width, msg.info.height, msg.info.resolution) == (4, 3, 0.05)
    assert (msg.info.origin.position.x, msg.info.origin.position.y, msg.info.origin.orientation.w) == (-1.0, 2.0, 1.0)
    assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (12, 250_000_000, "odom")
    # data[i * width + j] is the cell at x = origin + j * res, y = origin + i * res: no flip.
    assert msg.data[3] == 100 and msg.data[2 * 4] == 100
    back = cdr.decode(cdr.encode(msg, cdr.OCCUPANCY_GRID), cdr.OCCUPANCY_GRID)
    assert np.array_equal(maps.cells_of(back), cells)
    with pytest.raises(ValueError):
        maps.occupancy(obstacle, explored[:2])
    with pytest.raises(ValueError):
        maps.grid_message(cells.astype(np.int16), grid, 0.0, "odom")
    with pytest.raises(ValueError):
        maps.grid_message(cells[:2], grid, 0.0, "odom")


def test_value_scaled_to_percent_unknown_where_unexplored() -> None:
    value = np.array([[0.0, 0.5, 1.0, 2.0], [np.nan, 0.25, 0.0, 0.0]], np.float16)
    explored = np.array([[1, 1, 1, 1], [1, 1, 0, 0]], np.uint8)
    assert maps.value_cells(value, explored).tolist() == [[0, 50, 100, 100], [-1, 25, -1, -1]]
    assert maps.value_cells(value).tolist()[1][:2] == [-1, 25]
    with pytest.raises(ValueError):
        maps.value_cells(value, explored[:1])
    with pytest.raises(ValueError):
        maps.value_cells(value, value_max=0.0)


def _inst(i: int, confirmed: bool = True) -> InstanceSummary:
    return InstanceSummary(id=i, category="bed", center_m=[1.0, 2.0, 0.4], height_m=0.8, confirmed=confirmed)


def test_markers_namespaces_and_reasons() -> None:
    status = EpisodeStatus(episode_id="e", step=3, robot="r0", state=EpisodeState.VERIFYING, candidate_id=2,
                           rejections=[Rejection(instance_id=3, category="bed", reason="not white", step=2)])
    arr = markers.instance_markers([_inst(1), _inst(2), _inst(3), _inst(4, confirmed=False)], 5.0, "odom", status)
    ms = arr.markers
    assert ms[0].action == 3                       # DELETEALL first: merged-away instances vanish
    cubes = {m.id // 2: m for m in ms[1:] if m.type == 1}
    labels = {m.id // 2: m for m in ms[1:] if m.type == 9}
    assert {i: m.ns for i, m in cubes.items()} == {1: "instances", 2: "target", 3: "rejected", 4: "candidates"}
    assert labels[3].text == "bed #3: not white" and labels[1].text == "bed #1"
    assert (cubes[1].pose.position.x, cubes[1].pose.position.z, cubes[1].scale.z) == (1.0, 0.4, 0.8)
    assert all(m.header.frame_id == "odom" and m.pose.orientation.w == 1.0 for m in ms[1:])
    back = cdr.decode(cdr.encode(arr, cdr.MARKER_ARRAY), cdr.MARKER_ARRAY)
    assert len(back.markers) == 9
    assert [m.ns for m in markers.instance_markers([_inst(1)], 0.0, "odom").markers[1:]] == ["instances"] * 2


def test_status_json() -> None:
    status = EpisodeStatus(episode_id="e", step=3, robot="r0", state=EpisodeState.EXPLORING, goal_id="g1")
    d = json.loads(markers.status_text(status))
    assert d["state"] == "exploring" and d["goal_id"] == "g1" and d["step"] == 3


def test_goal_bodies() -> None:
    assert goal_body("  find the white bed ", "r0") == {"text": "find the white bed", "robot": "r0"}
    assert goal_body('{"text": "a bed", "target": "bed"}', "r0") == {"text": "a bed", "target": "bed", "robot": "r0"}
    # The robot is always the adapter's own, whatever the message says.
    with pytest.raises(ValueError, match="unknown goal fields"):
        goal_body('{"text": "a bed", "robot": "other"}', "r0")
    for bad in ("", "   ", "{not json", "x" * 9000):
        with pytest.raises(ValueError):
            goal_body(bad, "r0")


def test_goal_forwarder_keeps_the_newest_when_the_planner_is_slow() -> None:
    import threading

    import httpx

    from services.ros2.goals import GoalForwarder

    gate, seen = threading.Event(), []

    def post(body: dict) -> int:
        gate.wait(5.0)
        seen.append(body["text"])
        if body["text"] == "unreachable":
            raise httpx.ConnectError("planner down")
        return 201 if body["text"] != "bad" else 422

    fwd = GoalForwarder(post, maxsize=2)
    try:
        fwd.submit({"text": "first"})
        eventually(lambda: fwd._q.qsize() == 0, "the thread took the first goal and waits in post")
        for t in ("a", "b", "bad"):
            fwd.submit({"text": t})                              # "a" is pushed out by "bad"
        gate.set()
        eventually(lambda: fwd.posted + fwd.failed == 4, "every goal posted or counted as failed")
        assert seen == ["first", "b", "bad"]
        assert (fwd.posted, fwd.failed, fwd.last_status) == (2, 2, 422)
        fwd.submit({"text": "unreachable"})     # a planner that cannot be reached: counted, the thread lives on
        eventually(lambda: fwd.failed == 3, "the unreachable planner counted")
        fwd.submit({"text": "after"})
        eventually(lambda: fwd.posted == 3, "a goal posted after the failure")
    finally:
        gate.set()
        fwd.close()
