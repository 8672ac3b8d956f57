"""A set of (ref, tgt, rtype) relations that folds restatements and refuses contradictions.

"B above A" and "A below B" state the same fact; so do left/right and front/behind swapped, and "near"
either way round. Two relations contradict when they give one ordered pair opposite directions, or
the same direction both ways round ("B above A" and "A above B").
"""

from __future__ import annotations

from typing import Literal

INVERSE = {"left": "right", "right": "left", "front": "behind", "behind": "front", "above": "below",
           "below": "above", "near": "near"}


class RelationSet:
    def __init__(self) -> None:
        self._facts: set[tuple[str, str, str]] = set()
        self.items: list[tuple[str, str, str]] = []

    def add(self, ref: str, tgt: str, rtype: str) -> Literal["added", "duplicate", "contradiction", "self"]:
        if ref == tgt:
            return "self"
        fact = (ref, tgt, rtype)
        if fact in self._facts:
            return "duplicate"
        inv = INVERSE[rtype]
        if rtype != "near" and ((ref, tgt, inv) in self._facts or (tgt, ref, rtype) in self._facts):
            return "contradiction"
        self._facts.add(fact)
        self._facts.add((tgt, ref, inv))
        self.items.append(fact)
        return "added"


def fold_denied(denied: list[tuple[str, str, str]], stated: list[tuple[str, str, str]]
                ) -> tuple[list[tuple[str, str, str]], list[tuple[str, str, str]]]:
    """Denied relations with restatements folded, split into (kept, dropped): a denied relation that
    a stated one also asserts is dropped, since the text contradicts itself there."""
    asserted = RelationSet()
    for fact in stated:
        asserted.add(*fact)
    kept, dropped = [], []
    seen = RelationSet()
    for fact in denied:
        if asserted.add(*fact) == "duplicate":
            dropped.append(fact)
        elif seen.add(*fact) == "added":
            kept.append(fact)
    return kept, dropped
