"""rmw_zenoh naming: key expressions, tokens, QoS strings, attachments, and RIHS01 hashes of the types used."""

from __future__ import annotations

import pytest

from services.ros2 import cdr, naming

# Hashes as `ros2 topic info -v` prints them on Jazzy (public transcripts), not computed here.
PUBLISHED_HASHES = {
    "std_msgs/msg/String": "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18",
    "nav_msgs/msg/OccupancyGrid": "RIHS01_8d348150c12913a31ee0ec170fbf25089e4745d17035792a1ba94d6f0bc0cfc7",
    "nav_msgs/msg/Odometry": "RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0",
    "sensor_msgs/msg/Image": "RIHS01_d31d41a9a4c4bc8eae9be757b0beed306564f7526c88ea6a4588fb9582527d47",
    "sensor_msgs/msg/CameraInfo": "RIHS01_b3dfd68ff46c9d56c80fd3bd4ed22c7a4ddce8c8348f2f59c299e73118e7e275",
}


@pytest.mark.parametrize("ros_type", sorted(PUBLISHED_HASHES))
def test_type_hashes_match_published_ones(ros_type: str) -> None:
    assert cdr.type_hash(ros_type) == PUBLISHED_HASHES[ros_type]


def test_dds_type_names_and_their_inverse() -> None:
    assert naming.dds_type_name("nav_msgs/msg/OccupancyGrid") == "nav_msgs::msg::dds_::OccupancyGrid_"
    assert naming.ros_type_of_dds("sensor_msgs::msg::dds_::Image_") == "sensor_msgs/msg/Image"
    for bad in ("OccupancyGrid", "nav_msgs/OccupancyGrid", "nav_msgs/msg/occupancy"):
        with pytest.raises(ValueError):
            naming.dds_type_name(bad)
    for bad in ("sensor_msgs::msg::Image", "a::b::c::d"):
        with pytest.raises(ValueError):
            naming.ros_type_of_dds(bad)


def test_topic_keyexpr_and_split() -> None:
    fq = naming.topic_name("/robot0", "camera/color/image_raw")
    assert fq == "/robot0/camera/color/image_raw"
    h = PUBLISHED_HASHES["sensor_msgs/msg/Image"]
    key = naming.topic_keyexpr(0, fq, "sensor_msgs/msg/Image", h)
    assert key == f"0/robot0/camera/color/image_raw/sensor_msgs::msg::dds_::Image_/{h}"
    assert naming.split_topic_key(key) == (0, fq, "sensor_msgs/msg/Image", h)
    assert naming.topic_wildcard(3, fq) == "3/robot0/camera/color/image_raw/*/*"
    for bad in ("robot0/map", "x/robot0/map/nav_msgs::msg::dds_::OccupancyGrid_/h", "0/map"):
        with pytest.raises(ValueError):
            naming.split_topic_key(bad)
    for bad_ns, bad_name in (("/robot0", "9lives"), ("/robot 0", "map"), ("/r", "a//b-c")):
        with pytest.raises(ValueError):
            naming.topic_name(bad_ns, bad_name)


def test_qos_strings_as_rmw_zenoh_writes_them() -> None:
    # Defaults (reliable, volatile, keep last, depth 42, infinite durations) are written empty.
    assert naming.QoS(depth=42).token() == "::,:,:,:,,"
    assert naming.DEFAULT_QOS.token() == "::,10:,:,:,,"
    assert naming.MAP_QOS.token() == ":1:,1:,:,:,,"
    assert naming.SENSOR_QOS.token() == "2::,5:,:,:,,"
    assert naming.QoS(history=naming.History.KEEP_ALL).token() == "::2,10:,:,:,,"


def test_liveliness_tokens() -> None:
    node = naming.NodeName(0, "/robot0", "contextnav")
    assert naming.node_token(node, "abc123", 7) == "@ros2_lv/0/abc123/7/7/NN/%/%robot0/contextnav"
    h = PUBLISHED_HASHES["nav_msgs/msg/OccupancyGrid"]
    tok = naming.endpoint_token(node, "abc123", 7, 8, naming.EntityKind.PUBLISHER, "/robot0/map",
                                "nav_msgs/msg/OccupancyGrid", h, naming.MAP_QOS)
    assert tok == (f"@ros2_lv/0/abc123/7/8/MP/%/%robot0/contextnav/%robot0%map/"
                   f"nav_msgs::msg::dds_::OccupancyGrid_/{h}/:1:,1:,:,:,,")
    # The root namespace is a single '%', never an empty chunk.
    assert "/%/%/n" in naming.node_token(naming.NodeName(1, "", "n"), "z", 0)
    assert len(naming.entity_gid(tok)) == 16 and naming.entity_gid(tok) != naming.entity_gid(tok + "x")


def test_attachment_layout() -> None:
    gid = bytes(range(16))
    att = naming.encode_attachment(5, 1_700_000_000_123_456_789, gid)
    assert len(att) == naming.ATTACHMENT_BYTES == 33
    assert att[:8] == (5).to_bytes(8, "little") and att[16] == 16 and att[17:] == gid
    back = naming.decode_attachment(att)
    assert (back.sequence_number, back.source_timestamp_ns, back.gid) == (5, 1_700_000_000_123_456_789, gid)
    with pytest.raises(ValueError):
        naming.encode_attachment(1, 1, b"short")
    for bad in (None, att[:-1], att[:16] + b"\x0f" + gid):
        with pytest.raises(ValueError):
            naming.decode_attachment(bad)
