"""Clients rejoin a restarted router on their own, soon (``CNAV_ZENOH_RECONNECT_MAX_S``).

Real processes on loopback: ``contextnav serve router`` is killed with ``kill -9`` and started again on
the same port; two client sessions (one holding a liveliness token, one watching it) reconnect without
being reopened. The router stays away for 3 s (then takes about a second to start): with zenoh's own
retry schedule (tries 1 s, 3 s and 7 s after the loss) the clients rejoined about 3 s after it listened
again; with the bus's (0.1 s doubling to at most 0.5 s) within half a second.
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
import time

import pytest

from stack.launcher import free_port
from services.common.bus import Bus, BusSettings

pytestmark = pytest.mark.timeout(120)


def _router(port: int) -> subprocess.Popen:
    env = dict(os.environ, CNAV_ROUTER_PORT=str(port))
    return subprocess.Popen([sys.executable, "-m", "contextnav.cli", "serve", "router"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def _listening(port: int, timeout_s: float = 60.0) -> None:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as s:
            s.settimeout(0.2)
            if s.connect_ex(("127.0.0.1", port)) == 0:
                return
        time.sleep(0.01)
    raise AssertionError(f"router not listening on {port} after {timeout_s:.0f} s")


def test_retry_schedule_is_in_the_zenoh_config() -> None:
    retry = json.loads(BusSettings(reconnect_max_s=0.5).to_config().get_json("connect/retry"))
    assert retry == {"period_init_ms": 100, "period_max_ms": 500, "period_increase_factor": 2.0}
    assert json.loads(BusSettings(mode="router", listen=["tcp/127.0.0.1:1"]).to_config().get_json("connect/retry")) \
        is None


def test_clients_rejoin_a_restarted_router_within_the_retry_period() -> None:
    port = free_port()
    proc = _router(port)
    buses: list[Bus] = []
    try:
        _listening(port)
        settings = BusSettings(mode="client", connect=[f"tcp/127.0.0.1:{port}"], reconnect_max_s=0.5)
        holder, watcher = Bus(settings, "holder").open(), Bus(settings, "watcher").open()
        buses += [holder, watcher]
        holder.declare_alive("cnav/r/alive/holder")
        alive = watcher.watch_alive("cnav/*/alive/*")
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not alive.is_alive("cnav/r/alive/holder"):
            time.sleep(0.01)
        assert alive.is_alive("cnav/r/alive/holder")
        rejoin = []
        for _ in range(2):
            os.kill(proc.pid, 9)
            proc.wait(10)
            t_down = time.monotonic()
            deadline = t_down + 5
            # Each session notices the dead link on its own: wait for both, not just the watcher.
            while time.monotonic() < deadline and (alive.is_alive("cnav/r/alive/holder") or holder.connected()):
                time.sleep(0.005)
            assert not alive.is_alive("cnav/r/alive/holder") and not holder.connected()
            # The outage itself: the router stays away 3 s (past zenoh's own 1 s and 1 + 2 s tries).
            time.sleep(max(0.0, 3.0 - (time.monotonic() - t_down)))
            proc = _router(port)
            _listening(port)
            t_up = time.monotonic()
            deadline = t_up + 10
            while time.monotonic() < deadline and not (alive.is_alive("cnav/r/alive/holder") and holder.connected()):
                time.sleep(0.005)
            assert alive.is_alive("cnav/r/alive/holder"), "the token did not come back"
            rejoin.append(time.monotonic() - t_up)
        print(f"\nrejoined a restarted router {', '.join(f'{x * 1000:.0f}' for x in rejoin)} ms after it listened")
        # 0.5 s between tries, plus the handshake and the token's way through the router; zenoh's own
        # 1/2/4 s schedule rejoins 3.4 s after the router is back, so 2.5 s still tells the two apart
        # with room for a loaded machine.
        assert max(rejoin) < 2.5, rejoin
    finally:
        for b in buses:
            b.close()
        proc.kill()
        proc.wait(10)
