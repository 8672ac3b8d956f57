"""services/common/runtime.py: a service's bus (readiness check, details, liveliness token) over real Zenoh
peers on loopback, and the Worker thread that outlives a failing step."""

from __future__ import annotations

import logging
import threading

import pytest

from stack.launcher import free_port
from services.common.bus import Bus, BusSettings
from services.common.http import ServiceState
from services.common.keys import all_alive
from services.common.runtime import Worker, configure_logging, open_service_bus
from tests.helpers import eventually

pytestmark = pytest.mark.timeout(60)


def test_open_service_bus_declares_the_token_and_the_bus_check() -> None:
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    watcher = Bus(BusSettings(mode="peer", listen=[endpoint], connect=[]), "watcher").open()
    try:
        alive = watcher.watch_alive(all_alive())
        state = ServiceState("mapping")
        bus = open_service_bus(state, "mapping", "r3", BusSettings(mode="peer", connect=[endpoint], listen=[]))
        try:
            eventually(lambda: alive.alive() == {"cnav/r3/alive/mapping"}, "the service's liveliness token")
            assert state.checks["bus"]() is True
            assert state.details["zenoh_mode"]() == "peer" and state.details["zenoh_endpoints"]() == endpoint
            health = state.health()
            assert health.ready and health.checks == {"bus": True}
        finally:
            bus.close()
        # Closing the bus withdraws the token (what the planner's degraded mode watches) and the check fails.
        eventually(lambda: alive.alive() == set(), "the token withdrawn")
        assert state.checks["bus"]() is False and not state.health().ready
    finally:
        watcher.close()


def test_open_service_bus_refuses_an_unknown_service() -> None:
    with pytest.raises(ValueError, match="unknown service"):
        open_service_bus(ServiceState("x"), "nosuch", "r0", BusSettings(mode="peer", listen=[], connect=[]))


def test_worker_counts_failing_steps_and_keeps_running() -> None:
    calls: list[int] = []
    enough = threading.Event()

    def step() -> None:
        calls.append(len(calls))
        if len(calls) >= 6:
            enough.set()
        if len(calls) % 2:
            raise RuntimeError("a bad message")      # every other step fails

    w = Worker("flaky", step).start()
    try:
        assert enough.wait(10), f"only {len(calls)} steps ran"
        assert w.errors >= 3 and not w.stopping and w._thread.is_alive()
    finally:
        w.stop()
    assert w.stopping and not w._thread.is_alive()   # stop() joined it: no further step can run


def test_worker_idles_between_steps_and_stops_from_its_own_step() -> None:
    steps: list[int] = []
    ran = threading.Event()

    def step() -> None:
        steps.append(1)
        ran.set()
        w.stop()                                    # from the worker's own thread: no self-join deadlock

    w = Worker("self-stopping", step, idle_s=0.01)
    w.start()
    assert ran.wait(10)
    w._thread.join(5)
    assert not w._thread.is_alive() and steps == [1] and w.errors == 0


def test_configure_logging_sets_the_root_level() -> None:
    root = logging.getLogger()
    level, handlers = root.level, list(root.handlers)
    try:
        for h in list(root.handlers):
            root.removeHandler(h)                   # basicConfig only acts on an unconfigured root
        configure_logging("warning")
        assert root.level == logging.WARNING and root.handlers
    finally:
        for h in list(root.handlers):
            root.removeHandler(h)
        for h in handlers:
            root.addHandler(h)
        root.setLevel(level)
