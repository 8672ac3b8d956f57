"""ROS 2 Image/CameraInfo/Odometry -> Frame: conversions, pairing, and every refusal."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.common.geometry import camera_pose
from services.common.messages import DepthEncoding
from services.ros2 import cdr
from services.ros2.frames import FrameAssembler, Refused, StepPacer, camera_of, depth_of, pose_of, rgb_of
from services.ros2.settings import Settings

W, H = 16, 12
LATER = 1e12     # a monotonic time long after every arrival: no set is held back any more


def image(encoding: str, arr: np.ndarray, t_s: float = 10.0, pad: int = 0, bigendian: bool = False):
    img = cdr.zero(cdr.IMAGE)
    cdr.set_stamp(img.header, t_s, "camera_color_optical_frame")
    img.height, img.width = arr.shape[:2]
    img.encoding, img.is_bigendian = encoding, int(bigendian)
    rows = np.ascontiguousarray(arr).view(np.uint8).reshape(arr.shape[0], -1)
    rows = np.concatenate([rows, np.zeros((rows.shape[0], pad), np.uint8)], axis=1)
    img.step = rows.shape[1]
    img.data = rows.reshape(-1).copy()
    return img


def info(w: int = W, h: int = H, fx: float = 20.0, d: list[float] | None = None):
    msg = cdr.zero(cdr.CAMERA_INFO)
    msg.width, msg.height = w, h
    msg.k = np.array([fx, 0, 7.5, 0, fx, 5.5, 0, 0, 1], np.float64)
    msg.d = np.array(d or [0.0] * 5, np.float64)
    return msg


def odom(x: float, y: float, yaw: float, t_s: float = 10.0):
    msg = cdr.zero(cdr.ODOMETRY)
    cdr.set_stamp(msg.header, t_s, "odom")
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    msg.pose.pose.orientation.z, msg.pose.pose.orientation.w = math.sin(yaw / 2), math.cos(yaw / 2)
    return msg


def rgb_img() -> np.ndarray:
    a = np.zeros((H, W, 3), np.uint8)
    a[..., 0], a[..., 2] = 200, 10
    return a


def depth_mm() -> np.ndarray:
    return np.full((H, W), 1500, np.uint16)


def test_colour_encodings_and_row_padding() -> None:
    a = rgb_img()
    assert np.array_equal(rgb_of(image("rgb8", a, pad=4), 10_000), a)
    bgr = rgb_of(image("bgr8", a[..., ::-1].copy()), 10_000)
    assert np.array_equal(bgr, a) and bgr.flags["C_CONTIGUOUS"]
    with pytest.raises(Refused) as e:
        rgb_of(image("rgba8", np.zeros((H, W, 4), np.uint8)), 10_000)
    assert e.value.reason == "encoding"
    with pytest.raises(Refused) as e:
        rgb_of(image("rgb8", a), W * H - 1)
    assert e.value.reason == "too_large"
    short = image("rgb8", a)
    short.data = short.data[:-1]
    with pytest.raises(Refused) as e:
        rgb_of(short, 10_000)
    assert e.value.reason == "malformed"
    narrow = image("rgb8", a)
    narrow.step = W * 3 - 1
    with pytest.raises(Refused) as e:
        rgb_of(narrow, 10_000)
    assert e.value.reason == "malformed"


def test_depth_units_byte_order_and_no_returns() -> None:
    d, enc = depth_of(image("16UC1", depth_mm()), 10_000)
    assert enc is DepthEncoding.UINT16_MM and d.dtype == np.uint16 and int(d[0, 0]) == 1500
    big = image("16UC1", depth_mm().astype(">u2"), bigendian=True)
    assert int(depth_of(big, 10_000)[0][3, 3]) == 1500
    m = np.full((H, W), 1.5, np.float32)
    m[0, 0], m[0, 1], m[0, 2] = np.nan, np.inf, -1.0
    d, enc = depth_of(image("32FC1", m), 10_000)
    assert enc is DepthEncoding.FLOAT32_M and d[0, :3].tolist() == [0.0, 0.0, 0.0] and d[5, 5] == np.float32(1.5)
    for enc_name, arr in (("16UC1", np.full((H, W), 2, np.uint16)), ("32FC1", np.full((H, W), 1500.0, np.float32))):
        with pytest.raises(Refused) as e:
            depth_of(image(enc_name, arr), 10_000)
        assert e.value.reason == "depth_unit", enc_name
    with pytest.raises(Refused) as e:
        depth_of(image("rgb8", rgb_img()), 10_000)
    assert e.value.reason == "encoding"
    # An image with no return at all is a valid (empty) view, not a unit error.
    assert not depth_of(image("16UC1", np.zeros((H, W), np.uint16)), 10_000)[0].any()


def test_camera_info_and_pose() -> None:
    s = Settings()
    cam = camera_of(info(), s)
    assert (cam.width_px, cam.height_px, cam.fx_px, cam.fy_px, cam.cx_px, cam.cy_px) == (W, H, 20.0, 20.0, 7.5, 5.5)
    with pytest.raises(Refused) as e:
        camera_of(info(d=[0.1, 0, 0, 0, 0]), s)
    assert e.value.reason == "distortion"
    with pytest.raises(Refused) as e:
        camera_of(info(fx=0.0), s)
    assert e.value.reason == "camera_info"
    p = pose_of(odom(1.0, -2.0, 2.0))
    assert (p.x_m, p.y_m) == (1.0, -2.0) and p.yaw_rad == pytest.approx(2.0)
    with pytest.raises(Refused) as e:
        pose_of(odom(float("nan"), 0.0, 0.0))
    assert e.value.reason == "malformed"


def _assembler(**kw) -> FrameAssembler:
    return FrameAssembler("r0", Settings(**kw), "ep-1")


def _feed(a: FrameAssembler, t_color: float = 10.0, t_depth: float = 10.01, t_pose: float = 10.02) -> None:
    a.on_camera_info(info())
    a.on_odometry(odom(1.0, 2.0, 0.5, t_pose))
    a.on_depth(image("16UC1", depth_mm(), t_depth))
    a.on_color(image("rgb8", rgb_img(), t_color))


def test_a_synchronised_set_makes_a_frame() -> None:
    a = _assembler(camera_height_m=0.9)
    _feed(a)
    frame, arrays = a.frame(4)
    assert (frame.episode_id, frame.step, frame.robot, frame.camera.width_px) == ("ep-1", 4, "r0", W)
    assert (frame.pose.x_m, frame.pose.y_m) == (1.0, 2.0) and frame.pose.yaw_rad == pytest.approx(0.5)
    assert np.allclose(frame.T_world_cam, camera_pose(1.0, 2.0, 0.5, 0.9))
    assert arrays["rgb"].shape == (H, W, 3) and arrays["depth"].dtype == np.uint16
    frame.check_arrays({k: v.shape for k, v in arrays.items()})
    # The colour image is used up: the same set is never sent twice.
    assert not a.has_new()
    with pytest.raises(Refused):
        a.frame(5, now_s=LATER)


def test_nearest_depth_and_pose_are_picked() -> None:
    a = _assembler()
    a.on_camera_info(info())
    for t in (9.0, 10.0, 11.0):
        a.on_odometry(odom(t, 0.0, 0.0, t))
        a.on_depth(image("16UC1", np.full((H, W), int(t * 100), np.uint16), t))
    a.on_color(image("rgb8", rgb_img(), 10.0))
    frame, arrays = a.frame(0)
    assert frame.pose.x_m == 10.0 and int(arrays["depth"][0, 0]) == 1000


@pytest.mark.parametrize("case, reason", [
    ("no_info", "no_camera_info"), ("no_depth", "no_depth"), ("skew", "unsynced"), ("no_pose", "no_pose"),
    ("stale", "stale_pose"), ("colour_size", "size"), ("depth_size", "size")])
def test_each_bad_set_is_refused_with_its_reason(case: str, reason: str) -> None:
    a = _assembler(stamp_skew_max_s=0.05, pose_skew_max_s=0.1)
    if case != "no_info":
        a.on_camera_info(info(w=W + 2) if case == "colour_size" else info())
    if case != "no_pose":
        a.on_odometry(odom(0.0, 0.0, 0.0, 10.5 if case == "stale" else 10.0))
    if case != "no_depth":
        dm = np.full((H, W + 2) if case == "depth_size" else (H, W), 1500, np.uint16)
        a.on_depth(image("16UC1", dm, 10.2 if case == "skew" else 10.0))
    a.on_color(image("rgb8", rgb_img(), 10.0))
    with pytest.raises(Refused) as e:
        a.frame(0, now_s=LATER)
    assert e.value.reason == reason


def test_a_colour_image_waits_for_partners_still_on_their_way() -> None:
    a = _assembler(sync_wait_s=0.2)
    a.on_camera_info(info())
    a.on_odometry(odom(0.0, 0.0, 0.0, 10.0))
    a.on_depth(image("16UC1", depth_mm(), 9.0))            # an old depth only
    a.on_color(image("rgb8", rgb_img(), 10.0), received_s=100.0)
    assert a.frame(0, now_s=100.1) is None and a.has_new()  # held, not refused
    a.on_depth(image("16UC1", depth_mm(), 10.01))
    frame, _ = a.frame(0, now_s=100.15)
    assert frame.step == 0
    # Its partner never comes: refused once the wait is over.
    a.on_color(image("rgb8", rgb_img(), 12.0), received_s=200.0)
    assert a.frame(1, now_s=200.1) is None
    with pytest.raises(Refused) as e:
        a.frame(1, now_s=200.3)
    assert e.value.reason == "unsynced" and not a.has_new()


def test_pacer_waits_for_the_last_steps_action_or_the_period() -> None:
    p = StepPacer(period_s=0.5)
    assert p.due(0.0) and p.sent(0.0) == 0
    assert not p.due(0.1)
    p.on_action(5)                 # an answer to another step opens nothing
    assert not p.due(0.1)
    p.on_action(0)
    assert p.due(0.1) and p.sent(0.1) == 1
    assert not p.due(0.5) and p.due(0.6)     # no answer: the period lets the next one go
