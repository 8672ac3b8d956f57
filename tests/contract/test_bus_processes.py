"""Messages through a real Zenoh session between two processes on loopback."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from stack.launcher import free_port
from services.common import messages as m
from services.common.bus import Bus, BusSettings
from services.common.codec import encode

pytestmark = pytest.mark.timeout(90)
PEER = Path(__file__).with_name("bus_echo_peer.py")


@pytest.fixture(scope="module")
def peer_bus():
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    bus = Bus(BusSettings(mode="peer", listen=[endpoint], connect=[]), "test").open()
    proc = subprocess.Popen([sys.executable, str(PEER), endpoint], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                            text=True, cwd=str(Path(__file__).parents[2]))
    try:
        assert proc.stdout.readline().strip() == "echo-peer ready"
        yield bus
    finally:
        proc.stdin.close()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
        bus.close()


def _exchange(bus: Bus, msg: m.Message, arrays: dict, subs: dict, pubs: dict) -> tuple[m.Message, dict]:
    name = type(msg).__name__
    pubs[name].put(msg, arrays, {k: "zlib" for k in arrays if k != "rgb"})
    got = subs[name].get(timeout_s=10)
    assert got is not None, f"no echo of {name}"
    return got.msg, got.arrays


@pytest.fixture(scope="module")
def channels(peer_bus):
    """One set of subscriptions and publishers for the module: a subscription declared later would also
    receive the echo peer's newest earlier echo (bus history), which is not what these tests exchange.
    The echo peer's own publishers cache what they send, so an echo put before our subscription reached
    the peer still arrives: no pause needed before the first exchange."""
    subs = {t.__name__: peer_bus.subscribe(f"cnav/r0/echo/{t.__name__}", t, maxsize=64) for t in m.ALL_MESSAGES}
    pubs = {t.__name__: peer_bus.publisher(f"cnav/r0/test/{t.__name__}") for t in m.ALL_MESSAGES}
    for p in pubs.values():
        assert p.wait_matched(10), f"no subscriber matched {p.key}"
    return subs, pubs


def _counts(bus: Bus) -> dict[str, int]:
    reply, _ = bus.query("cnav/r0/test/counts", m.Health(service="t", status="ok", ready=True), m.Health)
    return {k: int(v) for k, v in reply.details.items()}


def test_every_message_crosses_processes(peer_bus, channels, samples):
    subs, pubs = channels
    for msg, arrays in samples:
        back, barrays = _exchange(peer_bus, msg, arrays, subs, pubs)
        assert back == msg
        for k, v in arrays.items():
            np.testing.assert_array_equal(barrays[k], v)


def test_malformed_payloads_dropped_counted_and_peer_keeps_running(peer_bus, channels, samples):
    subs, pubs = channels
    frame, arrays = samples[0]
    good = encode(frame, arrays)
    hlen = struct.unpack_from("<I", good, 5)[0]
    head = json.loads(good[9:9 + hlen])
    head["header"]["pose"]["yaw_rad"] = float("nan")
    nan_head = json.dumps(head).encode()
    wrong_shape = encode(frame, arrays)
    head2 = json.loads(wrong_shape[9:9 + hlen])
    head2["arrays"][0]["shape"] = [240, 1280, 3]
    h2 = json.dumps(head2).encode()
    bad = [
        b"",
        b"random bytes \x00\x01\x02",
        good[: len(good) // 2],                                   # truncated arrays
        good[:9] + b"not json" + good[9 + 8:],                    # bad JSON header
        good[:5] + struct.pack("<I", len(nan_head)) + nan_head + good[9 + hlen:],  # NaN pose
        good[:5] + struct.pack("<I", len(h2)) + h2 + good[9 + hlen:],              # shape != camera
    ]
    before = _counts(peer_bus)
    for payload in bad:
        pubs["Frame"].put_raw(payload)
    back, barrays = _exchange(peer_bus, frame, arrays, subs, pubs)  # still serving
    assert back == frame
    after = _counts(peer_bus)
    assert after["Frame.rejected"] - before["Frame.rejected"] == len(bad)
    assert after["Frame.received"] - before["Frame.received"] == 1


def test_query_error_reply_on_bad_request(peer_bus):
    from services.common.bus import BusError

    with pytest.raises(BusError, match="bad request"):
        # A payload of the wrong type is answered with an error, not silence.
        peer_bus.query("cnav/r0/test/counts", m.Action(episode_id="e", step=0, robot="r0", action="stop"),
                       m.Health, timeout_s=5)
