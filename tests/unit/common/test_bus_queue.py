"""Bounded subscriber queues over a real Zenoh session: per-key limits keep one flooding robot from
pushing out another robot's samples."""

from __future__ import annotations

import time

import pytest

from contextnav.launcher import free_port
from services.common.bus import Bus, BusSettings
from services.common.messages import Action

pytestmark = pytest.mark.timeout(60)


def _pair():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    a = Bus(BusSettings(mode="peer", listen=[endpoint], connect=[]), "a").open()
    b = Bus(BusSettings(mode="peer", connect=[endpoint], listen=[]), "b").open()
    return a, b


def _act(robot: str, step: int) -> Action:
    return Action(episode_id="e", step=step, robot=robot, action="forward")


def _wait_accounted(sub, n: int, timeout_s: float = 10.0) -> None:
    """Wait until all ``n`` published samples are either queued or counted as dropped (each arrival is
    one or the other), instead of sleeping and hoping."""
    deadline = time.monotonic() + timeout_s
    while len(sub) + sub.counts.dropped < n:
        assert time.monotonic() < deadline, f"only {len(sub) + sub.counts.dropped} of {n} samples arrived"
        time.sleep(0.01)


def test_per_key_limit_protects_other_keys():
    a, b = _pair()
    try:
        sub = b.subscribe("cnav/*/action", Action, maxsize=16, drop_oldest=True, per_key=2)
        quiet = a.publisher("cnav/quiet/action")
        noisy = a.publisher("cnav/noisy/action")
        assert quiet.wait_matched(5) and noisy.wait_matched(5)
        quiet.put(_act("quiet", 0))
        for i in range(200):
            noisy.put(_act("noisy", i))
        _wait_accounted(sub, 201)
        got = []
        while (r := sub.get_nowait()) is not None:
            got.append((r.msg.robot, r.msg.step))
        assert ("quiet", 0) in got
        noisy_steps = [s for robot, s in got if robot == "noisy"]
        assert len(noisy_steps) <= 2 and noisy_steps[-1] == 199  # the newest survive
        assert sub.counts.dropped >= 198
    finally:
        b.close()
        a.close()


def test_without_per_key_a_flood_evicts_everyone():
    a, b = _pair()
    try:
        sub = b.subscribe("cnav/*/action", Action, maxsize=16, drop_oldest=True)
        quiet = a.publisher("cnav/quiet/action")
        noisy = a.publisher("cnav/noisy/action")
        assert quiet.wait_matched(5) and noisy.wait_matched(5)
        quiet.put(_act("quiet", 0))
        for i in range(200):
            noisy.put(_act("noisy", i))
        _wait_accounted(sub, 201)
        robots = set()
        while (r := sub.get_nowait()) is not None:
            robots.add(r.msg.robot)
        assert robots == {"noisy"} and len(sub) == 0
    finally:
        b.close()
        a.close()
