"""Goals that arrive as ``std_msgs/String`` on ``contextnav/goal``, posted to the planner's ``POST /goals``.

The text is the goal description; a JSON object instead may carry the other fields of the planner's
``GoalCreate`` (``text``, ``target``, ``intrinsic_text``, ``extrinsic_text``, ``episode_id``, ``options``).
The robot is always this adapter's. A new goal replaces a running one (``?replace=true``): on a robot the
newest instruction wins. Posting happens on this module's own thread, so a slow parser never holds frames.
"""

from __future__ import annotations

import json
import logging
import queue
import threading
from collections.abc import Callable
from typing import Any

import httpx

log = logging.getLogger(__name__)

GOAL_FIELDS = ("text", "target", "intrinsic_text", "extrinsic_text", "episode_id", "options")
MAX_GOAL_CHARS = 2000


def goal_body(text: str, robot: str) -> dict[str, Any]:
    """The ``POST /goals`` body of a goal string; ValueError for an empty or unusable one."""
    text = text.strip()
    if not text:
        raise ValueError("empty goal")
    if len(text) > 4 * MAX_GOAL_CHARS:
        raise ValueError(f"goal of {len(text)} characters")
    body: dict[str, Any]
    if text.startswith("{"):
        try:
            parsed = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"goal looks like JSON but is not: {exc}") from None
        if not isinstance(parsed, dict):
            raise ValueError("a JSON goal must be an object")
        unknown = sorted(set(parsed) - set(GOAL_FIELDS))
        if unknown:
            raise ValueError(f"unknown goal fields {unknown}; known: {', '.join(GOAL_FIELDS)}")
        body = dict(parsed)
    else:
        body = {"text": text}
    body["robot"] = robot
    return body


Poster = Callable[[dict[str, Any]], int]


def http_poster(planner_url: str, api_token: str | None, timeout_s: float = 60.0) -> Poster:
    """A function posting a body to ``{planner_url}/goals?replace=true``; returns the HTTP status."""
    headers = {"Authorization": f"Bearer {api_token}"} if api_token else {}

    def post(body: dict[str, Any]) -> int:
        r = httpx.post(f"{planner_url.rstrip('/')}/goals", params={"replace": "true"}, json=body,
                       headers=headers, timeout=timeout_s)
        if r.status_code >= 300:
            log.warning("planner refused goal %r: %s %s", body.get("text"), r.status_code, r.text[:300])
        return r.status_code

    return post


class GoalForwarder:
    """A bounded queue of goal bodies and the thread that posts them (newest kept when full)."""

    def __init__(self, post: Poster, maxsize: int = 4):
        self._post = post
        self._q: queue.Queue[dict[str, Any] | None] = queue.Queue(maxsize)
        self.posted = 0
        self.failed = 0
        self.last_status: int | None = None
        self._thread = threading.Thread(target=self._run, name="ros2-goals", daemon=True)
        self._thread.start()

    def submit(self, body: dict[str, Any]) -> None:
        self._put(body)

    def _put(self, body: dict[str, Any] | None) -> None:
        while True:
            try:
                self._q.put_nowait(body)
                return
            except queue.Full:
                try:
                    self._q.get_nowait()
                    self.failed += 1     # an older goal nobody will see: counted as not delivered
                except queue.Empty:
                    pass

    def _run(self) -> None:
        while (body := self._q.get()) is not None:
            try:
                self.last_status = self._post(body)
                ok = self.last_status < 300
            except httpx.HTTPError as exc:
                log.warning("cannot post goal to the planner: %s", exc)
                ok = False
            if ok:
                self.posted += 1
            else:
                self.failed += 1

    def close(self, timeout_s: float = 2.0) -> None:
        self._put(None)      # pushes out a waiting goal if need be: closing must not wait on a full queue
        self._thread.join(timeout_s)
