"""ROS 2 message types written out for pycdr2 (Cyclone DDS's IDL layer): a CDR decoder independent of the
ROS 2 adapter's (rosbags) and of mcap-ros2-support, for tests/contract/test_ros2_face.py.

No ``from __future__ import annotations`` here: pycdr2 resolves the annotations themselves, and cannot
resolve ``sequence[int8]`` from a string.
"""

from dataclasses import dataclass

from pycdr2 import IdlStruct
from pycdr2.types import float32, float64, int8, int32, sequence, uint32


# nav_msgs/msg/OccupancyGrid and its parts for pycdr2, field by field from the standard .msg files.
@dataclass
class Time(IdlStruct, typename="builtin_interfaces/msg/Time"):
    sec: int32
    nanosec: uint32


@dataclass
class Header(IdlStruct, typename="std_msgs/msg/Header"):
    stamp: Time
    frame_id: str


@dataclass
class Point(IdlStruct, typename="geometry_msgs/msg/Point"):
    x: float64
    y: float64
    z: float64


@dataclass
class Quaternion(IdlStruct, typename="geometry_msgs/msg/Quaternion"):
    x: float64
    y: float64
    z: float64
    w: float64


@dataclass
class Pose(IdlStruct, typename="geometry_msgs/msg/Pose"):
    position: Point
    orientation: Quaternion


@dataclass
class MapMetaData(IdlStruct, typename="nav_msgs/msg/MapMetaData"):
    map_load_time: Time
    resolution: float32
    width: uint32
    height: uint32
    origin: Pose


@dataclass
class OccupancyGrid(IdlStruct, typename="nav_msgs/msg/OccupancyGrid"):
    header: Header
    info: MapMetaData
    data: sequence[int8]
