"""Sample messages of every type, shared by the contract tests."""

from __future__ import annotations

import numpy as np
import pytest

from services.common import messages as m
from services.common.geometry import camera_pose

H, W = 480, 640


def sample_messages() -> list[tuple[m.Message, dict[str, np.ndarray]]]:
    rng = np.random.default_rng(0)
    cam = m.CameraInfo(width_px=W, height_px=H, fx_px=388.0, fy_px=388.0, cx_px=319.5, cy_px=239.5)
    grid = m.GridInfo(origin_x_m=-5.0, origin_y_m=-4.0, cell_m=0.05, rows=120, cols=200)
    goal = m.ParsedGoal(
        target="dresser", caption="the white dresser with a mirror on top, next to the bed",
        intrinsic=m.Intrinsic(color="white"),
        questions=[m.AttributeQuestion(atype="color", q="Is the dresser white?"),
                   m.AttributeQuestion(atype="color", q="Is this dresser white in colour?")],
        context={"dresser": ["dresser"], "mirror": ["a mirror"], "bed": ["the bed"]},
        relations=[m.Relation(ref="dresser", tgt="mirror", rtype="above"),
                   m.Relation(ref="bed", tgt="dresser", rtype="near")])
    rgb = rng.integers(0, 255, (H, W, 3), dtype=np.uint8)
    depth = rng.integers(500, 5000, (H, W)).astype(np.uint16)
    masks = np.zeros((2, H, W), np.uint8)
    masks[0, 10:50, 20:90] = 1
    masks[1, 200:300, 100:400] = 1
    sim = rng.random((H, W)).astype(np.float16)
    nav = (rng.random((120, 200)) > 0.5).astype(np.uint8)
    inst = m.InstanceSummary(id=3, category="bed", center_m=[1.0, 2.0, 0.3], height_m=0.6, n_views=4)
    return [
        (m.Frame(episode_id="ep1", step=3, robot="r0", camera=cam, pose=m.Pose2D(x_m=1, y_m=2, yaw_rad=0.5),
                 T_world_cam=camera_pose(1, 2, 0.5, 0.88).tolist(), camera_height_m=0.88),
         {"rgb": rgb, "depth": depth}),
        (m.Detections(episode_id="ep1", step=3, robot="r0", backend="sim", caption=goal.caption,
                      detections=[m.Detection(label="bed", score=0.9, bbox_xyxy_px=[100, 200, 399, 299],
                                              mask_index=1, confirmed=True, confirm_score=0.95,
                                              confirm_source="coco"),
                                  m.Detection(label="mirror", score=0.5, bbox_xyxy_px=[20, 10, 89, 49],
                                              mask_index=0, confirmed=False)]),
         {"masks": masks, "similarity": sim}),
        (m.SimilarityImage(episode_id="ep1", step=3, caption=goal.caption, backend="sim"), {"similarity": sim}),
        (goal, {}),
        (m.ActiveGoal(goal_id="g1", episode_id="ep1", robot="r0", parsed=goal), {}),
        (m.MapState(episode_id="ep1", step=3, robot="r0", grid=grid, pose=m.Pose2D(x_m=0, y_m=0, yaw_rad=0),
                    frontiers=[m.Frontier(id=0, x_m=1.0, y_m=1.5, size_cells=30, value=0.4)],
                    instances=[inst], rooms=[m.Room(id=0, area_m2=12.0, centroid_m=[1.0, 1.0])]),
         {"navigable": nav, "rooms": np.full((120, 200), -1, np.int32)}),
        (m.MapLayer(episode_id="ep1", step=3, robot="r0", layer="value", grid=grid),
         {"data": rng.random((120, 200)).astype(np.float16)}),
        (m.Action(episode_id="ep1", step=3, robot="r0", action="forward", goal_id="g1"), {}),
        (m.EpisodeStatus(episode_id="ep1", step=3, robot="r0", state="verifying", goal_id="g1", candidate_id=3,
                         rejections=[m.Rejection(instance_id=1, category="dresser", reason="color: all No",
                                                 step=2)]), {}),
        (m.EpisodeResult(episode_id="ep1", robot="r0", success=True, spl=0.8, outcome="success", steps=120,
                         path_length_m=10.0, geodesic_start_m=8.0, final_distance_m=0.1, success_radius_m=0.25,
                         max_steps=500), {}),
        (m.VQARequest(robot="r0", episode_id="ep1", step=3, kind="attribute", category="dresser",
                      question="Is the dresser white?", atype="color", value="white",
                      bbox_xyxy_px=[1, 2, 30, 40]), {"mask": masks[0]}),
        (m.VQAReply(kind="attribute", score_0_15=12, verdict="yes", backend="sim"), {}),
        (m.SimTruth(episode_id="ep1", step=3, robot="r0",
                    objects=[m.TruthObject(instance_id=4, category="bed", color="white", center_m=[1, 2, 0.3],
                                           size_m=[2, 1.6, 0.6])]),
         {"instance_ids": rng.integers(0, 10, (H, W)).astype(np.int32)}),
        (m.Health(service="mapping", status="ok", ready=True, checks={"bus": True}), {}),
        (m.PlannerOptions(mode="vlfm", verify_extrinsic=False), {}),
    ]


@pytest.fixture
def samples() -> list[tuple[m.Message, dict[str, np.ndarray]]]:
    return sample_messages()
