"""Per-step CPU and wall time of each service, as Prometheus counters on ``/metrics``.

Every service wraps the work one lock-step step costs it (the simulator's apply + render + publish,
perception's frame, mapping's frame and detections, the planner's decision) in :func:`measure`:

* ``cnav_step_cpu_seconds_total{service,stage}``: CPU seconds of the thread that did the work
  (``time.thread_time``; Zenoh's own threads and other requests are not in it);
* ``cnav_step_wall_seconds_total{service,stage}``: wall seconds of the same span;
* ``cnav_steps_total{service,stage}``: how many spans.

Their ratios are the per-step budget; ``process_cpu_seconds_total`` (prometheus_client's process
collector, every thread of the process) next to them says what the rest of the process costs.
``contextnav bench loop`` and ``bench all`` read both.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from prometheus_client import Counter

STEP_CPU_S = Counter("cnav_step_cpu_seconds_total", "CPU seconds of the handling thread per step span",
                     ["service", "stage"])
STEP_WALL_S = Counter("cnav_step_wall_seconds_total", "wall seconds per step span", ["service", "stage"])
STEPS = Counter("cnav_steps_total", "step spans measured", ["service", "stage"])


class Span:
    """A span started now; :meth:`record` counts it (for loops that know only at the end whether a
    step happened)."""

    def __init__(self) -> None:
        self.cpu0_s, self.wall0_s = time.thread_time(), time.perf_counter()

    def record(self, service: str, stage: str) -> None:
        cpu, wall, n = _children(service, stage)
        cpu.inc(max(0.0, time.thread_time() - self.cpu0_s))
        wall.inc(max(0.0, time.perf_counter() - self.wall0_s))
        n.inc()


_CHILDREN: dict[tuple[str, str], tuple[Any, Any, Any]] = {}


def _children(service: str, stage: str) -> tuple[Any, Any, Any]:
    # ``Counter.labels`` takes a lock and builds a key on every call: look each child up once.
    key = (service, stage)
    got = _CHILDREN.get(key)
    if got is None:
        got = _CHILDREN[key] = (STEP_CPU_S.labels(service, stage), STEP_WALL_S.labels(service, stage),
                                STEPS.labels(service, stage))
    return got


@contextmanager
def measure(service: str, stage: str) -> Iterator[None]:
    """Count the CPU and wall time of the enclosed block as one ``stage`` step of ``service``."""
    span = Span()
    try:
        yield
    finally:
        span.record(service, stage)


def parse_budgets(metrics_text: str) -> dict[str, dict[str, float]]:
    """``{stage: {"cpu_s", "wall_s", "steps"}}`` plus ``{"process": {"cpu_s"}}`` from a ``/metrics`` text."""
    from prometheus_client.parser import text_string_to_metric_families

    out: dict[str, dict[str, float]] = {}
    names = {"cnav_step_cpu_seconds": "cpu_s", "cnav_step_wall_seconds": "wall_s", "cnav_steps": "steps"}
    for fam in text_string_to_metric_families(metrics_text):
        if fam.name == "process_cpu_seconds":
            for s in fam.samples:
                out.setdefault("process", {})["cpu_s"] = float(s.value)
        elif fam.name in names:
            for s in fam.samples:
                if s.name.endswith("_total"):
                    out.setdefault(s.labels.get("stage", "?"), {})[names[fam.name]] = float(s.value)
    return out
