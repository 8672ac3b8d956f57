"""A separate process for the bus contract tests: echoes typed messages and reports reject counts.

Run as ``python bus_echo_peer.py ENDPOINT``: connects as a Zenoh peer to ENDPOINT, subscribes to
``cnav/r0/test/{Type}`` for every message type, re-publishes each decoded message on
``cnav/r0/echo/{Type}``, and answers ``cnav/r0/test/counts`` with a Health message whose details hold the
per-type received/rejected counts.
"""

from __future__ import annotations

import sys
import threading

from services.common import messages as m
from services.common.bus import Bus, BusSettings


def main(endpoint: str) -> None:
    settings = BusSettings(mode="peer", connect=[endpoint], listen=[])
    with Bus(settings, "echo-peer") as bus:
        subs = {t.__name__: bus.subscribe(f"cnav/r0/test/{t.__name__}", t, maxsize=256) for t in m.ALL_MESSAGES}
        pubs = {name: bus.publisher(f"cnav/r0/echo/{name}") for name in subs}

        def counts(_req: m.Health, _arrays: dict, _key: str) -> tuple[m.Health, None]:
            details = {}
            for name, sub in subs.items():
                details[f"{name}.received"] = str(sub.counts.received)
                details[f"{name}.rejected"] = str(sub.counts.rejected)
            return m.Health(service="echo-peer", status="ok", ready=True, details=details), None

        bus.queryable("cnav/r0/test/counts", m.Health, counts)
        stop = threading.Event()

        def pump(name: str) -> None:
            while not stop.is_set():
                got = subs[name].get(timeout_s=0.2)
                if got is not None:
                    pubs[name].put(got.msg, got.arrays)

        threads = [threading.Thread(target=pump, args=(n,), daemon=True) for n in subs]
        for t in threads:
            t.start()
        print("echo-peer ready", flush=True)
        sys.stdin.read()  # runs until the test closes our stdin
        stop.set()
        for t in threads:
            t.join(1.0)


if __name__ == "__main__":
    main(sys.argv[1])
