"""MCAP recording and replay over a real Zenoh session: byte-identical payloads, original timing."""

from __future__ import annotations

import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from contextnav.launcher import free_port
from contextnav.recording import read, record, replay
from services.common.bus import Bus, BusSettings
from services.common.codec import encode

pytestmark = pytest.mark.timeout(120)
ROOT = Path(__file__).parents[2]


def test_record_then_replay_is_byte_identical(tmp_path, samples):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    hub = Bus(BusSettings(mode="peer", listen=[endpoint], connect=[]), "hub").open()
    client = Bus(BusSettings(mode="peer", connect=[endpoint], listen=[]), "client").open()
    out = tmp_path / "run.mcap"
    stop = threading.Event()
    stats = {}
    t = threading.Thread(target=lambda: stats.update(vars(record(client, out, "cnav/**", stop))))
    t.start()
    try:
        time.sleep(0.8)  # let the recorder's subscription propagate
        sent = []
        for i, (msg, arrays) in enumerate(samples[:6]):
            key = f"cnav/r0/test/{type(msg).__name__}"
            payload = encode(msg, arrays)
            hub.put_raw(key, payload)
            sent.append((key, payload))
            time.sleep(0.05)
        time.sleep(0.5)
    finally:
        stop.set()
        t.join(10)
    assert stats["messages"] == len(sent)
    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert {s.name for s in summary.schemas.values()} == {type(x).__name__ for x, _ in samples[:6]}
    got = list(read(out))
    assert [(k, p) for k, p, _ in got] == sent
    gaps = [b[2] - a[2] for a, b in zip(got, got[1:])]
    assert all(g >= 0.03 for g in gaps)

    sub = hub.subscribe_raw("cnav/r0/test/**")
    time.sleep(0.5)
    t0 = time.monotonic()
    n = replay(client, out, speed=1.0)
    took = time.monotonic() - t0
    assert n == len(sent)
    assert took >= 0.8 * (got[-1][2] - got[0][2])  # original timing kept
    echoed = [sub.get(timeout_s=5) for _ in sent]
    assert [(k, p) for k, p, _ in echoed] == sent
    client.close()
    hub.close()


def test_replay_cli_errors_are_one_line(tmp_path):
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file")
    for target in (str(bad), str(tmp_path / "missing.mcap")):
        r = subprocess.run([sys.executable, "-m", "contextnav.cli", "replay", target, "--wait", "0"], cwd=ROOT,
                           capture_output=True, text=True, timeout=60,
                           env={"CNAV_ZENOH_MODE": "peer", "CNAV_ZENOH_CONNECT": "[]", "PATH": "/usr/bin"})
        assert r.returncode == 2, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
