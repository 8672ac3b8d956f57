"""How rmw_zenoh names things on Zenoh: topic key expressions, liveliness tokens, QoS strings, attachments.

Followed: ros2/rmw_zenoh ``rmw_zenoh_cpp`` as of its 2025 sources (``src/detail/liveliness_utils.cpp``,
``attachment_helpers.cpp``, ``rmw_publisher_data.cpp``, ``qos.cpp``; the Jazzy/Kilted 0.2 - 0.6 line), whose
``docs/design.md`` describes the graph cache but no longer spells the formats out. In short:

* data key: ``<domain>/<topic without leading/trailing '/'>/<DDS type name>/<RIHS01 hash>``, the DDS
  type name being ``pkg::msg::dds_::Name_``;
* liveliness token of an entity: ``@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/
  <namespace>/<node name>`` and, for publishers and subscriptions, ``/<topic>/<type>/<hash>/<qos>``; each
  name component has its ``/`` written ``%`` (so the root namespace ``/`` is ``%``); ``kind`` is ``NN``
  (node), ``MP`` (publisher), ``MS`` (subscription), ``SS``/``SC`` (service server/client);
* QoS string: ``<reliability>:<durability>:<history>,<depth>:<deadline s>,<ns>:<lifespan s>,<ns>:
  <liveliness>,<lease s>,<ns>`` with each field left empty where it equals rmw_zenoh's default (reliable,
  volatile, keep last, depth 42, infinite durations, automatic liveliness), numbers as in ``rmw/types.h``;
* attachment of every sample: Zenoh's own serialisation of (int64 sequence number from 1, int64 source
  timestamp in ns since the epoch, 16-byte GID as a sequence: length byte 0x10 then the bytes): 33 bytes.
"""

from __future__ import annotations

import hashlib
import re
from dataclasses import dataclass
from enum import IntEnum

import zenoh
import zenoh.ext as zext

ADMIN_SPACE = "@ros2_lv"
GID_BYTES = 16
ATTACHMENT_BYTES = 8 + 8 + 1 + GID_BYTES

_TYPE_RE = re.compile(r"^([A-Za-z][A-Za-z0-9_]*)/(msg|srv|action)/([A-Z][A-Za-z0-9]*)$")
_TOPIC_CHUNK_RE = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


def dds_type_name(ros_type: str) -> str:
    """``nav_msgs/msg/OccupancyGrid`` -> ``nav_msgs::msg::dds_::OccupancyGrid_`` (the name rmw_zenoh puts in keys)."""
    m = _TYPE_RE.match(ros_type)
    if not m:
        raise ValueError(f"{ros_type!r} is not a pkg/msg/Name type")
    pkg, kind, name = m.groups()
    return f"{pkg}::{kind}::dds_::{name}_"


def ros_type_of_dds(dds_name: str) -> str:
    """Inverse of :func:`dds_type_name`; ValueError for anything else."""
    parts = dds_name.split("::")
    if len(parts) != 4 or parts[2] != "dds_" or not parts[3].endswith("_"):
        raise ValueError(f"{dds_name!r} is not a pkg::msg::dds_::Name_ type name")
    return f"{parts[0]}/{parts[1]}/{parts[3][:-1]}"


def topic_name(namespace: str, name: str) -> str:
    """Fully qualified topic name: ``/robot0`` + ``camera/color/image_raw`` -> ``/robot0/camera/color/image_raw``.

    Each chunk must be a ROS name token (letters, digits, ``_``; not starting with a digit).
    """
    full = "/" + "/".join(p for p in (namespace.strip("/"), name.strip("/")) if p)
    for chunk in full.strip("/").split("/"):
        if not _TOPIC_CHUNK_RE.match(chunk):
            raise ValueError(f"topic {full!r}: chunk {chunk!r} is not a ROS name token")
    return full


def topic_keyexpr(domain_id: int, fq_topic: str, ros_type: str, type_hash: str) -> str:
    """The data key expression of a topic, as rmw_zenoh declares its publishers and subscribers."""
    return f"{int(domain_id)}/{fq_topic.strip('/')}/{dds_type_name(ros_type)}/{type_hash}"


def topic_wildcard(domain_id: int, fq_topic: str) -> str:
    """Every type and hash on a topic: exactly two chunks after the topic's own (a longer sibling topic such
    as ``.../image_raw/compressed`` has three and does not match)."""
    return f"{int(domain_id)}/{fq_topic.strip('/')}/*/*"


def split_topic_key(key: str) -> tuple[int, str, str, str]:
    """``(domain, fq_topic, ros_type, type_hash)`` of a data key; ValueError if it is not one."""
    parts = str(key).split("/")
    if len(parts) < 4 or not parts[0].isdigit():
        raise ValueError(f"{key!r} is not <domain>/<topic>/<type>/<hash>")
    return int(parts[0]), "/" + "/".join(parts[1:-2]), ros_type_of_dds(parts[-2]), parts[-1]


def mangle(name: str) -> str:
    """A name as one key chunk: ``/`` written ``%`` (rmw_zenoh's mangling; ``/`` alone becomes ``%``)."""
    return name.replace("/", "%")


class Reliability(IntEnum):
    """``rmw_qos_reliability_policy_e``."""

    RELIABLE = 1
    BEST_EFFORT = 2


class Durability(IntEnum):
    """``rmw_qos_durability_policy_e``."""

    TRANSIENT_LOCAL = 1
    VOLATILE = 2


class History(IntEnum):
    """``rmw_qos_history_policy_e``."""

    KEEP_LAST = 1
    KEEP_ALL = 2


# rmw_zenoh's defaults: a field equal to one of these is written empty in the QoS string.
_DEFAULT_DEPTH = 42


@dataclass(frozen=True)
class QoS:
    """The QoS fields rmw_zenoh writes into a token; deadline, lifespan and lease stay infinite (default)."""

    reliability: Reliability = Reliability.RELIABLE
    durability: Durability = Durability.VOLATILE
    history: History = History.KEEP_LAST
    depth: int = 10

    def token(self) -> str:
        """The QoS chunk of a liveliness token."""
        rel = "" if self.reliability is Reliability.RELIABLE else str(int(self.reliability))
        dur = "" if self.durability is Durability.VOLATILE else str(int(self.durability))
        hist = "" if self.history is History.KEEP_LAST else str(int(self.history))
        depth = "" if self.depth == _DEFAULT_DEPTH else str(int(self.depth))
        return f"{rel}:{dur}:{hist},{depth}:,:,:,,"

    @property
    def transient_local(self) -> bool:
        return self.durability is Durability.TRANSIENT_LOCAL


# The profiles this adapter uses: maps latch like a map_server's (reliable, transient local, depth 1), sensor
# streams as rclcpp's SensorDataQoS (best effort, depth 5), the rest rclcpp's default (reliable, depth 10).
MAP_QOS = QoS(Reliability.RELIABLE, Durability.TRANSIENT_LOCAL, History.KEEP_LAST, 1)
SENSOR_QOS = QoS(Reliability.BEST_EFFORT, Durability.VOLATILE, History.KEEP_LAST, 5)
DEFAULT_QOS = QoS()


class EntityKind:
    NODE = "NN"
    PUBLISHER = "MP"
    SUBSCRIPTION = "MS"


@dataclass(frozen=True)
class NodeName:
    """Where a node sits in the graph: domain, namespace (``/robot0``), name, enclave (``/`` by default)."""

    domain_id: int
    namespace: str
    name: str
    enclave: str = "/"

    def prefix(self, zid: str, node_id: int, entity_id: int, kind: str) -> str:
        return (f"{ADMIN_SPACE}/{int(self.domain_id)}/{zid}/{int(node_id)}/{int(entity_id)}/{kind}/"
                f"{mangle(self.enclave)}/{mangle(self.namespace or '/')}/{mangle(self.name)}")


def node_token(node: NodeName, zid: str, node_id: int) -> str:
    """Liveliness key of a node (its entity id is its node id, as rmw_zenoh writes it)."""
    return node.prefix(zid, node_id, node_id, EntityKind.NODE)


def endpoint_token(node: NodeName, zid: str, node_id: int, entity_id: int, kind: str, fq_topic: str,
                   ros_type: str, type_hash: str, qos: QoS) -> str:
    """Liveliness key of a publisher (``MP``) or subscription (``MS``) of ``node``."""
    return (f"{node.prefix(zid, node_id, entity_id, kind)}/{mangle(fq_topic)}/{dds_type_name(ros_type)}/"
            f"{type_hash}/{qos.token()}")


def entity_gid(token: str) -> bytes:
    """A 16-byte GID derived from the entity's liveliness key. rmw_zenoh uses XXH3-128 of the same string;
    receivers only compare GIDs for equality, so any stable 128-bit digest of the token serves."""
    return hashlib.blake2b(token.encode(), digest_size=GID_BYTES).digest()


def encode_attachment(sequence_number: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    """The attachment rmw_zenoh puts on every sample (Zenoh serialisation of int64, int64, 16 bytes)."""
    if len(gid) != GID_BYTES:
        raise ValueError(f"gid must be {GID_BYTES} bytes, got {len(gid)}")
    z = zext.z_serialize((zext.Int64(sequence_number), zext.Int64(source_timestamp_ns), bytes(gid)))
    return z.to_bytes()


@dataclass(frozen=True)
class Attachment:
    sequence_number: int
    source_timestamp_ns: int
    gid: bytes


def decode_attachment(raw: bytes | zenoh.ZBytes | None) -> Attachment:
    """Parse an attachment; ValueError when it is missing or not the 33-byte layout."""
    if raw is None:
        raise ValueError("sample has no attachment")
    data = raw.to_bytes() if isinstance(raw, zenoh.ZBytes) else bytes(raw)
    if len(data) != ATTACHMENT_BYTES or data[16] != GID_BYTES:
        raise ValueError(f"attachment of {len(data)} bytes is not (int64, int64, 16-byte gid)")
    seq = int.from_bytes(data[0:8], "little", signed=True)
    ts = int.from_bytes(data[8:16], "little", signed=True)
    return Attachment(seq, ts, data[17:])
