"""Malformed payloads on every key a service subscribes to: dropped and counted, the service keeps
running (each service in-process, over a real Zenoh session on loopback)."""

from __future__ import annotations

import importlib
import json
import re
import struct
import time

import numpy as np
import pytest
from fastapi.testclient import TestClient

from contextnav.launcher import free_port
from services.common import messages as m
from services.common.bus import Bus, BusSettings
from services.common.codec import encode
from services.common.geometry import camera_pose

pytestmark = pytest.mark.timeout(300)
SERVICES = ("sim", "llm_parser", "perception", "mapping", "planner")
KEYS = ("frames", "perception/detections", "goal", "map/state", "action", "sim/truth", "status", "sim/episode")


def _garbage() -> list[bytes]:
    cam = m.CameraInfo(width_px=64, height_px=48, fx_px=40, fy_px=40, cx_px=31.5, cy_px=23.5)
    frame = m.Frame(episode_id="junk", step=0, robot="r0", camera=cam, pose=m.Pose2D(x_m=0, y_m=0, yaw_rad=0),
                    T_world_cam=camera_pose(0, 0, 0, 0.88).tolist(), camera_height_m=0.88)
    good = encode(frame, {"rgb": np.zeros((48, 64, 3), np.uint8), "depth": np.zeros((48, 64), np.uint16)})
    hlen = struct.unpack_from("<I", good, 5)[0]
    head = json.loads(good[9:9 + hlen])

    def with_head(edit) -> bytes:
        h = json.loads(json.dumps(head))
        edit(h)
        raw = json.dumps(h).encode()  # json writes NaN/Infinity literals, as a buggy sender would
        return good[:5] + struct.pack("<I", len(raw)) + raw + good[9 + hlen:]

    def nan_pose(h):
        h["header"]["pose"]["x_m"] = float("nan")

    def inf_height(h):
        h["header"]["camera_height_m"] = float("inf")

    def wrong_shape(h):
        h["arrays"][0]["shape"] = [24, 128, 3]

    def huge_shape(h):
        h["arrays"][1]["shape"] = [1 << 20, 1 << 20]

    rng = np.random.default_rng(7)
    return [b"", rng.bytes(1), rng.bytes(64), rng.bytes(5000), b"CNAV\x01\xff\xff\xff\xff", good[:12],
            good[: len(good) - 7], with_head(nan_pose), with_head(inf_height), with_head(wrong_shape),
            with_head(huge_shape), good[:9] + b"{" + good[10:]]


def _rejected(metrics: str) -> float:
    return sum(float(v) for v in re.findall(r'^cnav_bus_rejected_total\{[^}]*\} ([0-9.e+]+)$', metrics, re.M))


@pytest.mark.parametrize("service", SERVICES)
def test_garbage_on_every_key_is_dropped_and_counted(service):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    mod = importlib.import_module(f"services.{service}.service")
    settings = importlib.import_module(f"services.{service}.settings").Settings(robot="r0")
    kwargs = {}
    if service == "planner":
        parser = importlib.import_module("services.llm_parser.service")
        kwargs["parser_client"] = TestClient(parser.build_app(bus_settings=BusSettings(mode="peer", listen=[],
                                                                                     connect=[])))
    app = mod.build_app(settings, BusSettings(mode="peer", listen=[endpoint], connect=[]), **kwargs)
    with TestClient(app) as client, Bus(BusSettings(mode="peer", connect=[endpoint], listen=[]), "fuzzer") as bus:
        time.sleep(1.0)  # let the service's subscriptions reach us
        before = _rejected(client.get("/metrics").text)
        garbage = _garbage()
        for key in KEYS:
            for payload in garbage:
                bus.put_raw(f"cnav/r0/{key}", payload)
        # Queries with garbage get an error reply (or none), never a crash.
        for payload in garbage[:4]:
            try:
                list(bus.session.get("cnav/r0/perception/vqa", payload=payload, timeout=2.0))
            except Exception:
                pass
        deadline = time.monotonic() + 15
        after = before
        while time.monotonic() < deadline:
            after = _rejected(client.get("/metrics").text)
            if after > before:
                break
            time.sleep(0.2)
        health = client.get("/health")
        assert health.status_code in (200, 503) and health.json()["service"] == service
        if service != "llm_parser":  # the parser subscribes to nothing on the bus
            assert after > before, f"{service}: no rejected bus message counted"
