"""A ROS 2 node on a Zenoh session, the way rmw_zenoh makes one: tokens, keys, attachments (naming.py).

:class:`RosNode` owns every Zenoh resource it declares (its node token; per publisher a Zenoh publisher
and a token; per subscription a Zenoh subscriber and a token) and undeclares them in :meth:`close`,
subscribers before anything else. Subscriber callbacks only copy the sample into a bounded queue (no
decoding or Zenoh calls on Zenoh's thread); the owner drains it with :meth:`RosSubscription.get`.
"""

from __future__ import annotations

import itertools
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass

import zenoh
import zenoh.ext as zext

from services.ros2 import cdr, naming
from services.ros2.naming import QoS

log = logging.getLogger(__name__)

# rmw_zenoh's heartbeat period for reliable transient-local publishers (lost-sample detection), s.
HEARTBEAT_S = 0.5


class RosPublisher:
    """One ROS 2 publisher: CDR in, a sample with rmw_zenoh's attachment out."""

    def __init__(self, session: zenoh.Session, key: str, token: str, ros_type: str, qos: QoS):
        self.key, self.token_key, self.ros_type, self.qos = key, token, ros_type, qos
        self.gid = naming.entity_gid(token)
        self._seq = itertools.count(1)   # rmw_zenoh numbers a publisher's samples from 1
        self.sent = 0
        cc = zenoh.CongestionControl.BLOCK if qos.history is naming.History.KEEP_ALL else zenoh.CongestionControl.DROP
        rel = zenoh.Reliability.RELIABLE if qos.reliability is naming.Reliability.RELIABLE \
            else zenoh.Reliability.BEST_EFFORT
        if qos.transient_local:
            # As rmw_zenoh: an advanced publisher whose cache answers late subscribers' history queries.
            miss = zext.MissDetectionConfig(sporadic_heartbeat=HEARTBEAT_S) \
                if qos.reliability is naming.Reliability.RELIABLE else None
            self._pub = zext.declare_advanced_publisher(
                session, key, congestion_control=cc, reliability=rel, cache=zext.CacheConfig(max(1, qos.depth)),
                sample_miss_detection=miss, publisher_detection=True)
        else:
            self._pub = session.declare_publisher(key, congestion_control=cc, reliability=rel)
        self._token = session.liveliness().declare_token(token)

    def publish(self, msg: object) -> int:
        """Encode and send ``msg``; returns the payload size in bytes."""
        return self.publish_raw(cdr.encode(msg, self.ros_type))

    def publish_raw(self, payload: bytes) -> int:
        att = naming.encode_attachment(next(self._seq), time.time_ns(), self.gid)
        self._pub.put(payload, attachment=att)
        self.sent += 1
        return len(payload)

    def close(self) -> None:
        for res in (self._token, self._pub):
            try:
                res.undeclare()
            except zenoh.ZError:
                pass


@dataclass
class RawSample:
    key: str
    payload: bytes
    attachment: bytes | None
    received_s: float


class RosSubscription:
    """One ROS 2 subscription over every type and hash on its topic (so a mismatching publisher is seen and
    refused, not silently missed); samples wait in a bounded queue that drops the oldest."""

    def __init__(self, session: zenoh.Session, fq_topic: str, domain_id: int, token: str, ros_type: str,
                 maxsize: int = 8):
        self.fq_topic, self.token_key, self.ros_type = fq_topic, token, ros_type
        self.type_hash = cdr.type_hash(ros_type)
        self.dropped = 0
        self._q: deque[RawSample] = deque(maxlen=maxsize)
        self._lock = threading.Lock()
        self._sub = session.declare_subscriber(naming.topic_wildcard(domain_id, fq_topic), self._on_sample)
        self._token = session.liveliness().declare_token(token)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        att = sample.attachment.to_bytes() if sample.attachment is not None else None
        item = RawSample(str(sample.key_expr), sample.payload.to_bytes(), att, time.monotonic())
        with self._lock:
            if len(self._q) == self._q.maxlen:
                self.dropped += 1
            self._q.append(item)

    def get(self) -> RawSample | None:
        with self._lock:
            return self._q.popleft() if self._q else None

    def close(self) -> None:
        for res in (self._sub, self._token):
            try:
                res.undeclare()
            except zenoh.ZError:
                pass


class RosNode:
    """A node ``/{namespace}/{name}`` on ``session`` (which stays the caller's to close)."""

    def __init__(self, session: zenoh.Session, domain_id: int, namespace: str, name: str, node_id: int = 0):
        self.session = session
        self.domain_id = int(domain_id)
        self.node = naming.NodeName(self.domain_id, namespace, name)
        self.zid = str(session.zid())
        self.node_id = node_id
        self._ids = itertools.count(node_id + 1)
        self.publishers: list[RosPublisher] = []
        self.subscriptions: list[RosSubscription] = []
        self.token_key = naming.node_token(self.node, self.zid, node_id)
        self._token = session.liveliness().declare_token(self.token_key)

    def fq(self, topic: str) -> str:
        return naming.topic_name(self.node.namespace, topic)

    def publisher(self, topic: str, ros_type: str, qos: QoS) -> RosPublisher:
        fq, h = self.fq(topic), cdr.type_hash(ros_type)
        token = naming.endpoint_token(self.node, self.zid, self.node_id, next(self._ids), naming.EntityKind.PUBLISHER,
                                      fq, ros_type, h, qos)
        pub = RosPublisher(self.session, naming.topic_keyexpr(self.domain_id, fq, ros_type, h), token, ros_type, qos)
        self.publishers.append(pub)
        return pub

    def subscription(self, topic: str, ros_type: str, qos: QoS, maxsize: int = 8) -> RosSubscription:
        fq, h = self.fq(topic), cdr.type_hash(ros_type)
        token = naming.endpoint_token(self.node, self.zid, self.node_id, next(self._ids),
                                      naming.EntityKind.SUBSCRIPTION, fq, ros_type, h, qos)
        sub = RosSubscription(self.session, fq, self.domain_id, token, ros_type, maxsize)
        self.subscriptions.append(sub)
        return sub

    def close(self) -> None:
        for sub in self.subscriptions:
            sub.close()
        for pub in self.publishers:
            pub.close()
        try:
            self._token.undeclare()
        except zenoh.ZError:
            pass
        self.subscriptions, self.publishers = [], []
