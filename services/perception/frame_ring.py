"""A bounded ring of recent frames and their detections per robot, for VQA on past steps."""

from __future__ import annotations

import threading
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np

from services.perception.backends.base import Candidate, FrameInput


@dataclass
class RingEntry:
    frame: FrameInput
    candidates: list[Candidate] = field(default_factory=list)


class FrameRing:
    """Newest ``size`` entries keyed by (episode_id, step); thread-safe."""

    def __init__(self, size: int):
        if size < 1:
            raise ValueError("ring size must be >= 1")
        self.size = size
        self._d: OrderedDict[tuple[str, int], RingEntry] = OrderedDict()
        self._lock = threading.Lock()
        self.evicted = 0

    def put(self, entry: RingEntry) -> None:
        key = (entry.frame.episode_id, entry.frame.step)
        with self._lock:
            self._d.pop(key, None)
            self._d[key] = entry
            while len(self._d) > self.size:
                self._d.popitem(last=False)
                self.evicted += 1

    def get(self, episode_id: str, step: int) -> RingEntry | None:
        with self._lock:
            return self._d.get((episode_id, step))

    def newest(self) -> RingEntry | None:
        with self._lock:
            return next(reversed(self._d.values()), None)

    def steps(self) -> list[tuple[str, int]]:
        with self._lock:
            return list(self._d)

    def __len__(self) -> int:
        return len(self._d)


def nbytes_of(entry: RingEntry) -> int:
    """Memory held by one entry, bytes (for /health)."""
    n = entry.frame.rgb.nbytes
    if entry.frame.instance_ids is not None:
        n += entry.frame.instance_ids.nbytes
    return n + sum(int(np.asarray(c.mask).nbytes) for c in entry.candidates)
