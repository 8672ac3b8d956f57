"""The goal parser: picks a backend by name, caches results, never lets odd text crash a caller."""

from __future__ import annotations

import threading
from collections import OrderedDict

from services.common.messages import ParsedGoal
from services.llm_parser.backends import BACKENDS, ParserBackend
from services.llm_parser.backends.rules import RulesParser
from services.llm_parser.goal_text import GoalText, GoalTextError
from services.llm_parser.settings import Settings


class UnknownBackend(GoalTextError):
    def __init__(self, name: str):
        super().__init__("backend", f"unknown backend '{name}' (known: {', '.join(BACKENDS)})")


class GoalParser:
    """Front of the service: ``parse(goal, backend=None)`` with an LRU cache per backend.

    The llm backend keeps its own cache keyed by (caption, target, model); this one saves the rules
    backend's spaCy pass for repeated goals (the planner re-posts the same goal text per episode).
    """

    def __init__(self, settings: Settings | None = None):
        self.settings = settings or Settings()
        self.rules = RulesParser()
        self._llm: ParserBackend | None = None
        self._lock = threading.Lock()
        self._cache: OrderedDict[tuple, ParsedGoal] = OrderedDict()
        self.stats = {"parses": 0, "cache_hits": 0, "llm_fallbacks": 0}

    @property
    def llm(self) -> ParserBackend:
        with self._lock:
            if self._llm is None:
                from services.llm_parser.backends.llm import LLMParser

                self._llm = LLMParser(self.settings, self.rules)
            return self._llm

    def backend(self, name: str | None) -> ParserBackend:
        name = name or self.settings.backend
        if name == "rules":
            return self.rules
        if name == "llm":
            return self.llm
        raise UnknownBackend(name)

    def parse(self, goal: GoalText, backend: str | None = None) -> ParsedGoal:
        impl = self.backend(backend)
        key = (impl.name, goal)
        with self._lock:
            self.stats["parses"] += 1
            hit = self._cache.get(key)
            if hit is not None:
                self._cache.move_to_end(key)
                self.stats["cache_hits"] += 1
                return hit.model_copy(deep=True)
        try:
            out = impl.parse(goal)
        except ValueError as exc:  # e.g. no target could be inferred
            msg = str(exc)
            field = msg.split(":", 1)[0] if ":" in msg else "text"
            raise GoalTextError(field, msg.split(":", 1)[-1].strip()) from exc
        if impl.name == "llm" and out.backend != "llm":
            self.stats["llm_fallbacks"] += 1
        if self.settings.cache_size:
            with self._lock:
                self._cache[key] = out
                while len(self._cache) > self.settings.cache_size:
                    self._cache.popitem(last=False)
        return out.model_copy(deep=True)
