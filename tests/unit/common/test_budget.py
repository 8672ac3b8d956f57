"""Per-step CPU and wall counters: what a span records and how /metrics text is read back."""

import time

from prometheus_client import generate_latest

from services.common.budget import Span, measure, parse_budgets


def _busy(seconds: float) -> None:
    end = time.thread_time() + seconds
    while time.thread_time() < end:
        pass


def test_spans_count_cpu_and_wall_separately() -> None:
    before = parse_budgets(generate_latest().decode()).get("test-stage", {})
    with measure("test-service", "test-stage"):
        _busy(0.03)
        time.sleep(0.05)          # wall time that is not CPU time
    span = Span()
    time.sleep(0.01)              # a span that is never recorded counts nothing
    del span
    after = parse_budgets(generate_latest().decode())["test-stage"]
    assert after["steps"] - before.get("steps", 0.0) == 1
    cpu = after["cpu_s"] - before.get("cpu_s", 0.0)
    wall = after["wall_s"] - before.get("wall_s", 0.0)
    assert 0.025 <= cpu < 0.07
    assert wall >= cpu + 0.045
    assert parse_budgets(generate_latest().decode())["process"]["cpu_s"] > 0
