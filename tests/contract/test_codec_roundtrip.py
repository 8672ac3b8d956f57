"""Every message round-trips through the codec; malformed payloads raise CodecError with a reason."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest

from services.common import messages as m
from services.common.codec import CodecError, decode, depth_from_wire, depth_to_wire, encode, peek_type


def test_every_message_type_has_a_sample(samples):
    assert {type(s) for s, _ in samples} >= set(m.ALL_MESSAGES)


@pytest.mark.parametrize("encoding", ["raw", "lz4", "zlib"])
def test_roundtrip_every_message(samples, encoding):
    for msg, arrays in samples:
        payload = encode(msg, arrays, {k: encoding for k in arrays})
        assert peek_type(payload) == type(msg).__name__
        back, barrays = decode(payload, type(msg))
        assert back == msg
        assert set(barrays) == set(arrays)
        for k, v in arrays.items():
            assert barrays[k].dtype == v.dtype and barrays[k].shape == v.shape
            np.testing.assert_array_equal(barrays[k], v)


def test_rgb_png_lossless_and_jpeg_close(samples):
    frame, arrays = samples[0]
    png = decode(encode(frame, arrays, {"rgb": "png", "depth": "png"}), m.Frame)[1]
    np.testing.assert_array_equal(png["rgb"], arrays["rgb"])
    np.testing.assert_array_equal(png["depth"], arrays["depth"])
    smooth = np.zeros_like(arrays["rgb"])
    smooth[..., 0] = np.linspace(0, 255, smooth.shape[1], dtype=np.uint8)[None, :]
    jpg = decode(encode(frame, {"rgb": smooth, "depth": arrays["depth"]}, {"rgb": "jpeg"}), m.Frame)[1]
    assert jpg["rgb"].shape == smooth.shape
    assert np.abs(jpg["rgb"].astype(int) - smooth.astype(int)).mean() < 3.0


def test_decoded_arrays_are_writable_and_own_no_payload(samples):
    # Consumers update decoded arrays in place; none may alias the (immutable) payload bytes.
    frame, arrays = samples[0]
    for enc in ("raw", "lz4", "zlib"):
        payload = encode(frame, arrays, {k: enc for k in arrays})
        _, back = decode(payload, m.Frame)
        for name, arr in back.items():
            assert arr.flags.writeable, (enc, name)
            arr.flat[0] = arr.flat[0]


@pytest.mark.parametrize("cut", [1, 7])
def test_corrupt_lz4_block(samples, cut):
    frame, arrays = samples[0]
    payload = encode(frame, arrays, {"depth": "lz4"})
    head_len = struct.unpack_from("<I", payload, 5)[0]
    head = json.loads(payload[9:9 + head_len])
    depth = next(a for a in head["arrays"] if a["name"] == "depth")
    start = 9 + head_len + sum(a["nbytes"] for a in head["arrays"][:head["arrays"].index(depth)])
    broken = bytearray(payload)
    broken[start:start + depth["nbytes"]] = bytes(depth["nbytes"] - cut) + b"\xff" * cut
    with pytest.raises(CodecError, match="lz4|bytes for shape"):
        decode(bytes(broken), m.Frame)


def test_depth_wire_forms():
    d = np.array([[0.5, 1.234], [np.nan, 4.9995]], np.float32)
    mm = depth_to_wire(d, "uint16_mm")
    assert mm.dtype == np.uint16 and mm.tolist() == [[500, 1234], [0, 5000]]
    np.testing.assert_allclose(depth_from_wire(mm), [[0.5, 1.234], [0.0, 5.0]], atol=1e-6)
    with pytest.raises(CodecError, match="NaN"):
        depth_from_wire(np.array([[np.nan]], np.float32))


def _frame_payload(samples) -> bytes:
    frame, arrays = samples[0]
    return encode(frame, arrays)


def test_truncated_payload(samples):
    payload = _frame_payload(samples)
    for cut in (0, 5, 20, len(payload) - 1):
        with pytest.raises(CodecError):
            decode(payload[:cut], m.Frame)


def test_bad_magic_and_wrong_type(samples):
    payload = _frame_payload(samples)
    with pytest.raises(CodecError, match="magic"):
        decode(b"XXXX" + payload[4:], m.Frame)
    with pytest.raises(CodecError, match="expected 'Action'"):
        decode(payload, m.Action)


def _rewrite_header(payload: bytes, edit) -> bytes:
    hlen = struct.unpack_from("<I", payload, 5)[0]
    head = json.loads(payload[9:9 + hlen])
    edit(head)
    new = json.dumps(head).encode()
    return payload[:5] + struct.pack("<I", len(new)) + new + payload[9 + hlen:]


def test_bad_json_header(samples):
    payload = _frame_payload(samples)
    hlen = struct.unpack_from("<I", payload, 5)[0]
    broken = payload[:9] + b"{" * hlen + payload[9 + hlen:]
    with pytest.raises(CodecError, match="JSON"):
        decode(broken, m.Frame)


def test_nan_pose_rejected(samples):
    def nan_pose(head):
        head["header"]["pose"]["x_m"] = float("nan")
    with pytest.raises(CodecError, match="pose"):
        decode(_rewrite_header(_frame_payload(samples), nan_pose), m.Frame)
    frame = samples[0][0]
    with pytest.raises(ValueError):
        m.Pose2D(x_m=float("nan"), y_m=0, yaw_rad=0)
    with pytest.raises(ValueError):
        m.Frame.model_validate({**frame.model_dump(), "T_world_cam": [[1, 0, 0, 0]] * 4})


def test_wrong_dtype_and_shape(samples):
    frame, arrays = samples[0]
    with pytest.raises(CodecError, match="dtype"):
        encode(frame, {"rgb": arrays["rgb"].astype(np.float32), "depth": arrays["depth"]})
    with pytest.raises(CodecError, match="rgb shape"):
        encode(frame, {"rgb": arrays["rgb"][:100], "depth": arrays["depth"]})

    def lie_dtype(head):
        head["arrays"][1]["dtype"] = "float32"
    with pytest.raises(CodecError):
        decode(_rewrite_header(_frame_payload(samples), lie_dtype), m.Frame)

    def lie_shape(head):
        head["arrays"][0]["shape"] = [480, 640]
    with pytest.raises(CodecError, match="rank"):
        decode(_rewrite_header(_frame_payload(samples), lie_shape), m.Frame)

    def missing(head):
        head["arrays"] = head["arrays"][:1]
    with pytest.raises(CodecError):
        decode(_rewrite_header(_frame_payload(samples), missing), m.Frame)


def test_detections_mask_index_checked(samples):
    dets, arrays = samples[1]
    with pytest.raises(CodecError, match="mask_index"):
        encode(dets, {"masks": arrays["masks"][:1], "similarity": arrays["similarity"]})


def test_unknown_relation_object_rejected():
    with pytest.raises(ValueError, match="not in target/context"):
        m.ParsedGoal(target="bed", caption="a bed", relations=[m.Relation(ref="lamp", tgt="bed", rtype="near")])
    with pytest.raises(ValueError):
        m.Relation(ref="a", tgt="b", rtype="on_top")


def test_goal_constraints_are_optional_checked_and_round_trip():
    old = m.ParsedGoal.model_validate_json('{"target": "bed", "caption": "a bed"}')  # a pre-issue-17 goal
    assert (old.part_attributes, old.negated_attributes, old.negated_relations, old.negated_context) == ([], [], [], {})
    q = m.AttributeQuestion(atype="color", q="Is the outlined chair white?", value="white")
    g = m.ParsedGoal(target="chair", caption="a chair with red legs, not the white one, not by the window",
                     part_attributes=[m.PartAttribute(part="legs", atype="color", value="red", questions=[q])],
                     negated_attributes=[m.NegatedAttribute(atype="color", value="white", questions=[q])],
                     negated_relations=[m.Relation(ref="window", tgt="chair", rtype="near")],
                     negated_context={"window": ["window"]})
    assert m.ParsedGoal.model_validate_json(g.model_dump_json()) == g
    assert g.prompts == ["chair", "window"]
    with pytest.raises(ValueError, match="negated relation"):
        m.ParsedGoal(target="chair", caption="a chair", negated_relations=[m.Relation(ref="lamp", tgt="chair",
                                                                                      rtype="near")])


def test_verdict_bins():
    assert [m.verdict_of_score(s).value for s in (0, 4, 5, 10, 11, 15)] == \
        ["no", "no", "unknown", "unknown", "yes", "yes"]


def test_infinite_distance_round_trips_where_allowed():
    r = m.EpisodeResult(episode_id="e", robot="r0", success=False, spl=0.0, outcome="time-out", steps=5,
                        path_length_m=1.0, geodesic_start_m=3.0, final_distance_m=float("inf"),
                        success_radius_m=0.25, max_steps=500)
    assert decode(encode(r), m.EpisodeResult)[0].final_distance_m == float("inf")
