"""MCAP recording and replay over a real Zenoh session: byte-identical payloads, original timing."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from stack.launcher import free_port
from contextnav.recording import McapRecorder, RecordStats, read, record, recorded_keys, replay
from services.common.bus import Bus, BusSettings
from services.common.codec import encode
from tests.helpers import eventually, matched

pytestmark = pytest.mark.timeout(120)
ROOT = Path(__file__).parents[2]


def test_record_then_replay_is_byte_identical(tmp_path, samples):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    hub = Bus(BusSettings(mode="peer", listen=[endpoint], connect=[]), "hub").open()
    client = Bus(BusSettings(mode="peer", connect=[endpoint], listen=[]), "client").open()
    out = tmp_path / "run.mcap"
    stop = threading.Event()
    stats = {}
    live: list[RecordStats] = []
    t = threading.Thread(target=lambda: stats.update(vars(record(client, out, "cnav/**", stop,
                                                                on_message=live.append))))
    keys = [f"cnav/r0/test/{type(msg).__name__}" for msg, _ in samples[:6]]
    t.start()
    try:
        matched(hub, keys)                          # the recorder's subscription has reached the hub
        sent = []
        t_first = time.time()
        for key, (msg, arrays) in zip(keys, samples[:6]):
            payload = encode(msg, arrays)
            hub.put_raw(key, payload)
            sent.append((key, payload))
            time.sleep(0.05)    # spacing for the timing the replay must keep, not synchronisation
        eventually(lambda: live and live[-1].messages == len(sent), "every message recorded")
        t_last = time.time()
    finally:
        stop.set()
        t.join(10)
    assert stats["messages"] == len(sent)
    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
    assert {s.name for s in summary.schemas.values()} == {type(x).__name__ for x, _ in samples[:6]}
    got = list(read(out))
    assert [(k, p) for k, p, _ in got] == sent
    # The log time is when the recorder received each message: in order, within the sending window.
    times = [g[2] for g in got]
    assert times == sorted(times) and t_first <= times[0] and times[-1] <= t_last

    sub = hub.subscribe_raw("cnav/r0/test/**")
    matched(client, keys)                           # the hub's subscription has reached the replayer
    t0 = time.time()
    n = replay(client, out, speed=1.0)
    assert n == len(sent)
    echoed = [sub.get(timeout_s=5) for _ in sent]
    assert [(k, p) for k, p, _ in echoed] == sent
    # Original timing kept: no message is sent before its recorded offset from the first (a lower bound
    # by construction, whatever the machine's load).
    for (_, _, t_log), (_, _, t_rx) in zip(got, echoed):
        assert t_rx - t0 >= t_log - got[0][2] - 1e-3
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


def _record_cli(tmp_path, endpoint: str, *args: str) -> subprocess.Popen:
    env = {**os.environ, "CNAV_ZENOH_MODE": "client", "CNAV_ZENOH_CONNECT": endpoint,
           "CNAV_ZENOH_CONNECT_TIMEOUT_S": "2"}
    return subprocess.Popen([sys.executable, "-m", "contextnav.cli", "record", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def test_record_cli_writes_what_its_key_carried(tmp_path, samples):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "cli.mcap"
    with Bus(BusSettings(mode="router", listen=[endpoint], connect=[]), "router") as hub:
        proc = _record_cli(tmp_path, endpoint, "--out", str(out), "--key", "cnav/r5/**", "--max-messages", "6")
        try:
            keys = [f"cnav/r5/test/{type(msg).__name__}" for msg, _ in samples[:6]]
            matched(hub, keys)                  # the recorder process has subscribed
            sent = []
            for key, (msg, arrays) in zip(keys, samples[:6]):
                hub.put_raw("cnav/r6/test/other", encode(msg, arrays))     # outside --key: not recorded
                sent.append((key, encode(msg, arrays)))
                hub.put_raw(key, sent[-1][1])
            stdout, stderr = proc.communicate(timeout=60)     # it stops by itself after six messages
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
    assert proc.returncode == 0, stderr
    assert stdout.strip().startswith("wrote 6 messages (") and "6 keys) to " in stdout
    assert [(k, p) for k, p, _ in read(out)] == sent


def test_record_cli_stops_on_sigint_and_errors_are_one_line(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    out = tmp_path / "empty.mcap"
    with Bus(BusSettings(mode="router", listen=[endpoint], connect=[]), "router") as hub:
        proc = _record_cli(tmp_path, endpoint, "--out", str(out))
        try:
            matched(hub, ["cnav/r0/frames"])    # recording (with nothing to record yet)
            proc.send_signal(signal.SIGINT)
            stdout, stderr = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(10)
        assert proc.returncode == 0, stderr
        assert stdout.startswith("wrote 0 messages") and list(read(out)) == []     # a complete, empty MCAP
        for args, words in ((["--out", str(out), "--duration", "0"], "--duration"),
                            (["--out", str(out), "--max-messages", "0"], "--max-messages"),
                            (["--out", str(tmp_path / "missing" / "x.mcap"), "--duration", "1"], "cannot write"),
                            (["--out", str(out), "--duration", "1"], "cannot open Zenoh session")):
            nobody = f"tcp/127.0.0.1:{free_port()}"    # no router there
            proc = _record_cli(tmp_path, nobody if words.startswith("cannot open") else endpoint, *args)
            _, stderr = proc.communicate(timeout=60)
            assert proc.returncode == 2 and words in stderr, (args, stderr)
            assert len(stderr.strip().splitlines()) == 1 and "Traceback" not in stderr


def test_replay_cli_waits_for_subscribers_then_sends_everything(tmp_path, samples):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    path = tmp_path / "in.mcap"
    rec = McapRecorder(path)
    sent = [(f"cnav/r4/test/{type(msg).__name__}", encode(msg, arrays)) for msg, arrays in samples[:4]]
    for k, (key, payload) in enumerate(sent):
        rec.add(key, payload, 1000.0 + 0.01 * k)
    rec.close()
    assert recorded_keys(path) == sorted(k for k, _ in sent)
    with Bus(BusSettings(mode="router", listen=[endpoint], connect=[]), "router") as hub:
        sub = hub.subscribe_raw("cnav/r4/**")
        env = {**os.environ, "CNAV_ZENOH_MODE": "client", "CNAV_ZENOH_CONNECT": endpoint}
        # --wait is the most it waits for the subscribers; with the router's subscription known at once,
        # every message arrives (a put made before that would be lost, which a fixed pause only hoped to avoid).
        r = subprocess.run([sys.executable, "-m", "contextnav.cli", "replay", str(path), "--speed", "0",
                            "--wait", "30"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=90)
        assert r.returncode == 0 and r.stdout.startswith("replayed 4 messages"), r.stderr
        assert "no subscriber" not in r.stderr
        got = [sub.get(timeout_s=10) for _ in sent]
    assert [(k, p) for k, p, _ in got] == sent
