"""Where a description denies something: negation cues and the words each one covers.

"A chair, not the one by the window", "neither red nor blue", "the mug on the counter rather than the
one next to the kettle": a relation phrase or an attribute inside a cue's scope is ruled out, not stated.

Cues are the negators "not", "n't", "never", "neither", "nor" and the contrastive "rather than" /
"instead of", which deny what follows them. A scope runs from its cue to the end of the cue's clause:
a sentence end, ``;`` or ``:``, a comma, a contrastive conjunction ("but", "yet", "though", "while",
...), or "and"/"or" that starts a new predicate ("isn't black and stands by the desk") rather than
coordinating two denied things ("not next to the lamp or the sofa", "neither pink nor purple").

Not cues: "not only" / "not just" (emphasis), and any "not" that belongs to a relation phrase ("not far
from" means near); the caller passes those words as ``skip``. Existence negation ("a bed with no
headboard", "without a lamp") is not handled: it denies an object, not a relation or an attribute.
"""

from __future__ import annotations

import re
from collections.abc import Collection, Sequence

from services.llm_parser.nlp import Word

NEGATORS = frozenset({"not", "n't", "never", "neither", "nor"})
# Two-word cues that deny what follows: "X rather than Y", "X instead of Y".
CONTRASTIVE = frozenset({("rather", "than"), ("instead", "of")})
_EMPHASIS = frozenset({"only", "just", "merely", "simply"})  # "not only ... but also": nothing is denied
_CLAUSE_END = frozenset({".", "!", "?", ";", ":", ",", "(", ")", "but", "yet", "though", "although", "while",
                         "whereas", "however"})
_NEW_PREDICATE = frozenset({"VERB", "AUX", "PRON"})

Scope = tuple[int, int]  # word indices [start, end)


def negation_scopes(words: Sequence[Word], skip: Collection[int] = ()) -> list[Scope]:
    """The scopes of the negation cues in ``words`` (ordered, non-overlapping); ``skip``: word indices
    that cannot be cues (they belong to relation phrases)."""
    out: list[Scope] = []
    n = len(words)
    k = 0
    while k < n:
        size = _cue_size(words, k, skip)
        if not size:
            k += 1
            continue
        end = k + size
        while end < n and not _ends_scope(words, end):
            end += 1
        out.append((k, end))
        k = end
    return out


def _cue_size(words: Sequence[Word], k: int, skip: Collection[int]) -> int:
    """How many words the negation cue at ``k`` has (0: none there)."""
    if k in skip:
        return 0
    w = words[k].lower
    if w in NEGATORS:
        if k + 1 < len(words) and words[k + 1].lower in _EMPHASIS:
            return 0
        return 1
    if k + 1 < len(words) and (w, words[k + 1].lower) in CONTRASTIVE and k + 1 not in skip:
        return 2
    return 0


def _ends_scope(words: Sequence[Word], k: int) -> bool:
    w = words[k]
    if w.lower in _CLAUSE_END:
        return True
    if w.lower in ("and", "or") and k + 1 < len(words):
        nxt = words[k + 1]
        # "... and stands by the fridge", "... and it is": a new predicate; "... or the sofa": more denied.
        return nxt.pos in _NEW_PREDICATE and nxt.lower not in NEGATORS
    return False


def in_scope(scopes: Sequence[Scope], k: int) -> bool:
    """True if word ``k`` lies inside one of ``scopes``."""
    return any(a <= k < b for a, b in scopes)


def alternatives(value: str) -> list[str]:
    """A denied value split at "or"/"nor": "not red or blue" denies red and denies blue. "black and
    white" stays whole (it names one two-coloured look)."""
    parts = [p.strip(" ,") for p in re.split(r"\b(?:or|nor)\b", value)]
    return [p for p in parts if p] or [value]


def split_denied_context(context: dict[str, list[str]], stated: Collection[str], denied: Collection[str],
                         target: str, keep: Collection[str] = ()) -> dict[str, list[str]]:
    """Move out of ``context`` (in place) and return the labels that only denied relations name: no
    stated relation names them and they are not in ``keep`` (labels also mentioned outside a
    negation). Nothing requires such an object near the target; it is only detected."""
    return {lab: context.pop(lab) for lab in list(context)
            if lab != target and lab in denied and lab not in stated and lab not in keep}
