"""Object instances as ``visualization_msgs/msg/MarkerArray``, and the episode status as JSON text.

One cube per instance at its map centre (x, y, z in metres, world frame), sized 0.3 m across and its
vertical extent tall, with a text label above it. Namespaces tell RViz users what each is: ``candidates``
(seen, category not confirmed), ``instances`` (category confirmed), ``target`` (the planner's current
candidate), ``rejected`` (ruled out by the verifier; the label carries the verifier's reason). Each
publication starts with a DELETEALL so instances merged away by the mapper disappear.
"""

from __future__ import annotations

import json
from typing import Any

from services.common.messages import EpisodeStatus, InstanceSummary
from services.ros2 import cdr

FOOTPRINT_M = 0.3
LABEL_M = 0.15          # text height
MIN_HEIGHT_M = 0.05
_COLORS = {"candidates": (1.0, 0.8, 0.0, 0.6), "instances": (0.1, 0.6, 1.0, 0.8),
           "target": (0.1, 0.9, 0.2, 0.9), "rejected": (0.9, 0.1, 0.1, 0.6)}
_MARKER_CUBE, _MARKER_TEXT, _DELETEALL = 1, 9, 3
MAX_REASON_CHARS = 120


def _namespace(inst: InstanceSummary, rejected: dict[int, str], target_id: int | None) -> str:
    if inst.id in rejected:
        return "rejected"
    if target_id is not None and inst.id == target_id:
        return "target"
    return "instances" if inst.confirmed else "candidates"


def _marker(kind: int, ns: str, mid: int, stamp_s: float, frame_id: str) -> Any:
    m = cdr.zero(cdr.MARKER)
    cdr.set_stamp(m.header, stamp_s, frame_id)
    m.ns, m.id, m.type, m.action = ns, int(mid), kind, 0
    m.pose.orientation.w = 1.0
    m.color.r, m.color.g, m.color.b, m.color.a = _COLORS[ns]
    return m


def instance_markers(instances: list[InstanceSummary], stamp_s: float, frame_id: str,
                     status: EpisodeStatus | None = None) -> Any:
    """MarkerArray of ``instances``; ``status`` (optional) marks the candidate and the rejected ones."""
    rejected = {r.instance_id: r.reason for r in (status.rejections if status else [])}
    target = status.candidate_id if status else None
    out = cdr.zero(cdr.MARKER_ARRAY)
    clear = cdr.zero(cdr.MARKER)
    cdr.set_stamp(clear.header, stamp_s, frame_id)
    clear.action = _DELETEALL
    markers = [clear]
    for inst in instances:
        ns = _namespace(inst, rejected, target)
        x, y, z = inst.center_m
        h = max(float(inst.height_m), MIN_HEIGHT_M)
        cube = _marker(_MARKER_CUBE, ns, 2 * inst.id, stamp_s, frame_id)
        cube.pose.position.x, cube.pose.position.y, cube.pose.position.z = float(x), float(y), float(z)
        cube.scale.x = cube.scale.y = FOOTPRINT_M
        cube.scale.z = h
        label = _marker(_MARKER_TEXT, ns, 2 * inst.id + 1, stamp_s, frame_id)
        label.pose.position.x, label.pose.position.y = float(x), float(y)
        label.pose.position.z = float(z) + h / 2 + LABEL_M
        label.scale.z = LABEL_M
        text = f"{inst.category} #{inst.id}"
        if ns == "rejected":
            text += f": {rejected[inst.id][:MAX_REASON_CHARS]}"
        label.text = text
        markers += [cube, label]
    out.markers = markers
    return out


def status_text(status: EpisodeStatus) -> str:
    """The JSON carried by ``contextnav/status`` (``std_msgs/String``): the planner's EpisodeStatus fields."""
    return json.dumps(status.model_dump(mode="json"), separators=(",", ":"), allow_nan=False)


def string_message(text: str) -> Any:
    msg = cdr.zero(cdr.STRING)
    msg.data = text
    return msg
