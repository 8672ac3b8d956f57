"""Parser backends behind one small interface (:class:`ParserBackend`), chosen by name."""

from __future__ import annotations

from typing import Protocol

from services.common.messages import ParsedGoal
from services.llm_parser.goal_text import GoalText

BACKENDS = ("rules", "llm")


class ParserBackend(Protocol):
    """Turns a validated goal text into a :class:`ParsedGoal`. Implementations are thread-safe."""

    name: str

    def parse(self, goal: GoalText) -> ParsedGoal:
        """Parse one goal; never raises for odd text (problems go into ``warnings``)."""
        ...
