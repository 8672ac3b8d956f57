"""``contextnav serve ros2`` as a process (settings from the environment, ROS_DOMAIN_ID included) and
``up --ros2``'s place in the launcher."""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import httpx
import pytest

from stack.launcher import START_ORDER, Launcher, LaunchError, free_port
from tests.helpers import eventually

pytestmark = pytest.mark.timeout(120)


def test_serve_ros2_process_uses_ros_domain_id_and_robot(tmp_path) -> None:
    http, zport = free_port(), free_port()
    env = {**os.environ, "CNAV_ROBOT": "bot_7", "ROS_DOMAIN_ID": "7", "CNAV_ROS2_HTTP_PORT": str(http),
           "CNAV_ZENOH_MODE": "peer", "CNAV_ZENOH_LISTEN": f"tcp/127.0.0.1:{zport}", "CNAV_ZENOH_CONNECT": "[]",
           "PYTHONPATH": os.getcwd()}
    with open(tmp_path / "ros2.log", "wb") as log:      # the child keeps its own copy of the descriptor
        proc = subprocess.Popen([sys.executable, "-m", "contextnav.cli", "serve", "ros2"], env=env, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True)
    try:
        def ready():
            try:
                return httpx.get(f"http://127.0.0.1:{http}/ros2", timeout=1.0).json()
            except (httpx.HTTPError, ValueError):
                assert proc.poll() is None, (tmp_path / "ros2.log").read_text()
                return None
        desc = eventually(ready, "serve ros2 answers /ros2", timeout_s=60)
        assert desc["domain_id"] == 7 and desc["node"].endswith("/NN/%/%bot_7/contextnav")
        assert any(p["key"].startswith("7/bot_7/map/nav_msgs::msg::dds_::OccupancyGrid_/RIHS01_")
                   for p in desc["publishers"])
        assert httpx.get(f"http://127.0.0.1:{http}/health", timeout=2.0).status_code == 200
    finally:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(5)
    assert proc.returncode in (0, -signal.SIGTERM)


def test_launcher_starts_ros2_last_only_when_asked(tmp_path) -> None:
    plain = Launcher(tmp_path, services=START_ORDER)
    assert "ros2" not in plain.proc_names()
    with_ros2 = Launcher(tmp_path, services=("ros2", *START_ORDER))
    assert with_ros2.proc_names() == (*START_ORDER, "ros2")       # after the planner it posts goals to
    env = with_ros2.env_for("ros2")
    assert env["CNAV_ROS2_HTTP_PORT"] == "8005" and env["CNAV_PLANNER_URL"].endswith(":8000")
    with pytest.raises(LaunchError):
        Launcher(tmp_path, services=("ros3",))
