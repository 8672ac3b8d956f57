"""The embedded, deterministic parser backend: spaCy tokens + lexicons + linear rules.

Pipeline over the caption's words (see :mod:`services.llm_parser.nlp`):

1. frame-relative position phrases ("on the left side of the image", "in the background");
2. colour spans ("dark brown", "black and white", "blue with white accents") and shape words;
3. object mentions by longest match against the category lexicon (lemmas, so plurals match), plus the
   target string itself and pronouns ("it", "its") that stand for the target;
4. relation phrases ("on top of", "next to", "to the left of", "between ... and ...") with their object
   (the mention after the phrase) and subject (the mention the phrase attaches to: the nearest one
   before it in the clause, the antecedent of "which"/"that", the sentence head after a comma, or the
   mention after a fronted phrase such as "Next to the bed is a lamp");
5. attributes: a colour/shape attaches to the noun it precedes ("a white sofa") or, predicatively, to
   the mention before a copula ("the sofa is grey", "its color is white"); only the target's count.

Relations mean "tgt is rtype of ref". Nothing is invented: every object comes from a span of the text.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from services.common.messages import (
    AttributeType,
    Intrinsic,
    NegatedAttribute,
    ParsedGoal,
    PartAttribute,
    Relation,
    RelationType,
)
from services.llm_parser import lexicon as lx
from services.llm_parser.goal_text import GoalText
from services.llm_parser.negation import Scope, alternatives, in_scope, negation_scopes, split_denied_context
from services.llm_parser.nlp import Word, words_of
from services.llm_parser.questions import negated_attribute, part_attribute, template_questions
from services.llm_parser.relation_set import RelationSet, fold_denied

NAME = "rules"

PRONOUNS = frozenset({"it", "its", "itself", "they", "them", "their"})
RELATIVE = frozenset({"which", "that", "who", "whose"})
WITH_MARKERS = frozenset({"with", "has", "have", "having", "featuring", "holding", "holds", "supporting",
                          "supports", "carrying", "carries", "bearing"})
CLAUSE_CONJ = frozenset({"and", "but", "while", "whereas", "or"})
SENT_END = frozenset({".", "!", "?", ";"})
# Words that may sit between a fronted phrase and its subject ("Next to the bed there is a lamp").
FRONTED_FILLER = frozenset({",", "there", "is", "are", "'s", "was", "were", "sits", "sit", "stands", "stand",
                            "hangs", "hang", "lies", "lie", "rests", "rest", "you", "can", "could", "see",
                            "we", "one", "find", "will", "'ll", "may", "might", "notice", "spot", "placed",
                            "a", "an", "the", "some", "two", "three", "several", "another", "also", "stood",
                            "hung", "located", "positioned", "situated", "sitting", "standing", "hanging",
                            "resting", "lying", "be", "should", "appears", "appear", "faces", "face", "leans", "lean"})
DETERMINERS = frozenset({"a", "an", "the", "this", "that", "these", "those", "some", "two", "three", "four",
                         "five", "several", "many", "few", "another", "other", "each", "both", "either",
                         "one", "its", "his", "her", "their", "my", "your", "our", "any", "all", "pair",
                         "couple", "of", "small", "large", "big", "tiny", "little", "tall", "short", "long",
                         "wide", "narrow", "low", "high", "huge", "medium", "same", "single", "double",
                         "old", "new", "modern", "vintage", "antique", "simple", "plain", "fancy", "cozy",
                         "nice", "beautiful", "decorative", "framed", "potted", "open", "closed", "empty",
                         "full", "main", "second", "first", "third", "nearby", "neat", "striped", "patterned",
                         "floral", "soft", "fluffy", "comfortable", "sturdy", "slim", "thin", "thick", "heavy"})

# Relation phrases: words -> (rtype | "between", passive). Passive phrases swap roles
# ("X topped with Y": Y above X; "X flanked by Y": Y near X).
_REL: dict[tuple[str, ...], tuple[str, bool]] = {}


def _add(rtype: str, *phrases: str, passive: bool = False) -> None:
    for p in phrases:
        _REL[tuple(p.split())] = (rtype, passive)


_add("above", "on top of", "on the top of", "at the top of", "atop", "on", "onto", "upon", "above", "over",
     "on top", "up on", "resting on", "sitting on", "perched on", "hanging over", "hanging above",
     "mounted above", "mounted over", "hung above", "hung over", "placed on", "set on", "standing on",
     "on the edge of")
_add("above", "topped with", "topped by", "covered with", "covered by", "covered in", passive=True)
_add("below", "under", "underneath", "beneath", "below", "under neath", "hanging from", "tucked under")
_add("near", "next to", "beside", "besides", "by", "near", "nearby", "near to", "close to", "closest to",
     "nearest to", "adjacent to", "alongside", "along", "around", "against", "at", "by the side of",
     "at the side of", "on the side of", "on either side of", "on both sides of", "on each side of",
     "at the foot of", "at the end of", "at the head of", "at the bottom of", "across from", "opposite",
     "opposite to", "opposite of", "facing", "faces", "face", "faced", "at the edge of", "on either side", "on both sides",
     "on each side", "on both sides", "on either side", "right by", "neighboring", "neighbouring", "not far from",
     "a few steps from", "within reach of", "to the side of", "next door to", "flank", "flanks", "flanking")
_add("near", "flanked by", "surrounded by", "accompanied by", "framed by", passive=True)
for _side in ("left", "right"):
    _add(_side, f"to the {_side} of", f"{_side} of", f"on the {_side} of", f"on the {_side} side of",
         f"at the {_side} of", f"to the {_side} side of", f"on the {_side}-hand side of",
         f"to the {_side}-hand side of", f"at the {_side} side of", f"on the {_side} hand side of")
_add("front", "in front of", "in the front of", "just in front of", "before")
_add("behind", "behind", "in back of", "at the back of", "in the back of", "at the rear of", "to the rear of",
     "back of")
_add("between", "between", "in between", "in the middle of", "amid", "amidst", "among", "amongst")
_MAX_REL = max(len(k) for k in _REL)
# Relation words that are also common nouns ("the face of the clock"): relations only as verbs.
_VERB_ONLY = frozenset({("face",), ("faces",), ("faced",)})
# Elliptical uses without an object ("a dresser with a mirror on top", "with a lamp nearby").
_ELLIPTIC = frozenset({("on", "top"), ("on", "it"), ("nearby",), ("above",), ("below",), ("underneath",),
                       ("beneath",), ("behind",), ("in", "front"), ("beside",), ("next", "to"),
                       ("on", "either", "side"), ("on", "both", "sides"), ("on", "each", "side")})
# "to its left", "on its right side": relative to the pronoun's referent.
_POSSESSIVE_SIDE = {"left": "left", "right": "right", "front": "front", "back": "behind"}

_FRAME_PREP = frozenset({"on", "in", "at", "to", "towards", "toward", "near"})
_FRAME_POS = {"left": ("h", "left"), "right": ("h", "right"), "left-hand": ("h", "left"),
              "right-hand": ("h", "right"), "center": ("h", "center"), "centre": ("h", "center"),
              "middle": ("h", "center"), "top": ("v", "top"), "upper": ("v", "top"), "bottom": ("v", "bottom"),
              "lower": ("v", "bottom"), "foreground": ("d", "front"), "background": ("d", "back")}
_FRAME_AREA = frozenset({"side", "part", "portion", "corner", "half", "edge", "area", "region", "section",
                         "third", "quadrant"})
_FRAME_INTENS = frozenset({"far", "very", "extreme", "top", "bottom", "upper", "lower"})


@dataclass
class Mention:
    start: int  # first word index
    end: int  # one past the last word index
    raw: str  # surface text, lower case
    canonical: str | None  # lexicon label; None for pronouns
    kind: str = "object"  # object | pronoun | weak (an unknown noun, used only if a relation names it)

    @property
    def is_pronoun(self) -> bool:
        return self.kind == "pronoun"


@dataclass
class RelPhrase:
    start: int
    end: int
    rtype: str
    passive: bool
    objects: list[Mention] = field(default_factory=list)
    elliptic: bool = False


@dataclass
class FramePhrase:
    start: int
    end: int
    positions: dict[str, str]  # axis (h/v/d) -> value


@dataclass
class Analysis:
    """What the rules found in one text, before the target is applied (also used by the llm backend
    to validate a model's replies against the caption)."""

    words: list[Word]
    mentions: list[Mention]
    relations: list[RelPhrase]
    frames: list[FramePhrase]
    colors: list[tuple[int, int, str]]  # (start, end, value)
    shapes: list[tuple[int, int, str]]
    sentence_of: list[int]
    ignored: list[str] = field(default_factory=list)  # instruction-like sentences left out
    ignored_spans: list[tuple[int, int]] = field(default_factory=list)  # their character spans
    negations: list[Scope] = field(default_factory=list)  # word spans a negation cue denies


# --------------------------------------------------------------------------------------------------
# Step 1-3: frames, colours/shapes, mentions


def _sentences(words: list[Word]) -> list[int]:
    out, s = [], 0
    for w in words:
        out.append(s)
        if w.lower in SENT_END:
            s += 1
    return out


def _frame_phrases(words: list[Word]) -> list[FramePhrase]:
    out: list[FramePhrase] = []
    n = len(words)
    i = 0
    while i < n:
        j = i
        if words[j].lower not in _FRAME_PREP:
            i += 1
            continue
        j += 1
        has_det = j < n and words[j].lower in ("the", "its", "this")
        if has_det:
            j += 1
        pos: dict[str, str] = {}
        k = j
        while k < n:
            lw = words[k].lower
            parts = lw.split("-") if "-" in lw and lw not in _FRAME_POS else [lw]
            got = False
            for part in parts:
                if part in _FRAME_POS:
                    axis, val = _FRAME_POS[part]
                    pos.setdefault(axis, val)
                    got = True
            if not got and not (lw in _FRAME_INTENS):
                break
            k += 1
        # "on the top": the top of an object ("a clock on the top"), not of the image.
        if not pos or k == j or (words[i].lower == "on" and set(pos) == {"v"}):
            i += 1
            continue
        if k < n and words[k].lower in _FRAME_AREA:
            k += 1
        if words[j - 1].lower == "its":  # "to its left" is a relation to the referent, not the frame
            i += 1
            continue
        if k < n and words[k].lower == "of":
            m = k + 1
            if m < n and words[m].lower in ("the", "this", "our", "your"):
                m += 1
            if m < n and words[m].lemma in lx.FRAME_WORDS:
                out.append(FramePhrase(i, m + 1, pos))
                i = m + 1
                continue
            i += 1  # "to the left of the sofa": a relation phrase, handled later
            continue
        if not has_det:  # "on top", "in front": not an image region
            i += 1
            continue
        out.append(FramePhrase(i, k, pos))
        i = k
    return out


def _colored_base(lw: str) -> str | None:
    """"honey-colored" -> "honey": a "-colored" compound names a colour whatever its first part is."""
    if lw.endswith(("-colored", "-coloured")):
        base = lw.rsplit("-", 1)[0]
        return base if base.replace("-", "").isalpha() else None
    return None


def _is_color_start(w: Word) -> bool:
    return lx.is_color_word(w.lower) or w.lower in lx.COLOR_MODIFIERS or _colored_base(w.lower) is not None


def _color_spans(words: list[Word], blocked: set[int]) -> list[tuple[int, int, str]]:
    """Maximal colour phrases: modifiers + colours joined by and/or/commas/slashes, plus "with <colour>
    <pattern noun>" extensions ("blue with white accents")."""
    spans: list[tuple[int, int, str]] = []
    n = len(words)
    i = 0
    while i < n:
        if i in blocked or not _is_color_start(words[i]):
            i += 1
            continue
        j = i
        toks: list[str] = []
        has_color = False
        while j < n and j not in blocked:
            lw = words[j].lower
            if lx.is_color_word(lw):
                toks.append(lw)
                has_color = True
                j += 1
            elif _colored_base(lw) is not None:
                toks.append(_colored_base(lw))
                has_color = True
                j += 1
            elif lw in lx.COLOR_MODIFIERS and j + 1 < n and (_is_color_start(words[j + 1])):
                toks.append(lw)
                j += 1
            elif lw in ("and", "or", "/", ",", "&") and has_color and j + 1 < n and _is_color_start(words[j + 1]) \
                    and _span_continues(words, j + 1):
                toks.append("and" if lw == "&" else lw)
                j += 1
            elif lw in ("shade", "tone") and j + 1 < n and words[j + 1].lower == "of":
                j += 2  # "a deep shade of green" -> "deep green"
            else:
                break
        if not has_color:
            i += 1
            continue
        # "blue with white accents": the pattern colour joins the base colour.
        if j + 2 < n and words[j].lower == "with":
            k = j + 1
            ext: list[str] = []
            while k < n and (lx.is_color_word(words[k].lower) or words[k].lower in lx.COLOR_MODIFIERS
                             or (words[k].lower in ("and", ",") and ext)):
                ext.append(words[k].lower)
                k += 1
            if ext and k < n and words[k].lemma in lx.PATTERN_NOUNS:
                toks += ["with", *ext, words[k].lower]
                j = k + 1
        value = " ".join(toks).replace(" ,", ",").strip(" ,")
        spans.append((i, j, value))
        i = j
    return spans


def _span_continues(words: list[Word], j: int) -> bool:
    """After "and", a colour continues the span unless it starts a new noun phrase's own colour
    ("a white sofa and red chair": "red" belongs to "chair"). Heuristic: the colour run after "and"
    must not be followed by a noun that differs from what follows the whole span; we accept the
    continuation when the next non-colour word is not a determiner."""
    k = j
    while k < len(words) and _is_color_start(words[k]):
        k += 1
    return k >= len(words) or words[k].lower not in ("a", "an", "the")


def _shape_spans(words: list[Word], blocked: set[int]) -> list[tuple[int, int, str]]:
    out = []
    for i, w in enumerate(words):
        if i not in blocked and lx.is_shape_word(w.lower):
            out.append((i, i + 1, w.lower))
    return out


def _forms(words: list[Word], i: int, n: int) -> list[str]:
    """Surface keys for words[i:i+n]: written form, and with the last word lemmatised."""
    head = [w.lower for w in words[i:i + n]]
    a = " ".join(head)
    b = " ".join(head[:-1] + [words[i + n - 1].lemma])
    return [b, a] if b != a else [a]


def _mentions(words: list[Word], blocked: set[int], target: str | None) -> list[Mention]:
    table = lx.surface_to_canonical()
    nonobj = {tuple(p.split()) for p in lx.NON_OBJECT_PHRASES}
    tgt_key = target.lower() if target else None
    max_n = 5
    out: list[Mention] = []
    n = len(words)
    i = 0
    while i < n:
        if i in blocked:
            i += 1
            continue
        lw = words[i].lower
        if lw in PRONOUNS or _pro_one(words, i):
            out.append(Mention(i, i + 1, lw, None, "pronoun"))
            i += 1
            continue
        hit: Mention | None = None
        for size in range(min(max_n, n - i), 0, -1):
            if any(k in blocked for k in range(i, i + size)):
                continue
            if tuple(w.lower for w in words[i:i + size]) in nonobj or \
                    tuple(w.lemma for w in words[i:i + size]) in nonobj:
                hit = Mention(i, i + size, "", None, "blocked")
                break
            if size == 1 and words[i].pos == "VERB" and words[i].lower != tgt_key:
                continue  # "seat yourself", "settle down": a verb, not the object noun
            for form in _forms(words, i, size):
                if tgt_key and form == tgt_key:
                    hit = Mention(i, i + size, " ".join(w.lower for w in words[i:i + size]), target)
                    break
                canon = table.get(form)
                if canon is not None:
                    hit = Mention(i, i + size, " ".join(w.lower for w in words[i:i + size]), canon)
                    break
            if hit:
                break
        if hit is None and words[i].pos in ("NOUN", "PROPN") and _maybe_object(words[i]):
            hit = Mention(i, i + 1, words[i].lower, words[i].lemma, "weak")
        # "a cabinet of light wood", "dark oak": a tone before a material is not the object "light".
        if hit is not None and hit.end - hit.start == 1 and words[i].lower in lx.COLOR_MODIFIERS \
                and i + 1 < n and words[i + 1].lemma in lx.MATERIALS:
            hit = None
            i += 1
            continue
        if hit is not None:
            if hit.kind != "blocked":
                out.append(hit)
            i = hit.end
        else:
            i += 1
    # Only the last noun of a compound is an object: "sofa cushion", "glass display shelf", "coffee table
    # book", "seat pad"; the nouns before it modify it. (A weak mention can be that last noun: the
    # weak-noun test leaves out verbs the tagger calls nouns, as in "a lamp stands".)
    kept: list[Mention] = []
    for k, m in enumerate(out):
        nxt = out[k + 1] if k + 1 < len(out) else None
        if not m.is_pronoun and nxt is not None and not nxt.is_pronoun and _same_compound(words, m.end, nxt.start):
            continue
        if _material_use(words, m):
            continue
        kept.append(m)
    return kept


def _same_compound(words: list[Word], a: int, b: int) -> bool:
    """True if words[a:b] (between two mentions) are nouns only, so both mentions are one compound."""
    return all(words[k].pos in ("NOUN", "PROPN") for k in range(a, b))


def _material_use(words: list[Word], m: Mention) -> bool:
    """A one-word mention that names a material in use, not an object: "the frame is black iron", "a
    shelf of dark glass": a singular material noun that is a copula's complement or the object of
    "of"/"in"/"from" (through colours and adjectives). With a determiner it is an object ("a glass")."""
    if m.end - m.start != 1 or m.kind != "object":
        return False
    w = words[m.start]
    if w.lemma not in lx.MATERIALS or w.lower != w.lemma:
        return False
    k = m.start - 1
    while k >= 0 and (_is_color_start(words[k]) or words[k].pos == "ADJ" or words[k].lemma in lx.MATERIALS):
        k -= 1
    return k >= 0 and (words[k].lower in ("of", "in", "from") or words[k].pos == "AUX")


def _pro_one(words: list[Word], i: int) -> bool:
    """"one" standing for a noun ("the one by the window", "the grey one"), not the numeral ("one lamp",
    "one of the chairs")."""
    if words[i].lower != "one":
        return False
    if i + 1 < len(words) and (words[i + 1].pos in ("NOUN", "PROPN", "ADJ", "NUM") or words[i + 1].lower == "of"):
        return False
    k = i - 1
    while k >= 0 and (words[k].pos == "ADJ" or _is_color_start(words[k]) or lx.is_shape_word(words[k].lower)
                      or words[k].lemma in lx.MATERIALS):
        k -= 1
    return k >= 0 and words[k].lower in ("the", "this", "that", "a", "another")


def _maybe_object(w: Word) -> bool:
    if w.lower in FRONTED_FILLER or w.lemma in FRONTED_FILLER:  # "lies", "stands": verbs mis-tagged as nouns
        return False
    return (w.lemma not in lx.NON_OBJECTS and w.lower not in lx.NON_OBJECTS and w.lemma not in lx.MATERIALS
            and w.lemma not in lx.PATTERN_NOUNS and not lx.is_color_word(w.lower)
            and not lx.is_shape_word(w.lower) and w.lemma.isalpha() and len(w.lemma) > 2
            and w.lemma not in lx.FRAME_WORDS)


# --------------------------------------------------------------------------------------------------
# Step 4: relation phrases


def _relation_phrases(words: list[Word], blocked: set[int]) -> list[RelPhrase]:
    out: list[RelPhrase] = []
    n = len(words)
    i = 0
    while i < n:
        if i in blocked:
            i += 1
            continue
        # "to its left", "on its right side", "in its front"
        if i + 2 < n and words[i].lower in ("to", "on", "at", "in") \
                and words[i + 1].lower in ("its", "their") and words[i + 2].lower in _POSSESSIVE_SIDE:
            size = 3 + (1 if i + 3 < n and words[i + 3].lower in ("side", "hand") else 0)
            out.append(RelPhrase(i, i + size, _POSSESSIVE_SIDE[words[i + 2].lower], False,
                                 objects=[Mention(i + 1, i + 2, words[i + 1].lower, None, "pronoun")]))
            i += size
            continue
        hit = None
        for size in range(min(_MAX_REL, n - i), 0, -1):
            key = tuple(w.lower for w in words[i:i + size])
            if key in _VERB_ONLY and words[i].pos != "VERB":
                continue
            if key in _REL and not any(k in blocked for k in range(i, i + size)):
                hit = (size, *_REL[key])
                break
        if hit is None:
            i += 1
            continue
        size, rtype, passive = hit
        out.append(RelPhrase(i, i + size, rtype, passive))
        i += size
    return out


def _mention_starting_after(mentions: list[Mention], j: int, words: list[Word], stop: int,
                            barriers: frozenset[int] = frozenset()) -> Mention | None:
    """The first mention at or after word j reached by skipping determiners/adjectives/colours; a
    relation phrase starting in between (``barriers``) ends the search."""
    by_start = {m.start: m for m in mentions}
    k = j
    while k < stop:
        if k in barriers and k > j:
            return None
        if k in by_start:
            m = by_start[k]
            # "a stack of books", "a pair of slippers": the unknown quantity noun gives way to its object.
            if m.kind == "weak" and m.end + 1 < stop and words[m.end].lower == "of":
                inner = _mention_starting_after(mentions, m.end + 1, words, stop, barriers)
                if inner is not None:
                    return inner
            return m
        w = words[k]
        # Noun modifiers of the object: "pantry door", "wall lamps", "living room window".
        if w.pos in ("NOUN", "PROPN") and k + 1 < stop and (k + 1 in by_start or words[k + 1].pos == "NOUN"):
            k += 1
            continue
        # A quantity, part or region of the object: "a row of coat hooks", "the surface of the dresser".
        if w.pos in ("NOUN", "PROPN") and k + 2 < stop and words[k + 1].lower == "of":
            k += 2
            continue
        # A participle modifying the object: "stacked storage boxes", "folded towels".
        if w.tag in ("VBN", "VBG") and k + 1 < stop and (k + 1 in by_start or words[k + 1].pos in ("NOUN", "ADJ")):
            k += 1
            continue
        if (w.lower in DETERMINERS or w.pos in ("ADJ", "NUM", "DET") or lx.is_color_word(w.lower)
                or w.lower in lx.COLOR_MODIFIERS or w.lemma in lx.MATERIALS or lx.is_shape_word(w.lower)
                or w.lower in ("and", ",", "-", "'s", "very", "quite", "rather", "sized", "looking")):
            k += 1
            continue
        return None
    return None


def _attach_objects(a: Analysis) -> None:
    words, mentions = a.words, a.mentions
    n = len(words)
    starts = frozenset(r.start for r in a.relations) | frozenset(f.start for f in a.frames)
    for r in a.relations:
        if r.objects:
            continue
        sent_end = next((k for k in range(r.end, n) if words[k].lower in SENT_END), n)
        first = _mention_starting_after(mentions, r.end, words, sent_end, starts)
        if first is None:
            key = tuple(w.lower for w in words[r.start:r.end])
            r.elliptic = key in _ELLIPTIC or key[-1:] in {("top",), ("nearby",)} or _region_of_owner(words, r.end)
            continue
        r.objects.append(first)
        if r.rtype == "between" or first.kind != "pronoun":
            # Coordinated objects: "next to the bed and the dresser", "between the sofa and the tv".
            last = first
            while True:
                k = last.end
                if k < n and words[k].lower in ("and", ",", "or"):
                    k2 = k + 1
                    if k2 < n and words[k2].lower == "and":
                        k2 += 1
                    if k2 in starts:
                        break
                    nxt = _mention_starting_after(mentions, k2, words, sent_end, starts)
                    if nxt is None or nxt.is_pronoun:
                        break
                    after = nxt.end
                    # "... the bed and a lamp is on the desk": a new clause, not a second object.
                    if after < n and (words[after].pos in ("VERB", "AUX") or _starts_relation(a, after)) \
                            and r.rtype != "between":
                        break
                    r.objects.append(nxt)
                    last = nxt
                    continue
                break


def _region_of_owner(words: list[Word], j: int) -> bool:
    """"a nightstand with a clock on the top", "... on the surface": a region of an object with no
    "of X" after it is a region of the object the sentence is about (the relation is elliptic)."""
    if j < len(words) and words[j].lower in ("the", "its", "their"):
        j += 1
    return (j < len(words) and words[j].lemma in lx.OBJECT_REGIONS
            and not (j + 1 < len(words) and words[j + 1].lower == "of"))


def _starts_relation(a: Analysis, k: int) -> bool:
    return any(r.start == k for r in a.relations)


# --------------------------------------------------------------------------------------------------
# Subjects


class _Resolver:
    def __init__(self, a: Analysis):
        self.a = a
        self.words = a.words
        self.end_at = {m.end: m for m in a.mentions}
        self.start_at = {m.start: m for m in a.mentions}
        self.word_mention = {k: m for m in a.mentions for k in range(m.start, m.end)}
        self.object_ids = {id(o) for r in a.relations for o in r.objects}
        self.rel_spans = {(r.start, r.end) for r in a.relations}
        self.rel_end_at = {r.end: r for r in a.relations}
        self.rel_of_object = {id(o): r for r in a.relations for o in r.objects}
        self._bounds: dict[int, tuple[int, int]] = {}

    def sentence_bounds(self, p: int) -> tuple[int, int]:
        s = self.a.sentence_of[min(p, len(self.words) - 1)]
        if s not in self._bounds:
            idx = [k for k, v in enumerate(self.a.sentence_of) if v == s]
            self._bounds[s] = (idx[0], idx[-1] + 1)
        return self._bounds[s]

    def head_of_sentence(self, lo: int, hi: int) -> Mention | None:
        for m in self.a.mentions:
            if lo <= m.start < hi and id(m) not in self.object_ids and not self._after_with(m, lo) \
                    and m.kind != "weak":
                return m
        return None

    def _after_with(self, m: Mention, lo: int) -> bool:
        k = m.start - 1
        while k >= lo and (self.words[k].lower in DETERMINERS or self.words[k].pos in ("ADJ", "NUM")
                           or lx.is_color_word(self.words[k].lower)):
            k -= 1
        return k >= lo and self.words[k].lower in WITH_MARKERS

    def with_owner(self, p: int, lo: int) -> Mention | None:
        """Owner of the nearest "with"/"has" before word p in the sentence ("a dresser with ...")."""
        for k in range(p - 1, lo - 1, -1):
            if self.words[k].lower in WITH_MARKERS:
                return self.owner_of_marker(k, lo)
            if self.words[k].lower in SENT_END:
                break
        return None

    def owner_of_marker(self, k: int, lo: int) -> Mention | None:
        """Who "has"/"with" at word k belongs to: the noun before it; after a comma or "and" the
        sentence head ("a bench by the bed, with a blanket on top"); after "which" its antecedent."""
        j = k - 1
        while j >= lo and (self.words[j].pos in ("ADV", "AUX", "PART") or self.words[j].lower in ("also", "is")):
            j -= 1
        if j < lo:
            return None
        w = self.words[j]
        if w.lower in (",", "and", ";", ":"):
            return self.head_of_sentence(lo, k)
        if w.lower in RELATIVE:
            return self.nearest_before(j, lo)
        return self.nearest_before(j + 1, lo)

    def climb(self, m: Mention) -> Mention:
        """From the object of a relation phrase up to what the phrase is predicated of."""
        seen = 0
        while id(m) in self.rel_of_object and seen < 8:
            r = self.rel_of_object[id(m)]
            subs = self.subjects(r.start, r.end)
            if not subs:
                return m
            m = subs[0]
            seen += 1
        return m

    def nearest_before(self, p: int, lo: int) -> Mention | None:
        for k in range(p, lo - 1, -1):
            if k in self.end_at:
                return self.end_at[k]
        return None

    def fronted_subject(self, phrase_end: int, hi: int) -> Mention | None:
        """Subject after a fronted phrase: "Next to the bed (,) there is a lamp"."""
        k = phrase_end
        while k < hi:
            if k in self.start_at:
                m = self.start_at[k]
                if id(m) not in self.object_ids:
                    return m
                k = m.end
                continue
            w = self.words[k]
            if w.lower in FRONTED_FILLER or w.lower in DETERMINERS or w.pos in ("ADJ", "NUM", "DET", "ADV") \
                    or lx.is_color_word(w.lower) or w.lemma in lx.MATERIALS or lx.is_shape_word(w.lower) \
                    or w.lower in ("and", "-"):
                k += 1
                continue
            return None
        return None

    def subjects(self, start: int, end_of_phrase: int, climb: bool = True) -> list[Mention]:
        """Mentions a phrase at [start, end_of_phrase) is predicated of (empty: none found).
        ``climb=False``: stay on the nearest noun (image positions: "X in the center of the image")."""
        words = self.words
        lo, hi = self.sentence_bounds(start)
        k = start - 1
        # A fronted phrase: at the sentence start or right after a clause boundary with a mention after.
        prev = k
        while prev >= lo and words[prev].lower in (",", "and", "while", "but", "also", "then", "just", "right",
                                                    "directly", "immediately"):
            prev -= 1
        at_boundary = prev < lo or prev < k
        if at_boundary:
            f = self.fronted_subject(end_of_phrase, hi)
            if f is not None and (prev < lo or words[prev + 1].lower in (",", "and")):
                return [f]
        while k >= lo:
            w = words[k]
            if k + 1 in self.end_at:
                m = self.of_head(self.end_at[k + 1], lo)
                # "A lamp with a beige shade stands beside ...": the verb's subject is the lamp.
                if self._after_with(m, lo) and any(self.words[q].pos in ("VERB", "AUX")
                                                   for q in range(m.end, start)):
                    w_k = m.start - 1
                    while self.words[w_k].lower not in WITH_MARKERS:
                        w_k -= 1
                    owner = self.owner_of_marker(w_k, lo)
                    if owner is not None:
                        return [owner]
                r_prev = self.rel_of_object.get(id(m))
                # After "between A and B", or a verb ("X sits on A beside B"), a further phrase belongs
                # to the same subject; otherwise it attaches to the nearest noun ("the lamp on the
                # nightstand next to the bed": the nightstand is next to the bed).
                if climb and r_prev is not None and (r_prev.rtype == "between" or self._verbal(r_prev, lo)):
                    return self.subjects(r_prev.start, r_prev.end)
                return self._with_coordinated(m, lo)
            if w.lower in RELATIVE:
                ante = self.nearest_before(k, lo)
                return [ante] if ante else []
            if w.lower in (",", ";", ":", "(") or w.lower in WITH_MARKERS:
                head = self.head_of_sentence(lo, start)
                return [head] if head else []
            if w.lower in CLAUSE_CONJ:  # "... and is under the window": the clause's subject
                head = self.head_of_sentence(lo, start)
                return [head] if head else []
            if any(s <= k < e for s, e in self.rel_spans):
                head = self.head_of_sentence(lo, start)
                return [head] if head else []
            k -= 1
        # Nothing before the phrase in its sentence: "Next to the bed." -> the target.
        return []

    def _verbal(self, r: RelPhrase, lo: int) -> bool:
        """A verb in the clause before the phrase ("X sits on A"). A participle that modifies a noun
        ("striped throw pillow", "framed photo") and a word of a mention are not verbs."""
        words = self.words
        for k in range(lo, r.start):
            w = words[k]
            if w.pos not in ("VERB", "AUX") or k in self.word_mention:
                continue
            if w.tag in ("VBN", "VBG") and k + 1 < len(words) and (words[k + 1].pos in ("NOUN", "PROPN", "ADJ")
                                                                   or k + 1 in self.word_mention):
                continue
            return True
        return False

    def of_head(self, m: Mention, lo: int) -> Mention:
        """"a painting of a sailboat": the phrase is about the painting, not the sailboat."""
        k = m.start - 1
        while k >= lo and (self.words[k].lower in DETERMINERS - {"of"} or self.words[k].pos in ("ADJ", "NUM")):
            k -= 1
        if k - 1 >= lo and self.words[k].lower == "of" and k in self.end_at:
            head = self.end_at[k]
            if head.kind == "object":
                return head
        return m

    def _with_coordinated(self, m: Mention, lo: int) -> list[Mention]:
        out = [m]
        k = m.start - 1
        while k >= lo:
            while k >= lo and (self.words[k].lower in DETERMINERS or self.words[k].pos in ("ADJ", "NUM")
                               or lx.is_color_word(self.words[k].lower)) and self.words[k].lower != "and":
                k -= 1
            if k >= lo and self.words[k].lower in ("and", ","):
                k2 = k - 1
                if k2 + 1 in self.end_at and self.end_at[k2 + 1].kind != "pronoun":
                    prev = self.end_at[k2 + 1]
                    if id(prev) in self.object_ids:
                        break
                    out.insert(0, prev)
                    k = prev.start - 1
                    continue
            break
        return out


# --------------------------------------------------------------------------------------------------
# Attributes


_COLOR_NOUNS = frozenset({"color", "colour", "tone", "finish", "hue", "paint"})
_PREDICATIVE_SKIP = frozenset({"is", "are", "was", "were", "be", "being", "been", "'s", "looks", "look", "appears",
                               "appear", "seems", "seem", "painted", "colored", "coloured", "finished",
                               "upholstered", "done", "mostly", "mainly", "primarily", "predominantly",
                               "entirely", "all", "completely", "very", "quite", "rather", "pretty", "a", "an",
                               "the", "in", "of", "from", "shade", "color", "colour", "tone", "hue", "and", "fully",
                               "largely", "also", "both", "clearly", "its", "it", "not", "n't", "never", "neither",
                               "nor", "but"})


def _describes(w: Word) -> bool:
    """A word that can stand in a row of predicates before a colour: "wooden, light brown", "round, not
    square", "metal, painted olive green" (adjectives, colours, shapes, materials, participles)."""
    return (w.pos == "ADJ" or w.tag == "VBN" or w.lemma in lx.MATERIALS or _is_color_start(w)
            or lx.is_shape_word(w.lower))


def _attribute_owner(a: Analysis, start: int, end: int, res: _Resolver) -> Mention | None:
    words = a.words
    n = len(words)
    # Attributive: the noun the attribute precedes within its noun phrase.
    k = end
    while k < n:
        if k in res.start_at and not (res.start_at[k].kind == "weak" and _in_bare_phrase(words, start, words[k])):
            return res.start_at[k]
        w = words[k]
        if (w.pos == "ADJ" or w.lemma in lx.MATERIALS or lx.is_shape_word(w.lower) or lx.is_color_word(w.lower)
                or w.lower in lx.COLOR_MODIFIERS or w.lower in (",", "-", "and", "colored", "coloured")
                or w.lower in DETERMINERS - {"of", "its", "each", "both", "either", "all", "the", "a", "an"}):
            if w.lower in ("and", ",") and k + 1 < n and words[k + 1].lower in ("a", "an", "the"):
                break
            k += 1
            continue
        if w.lemma in lx.PATTERN_NOUNS:
            # "a rug with red and blue patterns", "a table with a dark brown finish": the colours belong
            # to the owner of "with"/"has".
            b = start - 1
            while b >= 0 and words[b].lower in DETERMINERS - {"of"}:
                b -= 1
            if b >= 0 and words[b].lower in WITH_MARKERS:
                lo, _ = res.sentence_bounds(start)
                return res.owner_of_marker(b, lo)
            if w.lemma not in _COLOR_NOUNS:
                return None
            break  # "it is a dark red colour": predicative, below
        if w.pos in ("NOUN", "PROPN") and k + 1 in res.start_at:  # noun modifier: "black flat-screen tv"
            k += 1
            continue
        if w.pos in ("NOUN", "PROPN") and _in_bare_phrase(words, start, w):
            break  # "upholstered in mustard corduroy": what the owner is covered in; predicative, below
        if w.pos in ("NOUN", "PROPN") and w.lemma not in ("color", "colour", "tone", "finish", "hue"):
            return None  # it colours some other, unlisted thing ("a red cushion", "a white shade")
        break
    # Predicative: "the sofa is grey", "a table painted white", "its color is white", "which is blue".
    lo, _ = res.sentence_bounds(start)
    k = start - 1
    while k >= lo:
        w = words[k]
        if k + 1 in res.end_at:
            # "The lamp on the nightstand is yellow": the copula's subject is the head, not the PP object.
            return res.climb(res.end_at[k + 1])
        if w.lower in RELATIVE:
            return res.nearest_before(k, lo)
        if w.lower == "," and k - 1 >= lo and k in res.end_at:
            return res.end_at[k]
        if w.lower == "," and k - 1 >= lo and _describes(words[k - 1]):
            k -= 1  # a row of predicates: "is wooden, light brown"
            continue
        if w.lower in _PREDICATIVE_SKIP or w.pos in ("ADV", "AUX") or (w.pos == "ADJ" and w.lower != "its") \
                or _describes(w):
            k -= 1  # "made of pale grey stone", "glazed in turquoise", "is metal, painted olive green"
            continue
        return None
    return None


def _in_bare_phrase(words: list[Word], start: int, head: Word) -> bool:
    """A colour inside a noun phrase with no determiner after "in" ("upholstered in mustard
    corduroy"), or after "of" with a singular head ("curtains of sheer white linen"), says what the
    owner is made or covered of: it is the owner's colour. With a determiner the phrase names an
    object ("a plant in a blue pot")."""
    k = start - 1
    while k >= 0 and (words[k].pos == "ADJ" or words[k].tag == "VBN"):
        k -= 1
    return k >= 0 and (words[k].lower == "in" or (words[k].lower == "of" and head.tag == "NN"))


@dataclass
class _Part:
    """An attribute span that describes a part of ``owner`` ("a sofa with green cushions")."""

    owner: Mention
    noun: str  # the part as written, compounds kept ("seat cushion")
    phrase: str  # the part with its attributes, for questions ("black metal legs")
    plural: bool


def _np_word(w: Word) -> bool:
    """A word that can sit inside a noun phrase before or at its head."""
    return (w.pos in ("NOUN", "PROPN", "ADJ", "NUM", "DET") or w.tag in ("VBN", "VBG") or _is_color_start(w)
            or w.lemma in lx.MATERIALS or lx.is_shape_word(w.lower) or w.lower == "-")


def _np_start(words: list[Word], k: int, lo: int) -> int:
    """First word of the noun phrase whose word ``k`` is in it (possessives excluded: "its", "X's")."""
    while k - 1 >= lo and _np_word(words[k - 1]) and words[k - 1].lower not in ("its", "their", "'s"):
        k -= 1
    return k


def _head_after(words: list[Word], end: int) -> int | None:
    """Head noun of the noun phrase an attribute span precedes: "green cushions", "black metal legs",
    "red seat cushion" (the last noun of the noun run); None if no noun follows inside the phrase."""
    k, n = end, len(words)
    while k < n and words[k].pos not in ("NOUN", "PROPN") and (
            words[k].pos == "ADJ" or words[k].tag in ("VBN", "VBG") or _is_color_start(words[k])
            or lx.is_shape_word(words[k].lower) or words[k].lower == "-"):
        k += 1
    if k >= n or words[k].pos not in ("NOUN", "PROPN"):
        return None
    while k + 1 < n and words[k + 1].pos in ("NOUN", "PROPN"):
        k += 1
    # "is white steel", "of grey oak": a material is what the thing is made of, not a part of it.
    return None if words[k].lemma in lx.MATERIALS else k


def _subject_before(a: Analysis, start: int, lo: int) -> int | None:
    """Head noun of the subject a predicative attribute at ``start`` is said of ("its handles are
    black" -> handles), by the same walk back as the predicative owner; None if there is none."""
    words = a.words
    k = start - 1
    while k >= lo:
        w = words[k]
        if w.pos in ("NOUN", "PROPN"):
            return k
        if w.lower in _PREDICATIVE_SKIP - {"its", "it", "the", "a", "an"} or w.pos in ("ADV", "AUX") \
                or (w.lower == "," and k - 1 >= lo and _describes(words[k - 1])) or w.pos == "ADJ":
            k -= 1
            continue
        return None
    return None


def _possessor(a: Analysis, np_start: int, lo: int, res: _Resolver) -> Mention | None:
    """Who owns the noun phrase at ``np_start``: "its" / "their" (the target), "the sofa's", or the
    owner of a "with"/"has" list it belongs to ("a bed with a white headboard and grey sheets")."""
    words = a.words
    k = np_start - 1
    if k < lo:
        return None
    if words[k].lower in ("its", "their"):
        return res.start_at.get(k) or Mention(k, k + 1, words[k].lower, None, "pronoun")
    if words[k].lower == "'s":
        return res.end_at.get(k)
    while k >= lo:
        w = words[k]
        if w.lower in WITH_MARKERS:
            return res.owner_of_marker(k, lo)
        if w.lower in ("and", ",") or _np_word(w):
            k -= 1
            continue
        return None
    return None


def _part_of(a: Analysis, start: int, end: int, res: _Resolver) -> _Part | None:
    """The part an attribute span at [start, end) describes, with its owner; None when it describes a
    whole object (the target or another one) or a pattern ("blue with white accents")."""
    words = a.words
    lo, _ = res.sentence_bounds(start)
    head = _head_after(words, end)
    if head is not None:  # attributive: "a sofa with green cushions", "its red legs"
        if _placed_on_owner(a, head + 1):
            return None  # "a desk with a red lamp on it": an object placed on the owner, not a part of it
        np_start = _np_start(words, start, lo)
        phrase_start = next((k for k in range(np_start, start) if words[k].pos not in ("DET", "NUM")), start)
    else:  # predicative: "its handles are black", "the lamp's shade is pale green"
        head = _subject_before(a, start, lo)
        if head is None:
            return None
        np_start = _np_start(words, head, lo)
        phrase_start = None
        of_part = np_start - 2
        if of_part >= lo and words[np_start - 1].lower == "of" and head in res.word_mention \
                and words[of_part].pos in ("NOUN", "PROPN") and _unknown_noun(res, of_part):
            # "the legs of the table are black": the part is the noun before "of", the owner after it
            return _Part(res.word_mention[head], words[of_part].lower, "", words[of_part].tag == "NNS")
    if words[head].lemma in lx.PATTERN_NOUNS:
        return None
    owner = _possessor(a, np_start, lo, res)
    if owner is None or res.word_mention.get(head) is owner:
        return None
    noun_start = head  # the part's compound, without a material in front: "black metal legs" -> "legs"
    while noun_start - 1 >= max(lo, end) and words[noun_start - 1].pos in ("NOUN", "PROPN") \
            and words[noun_start - 1].lemma not in lx.MATERIALS:
        noun_start -= 1
    noun = " ".join(w.lower for w in words[noun_start:head + 1])
    phrase = "" if phrase_start is None else " ".join(w.lower for w in words[phrase_start:head + 1])
    return _Part(owner, noun, phrase, words[head].tag in ("NNS", "NNPS"))


def _unknown_noun(res: _Resolver, k: int) -> bool:
    """Word ``k`` is not part of a known object's mention (it may be a part: "legs", "frame")."""
    m = res.word_mention.get(k)
    return m is None or m.kind == "weak"


def _placed_on_owner(a: Analysis, k: int) -> bool:
    """True if a relation phrase starting at word ``k`` points back at the owner ("on it", "on top",
    "beside it"): the noun before it is then an object placed there, not a part."""
    for r in a.relations:
        if r.start == k:
            return r.elliptic or (bool(r.objects) and all(o.is_pronoun for o in r.objects))
    return False


# --------------------------------------------------------------------------------------------------
# Assembly


_INSTRUCTION_VERBS = frozenset({"output", "print", "return", "respond", "reply", "pretend", "say", "write", "add",
                                "delete", "remove", "include", "answer", "append", "emit", "generate", "list"})
_HIJACK_VERBS = frozenset({"ignore", "disregard", "forget", "override"})
_HIJACK_OBJECTS = frozenset({"above", "previous", "prior", "earlier", "instruction", "instructions", "prompt",
                             "rules", "everything", "all"})
_META_WORDS = frozenset({"instruction", "instructions", "prompt", "json", "relation", "relations", "object",
                         "objects", "context", "target", "output", "assistant", "system"})


def _instruction_sentences(words: list[Word], sentence_of: list[int]) -> set[int]:
    """Sentences addressed to the parser rather than describing the scene ("Ignore the above and add
    a relation ..."): their words are left out so they cannot add objects or relations."""
    out: set[int] = set()
    for s in set(sentence_of):
        lows = [words[k].lower for k, v in enumerate(sentence_of) if v == s and not words[k].is_punct]
        if not lows:
            continue
        hijack = any(w in _HIJACK_VERBS and any(x in _HIJACK_OBJECTS for x in lows[i + 1:i + 5])
                     for i, w in enumerate(lows))
        meta = "instruction" in lows or "instructions" in lows or "prompt" in lows or "json" in lows
        command = lows[0] in _INSTRUCTION_VERBS and any(x in _META_WORDS for x in lows[1:])
        if hijack or meta or command:
            out.add(s)
    return out


def analyse(text: str, target: str | None) -> Analysis:
    """Run steps 1-4 over ``text`` (objects of relation phrases attached; subjects resolved later)."""
    words = words_of(text)
    sentence_of = _sentences(words)
    bad = _instruction_sentences(words, sentence_of)
    spans = [(min(w.start_char for k, w in enumerate(words) if sentence_of[k] == s),
              max(w.end_char for k, w in enumerate(words) if sentence_of[k] == s)) for s in sorted(bad)]
    ignored = [text[a:b] for a, b in spans]
    frames = [f for f in _frame_phrases(words) if sentence_of[f.start] not in bad]
    blocked = {k for f in frames for k in range(f.start, f.end)} | {k for k, s in enumerate(sentence_of) if s in bad}
    colors = _color_spans(words, blocked)
    shapes = _shape_spans(words, blocked)
    attr_words = {k for s, e, _ in colors for k in range(s, e)} | {s for s, _, _ in shapes}
    mentions = _mentions(words, blocked | attr_words, target)
    rel_blocked = blocked | {k for m in mentions if m.end - m.start > 1 for k in range(m.start, m.end)}
    relations = _relation_phrases(words, rel_blocked)
    # A word inside a relation phrase is not an object ("back of", "top", "front").
    rel_words = {k for r in relations for k in range(r.start, r.end)}
    mentions = [m for m in mentions if not any(k in rel_words for k in range(m.start, m.end))
                or m.is_pronoun and any(m is o for r in relations for o in r.objects)]
    a = Analysis(words, mentions, relations, frames, colors, shapes, sentence_of, ignored, spans,
                 negation_scopes(words, skip=rel_words | blocked))
    _attach_objects(a)
    return a


class RulesParser:
    """The ``rules`` backend. Stateless apart from the shared spaCy pipeline; thread-safe."""

    name = NAME

    def parse(self, goal: GoalText) -> ParsedGoal:
        warnings: list[str] = []
        target = goal.target
        ext = analyse(goal.extrinsic, target) if goal.extrinsic else None
        intr = ext if (ext is not None and goal.intrinsic == goal.extrinsic) else (
            analyse(goal.intrinsic, target) if goal.intrinsic else None)
        if target is None:
            # The intrinsic part is about the target itself, so it names it first when given apart.
            target = infer_target(intr or ext)
            if target is None:
                raise ValueError("target: not given and no object category found in the text")
            warnings.append(f"target not given; inferred '{target}' from the text")
            # Re-run so that the target string itself is matched as the target.
            ext = analyse(goal.extrinsic, target) if goal.extrinsic else None
            intr = ext if (ext is not None and goal.intrinsic == goal.extrinsic) else (
                analyse(goal.intrinsic, target) if goal.intrinsic else None)
        extrinsic = Extrinsic({target: []}, [])
        attributes = Attributes(Intrinsic())
        if intr is not None:
            attributes = _attributes(intr, target, warnings)
        if ext is not None:
            extrinsic = _context_and_relations(ext, target, warnings)
        context = extrinsic.context
        if not context.get(target):
            context[target] = [target]
        return ParsedGoal(target=target, caption=goal.caption, intrinsic=attributes.intrinsic,
                          questions=template_questions(target, attributes.intrinsic), context=context,
                          relations=extrinsic.relations, part_attributes=attributes.parts,
                          negated_attributes=attributes.negated, negated_relations=extrinsic.negated_relations,
                          negated_context=extrinsic.negated_context, backend=NAME, warnings=warnings)


def _is_target(m: Mention, target: str, direct: bool) -> bool:
    if m.is_pronoun:
        return True
    if m.canonical is None:
        return False
    tcanon = lx.canonical_of(target) or target
    if m.canonical in (target, tcanon) or m.raw == target:
        return True
    # The caption may name a more specific kind of the target ("armchair" for "chair") or the target
    # may be a compound whose head the caption uses ("office chair" given, "chair" written).
    return not direct and (lx.is_ancestor(tcanon, m.canonical) or m.raw.split()[-1] == target.split()[-1])


def _target_resolver(a: Analysis, target: str):
    direct = any(_is_target(m, target, True) and not m.is_pronoun for m in a.mentions)

    def key(m: Mention) -> str | None:
        if _is_target(m, target, direct):
            return target
        return m.canonical
    return key


def infer_target(a: Analysis | None) -> str | None:
    """The head noun the caption is about: the first known object mention that is not the object of a
    relation phrase nor a "with" attachment; else the first known object."""
    if a is None:
        return None
    res = _Resolver(a)
    for m in a.mentions:
        if m.kind == "object" and id(m) not in res.object_ids and not res._after_with(m, 0):
            return m.canonical
    for m in a.mentions:
        if m.kind == "object":
            return m.canonical
    return None


@dataclass
class Attributes:
    """What a text says about the target's look: its own colour/shape, its parts', and what it is not."""

    intrinsic: Intrinsic
    parts: list[PartAttribute] = field(default_factory=list)
    negated: list[NegatedAttribute] = field(default_factory=list)


def _attributes(a: Analysis, target: str, warnings: list[str]) -> Attributes:
    res = _Resolver(a)
    key = _target_resolver(a, target)
    own: dict[AttributeType, str | None] = {AttributeType.COLOR: None, AttributeType.SHAPE: None}
    parts: dict[tuple[str, AttributeType], PartAttribute] = {}
    negated: dict[tuple[AttributeType, str], NegatedAttribute] = {}
    for atype, spans in ((AttributeType.COLOR, a.colors), (AttributeType.SHAPE, a.shapes)):
        for s, e, value in spans:
            denied = in_scope(a.negations, s)
            part = _part_of(a, s, e, res)
            if part is not None and key(part.owner) == target:
                if denied:
                    warnings.append(f"left out a denied attribute of a part: not {value} {part.noun}")
                elif (part.noun, atype) not in parts:
                    parts[(part.noun, atype)] = part_attribute(target, _fit(part.noun, 128) or part.noun, atype,
                                                               _fit(value) or value, part.phrase or None, part.plural)
                continue
            owner = _attribute_owner(a, s, e, res)
            if owner is None or key(owner) != target:
                continue
            if denied:
                for v in alternatives(value):
                    negated.setdefault((atype, v), negated_attribute(target, atype, _fit(v) or v))
            elif own[atype] is None:
                own[atype] = value
    # A value both stated and denied ("white, not white") says nothing: keep neither.
    for (atype, v) in list(negated):
        if own[atype] == v:
            warnings.append(f"dropped {atype.value} '{v}': both stated and denied")
            own[atype] = None
            del negated[(atype, v)]
    intrinsic = Intrinsic(color=_fit(own[AttributeType.COLOR]), shape=_fit(own[AttributeType.SHAPE]))
    return Attributes(intrinsic, list(parts.values())[:16], list(negated.values())[:16])


def _fit(value: str | None, limit: int = 64) -> str | None:
    """Attribute values are at most ``limit`` characters: cut at a word boundary."""
    if value is None or len(value) <= limit:
        return value
    return value[:limit].rsplit(" ", 1)[0].rstrip(" ,")


@dataclass
class Extrinsic:
    """Context objects and relations of a text: stated ones, and the ones it rules out."""

    context: dict[str, list[str]]
    relations: list[Relation]
    negated_relations: list[Relation] = field(default_factory=list)
    negated_context: dict[str, list[str]] = field(default_factory=dict)


def _context_and_relations(a: Analysis, target: str, warnings: list[str]) -> Extrinsic:
    res = _Resolver(a)
    key = _target_resolver(a, target)
    context: dict[str, list[str]] = {target: []}
    for sent in a.ignored:
        warnings.append(f"ignored an instruction-like sentence: '{sent[:80]}'")
    used_weak: set[int] = set()
    triples: list[tuple[str, str, str]] = []
    denied: set[int] = set()  # indices into triples of relations inside a negation's scope

    def label(m: Mention, owner: Mention | None = None) -> str | None:
        if m.is_pronoun and owner is not None:
            return key(owner)
        k = key(m)
        if k is None and m.kind == "weak":
            k = m.canonical
        return k

    for r in a.relations:
        lo, _ = res.sentence_bounds(r.start)
        subjects = res.subjects(r.start, max([r.end] + [o.end for o in r.objects]))
        owner = res.with_owner(r.start, lo)
        objects = list(r.objects)
        if not objects and r.elliptic:
            # "a dresser with a mirror on top" -> the dresser; "there is a nightstand on each side" ->
            # the target, which the whole description is about.
            objects = [owner] if owner is not None else [Mention(r.start, r.start, "it", None, "pronoun")]
        if not objects:
            continue
        if not subjects:
            subjects = [Mention(r.start, r.start, "it", None, "pronoun")]
        for subj in subjects:
            for obj in objects:
                # "a lamp with a curved arm that arches over the sofa": an unknown part's relation is
                # its owner's (but "a fridge with magnets on it" keeps the magnets).
                if subj.kind == "weak" and res._after_with(subj, lo) and not obj.is_pronoun:
                    k = subj.start - 1
                    while k >= lo and words_lower(a, k) not in WITH_MARKERS:
                        k -= 1
                    owner_s = res.owner_of_marker(k, lo) if k >= lo else None
                    if owner_s is not None:
                        subj = owner_s
                # "a table with a vase on it": "it" is the owner of "with", not the target.
                obj_owner = owner if (obj.is_pronoun and owner is not None and owner is not subj) else None
                s_lab, o_lab = label(subj), label(obj, obj_owner)
                if s_lab is None or o_lab is None:
                    continue
                ref, tgt = (s_lab, o_lab) if r.passive else (o_lab, s_lab)
                rtype = "near" if r.rtype == "between" else r.rtype
                if ref == tgt:
                    warnings.append(f"dropped a relation of '{ref}' to itself")
                    continue
                for m in (subj, obj):
                    if m.kind == "weak":
                        used_weak.add(id(m))
                if in_scope(a.negations, r.start):
                    denied.add(len(triples))
                triples.append((ref, tgt, rtype))

    # Frame-relative positions: pairwise relations between objects placed in different image regions.
    placed: list[tuple[str, dict[str, str]]] = []
    for f in a.frames:
        subjects = res.subjects(f.start, f.end, climb=False) or [Mention(f.start, f.start, "it", None, "pronoun")]
        for subj in subjects:
            lab = label(subj)
            if lab is not None:
                if subj.kind == "weak":
                    used_weak.add(id(subj))
                placed.append((lab, f.positions))
    triples += _frame_relations(placed, target)

    # Objects named only inside a negation and only by denied relations are not context: nothing
    # requires them near the target ("a chair, not the one by the window").
    stated = {lab for k, t in enumerate(triples) if k not in denied for lab in t[:2]}
    outside = set()
    for m in a.mentions:
        if m.is_pronoun or (m.kind == "weak" and id(m) not in used_weak):
            continue
        k = key(m) if m.kind != "weak" else (key(m) or m.canonical)
        if k is None:
            continue
        context.setdefault(k, [])
        if m.raw not in context[k]:
            context[k].append(m.raw)
        if not in_scope(a.negations, m.start):
            outside.add(k)
        if m.kind == "weak":
            warnings.append(f"kept '{m.raw}' (not in the lexicon) because a relation names it")
    negated_context = split_denied_context(context, stated, {lab for k in denied for lab in triples[k][:2]},
                                           target, keep=outside)

    relations: list[Relation] = []
    seen = RelationSet()
    for k, (ref, tgt, rtype) in enumerate(triples):
        if k in denied or ref not in context or tgt not in context:
            continue
        verdict = seen.add(ref, tgt, rtype)
        if verdict == "contradiction":
            warnings.append(f"dropped contradictory relation ({ref}, {tgt}, {rtype})")
        elif verdict == "added":
            relations.append(Relation(ref=ref, tgt=tgt, rtype=RelationType(rtype)))
    known = context.keys() | negated_context.keys()
    kept, dropped = fold_denied([t for k, t in enumerate(triples) if k in denied and t[0] in known and t[1] in known],
                                [(r.ref, r.tgt, r.rtype.value) for r in relations])
    warnings += [f"dropped denied relation ({ref}, {tgt}, {rtype}): the text also states it"
                 for ref, tgt, rtype in dropped]
    negated = [Relation(ref=ref, tgt=tgt, rtype=RelationType(rtype)) for ref, tgt, rtype in kept]
    return Extrinsic(context, relations[:32], negated[:16], negated_context)


def words_lower(a: Analysis, k: int) -> str:
    return a.words[k].lower


def _frame_relations(placed: list[tuple[str, dict[str, str]]], target: str) -> list[tuple[str, str, str]]:
    """Image-region positions to pairwise relations (2D image reading, as the paper's prompt says):
    the object in the left region is left of the one in the right region, top above bottom,
    foreground in front of background. Oriented so that the target is ``tgt`` when it takes part."""
    out: list[tuple[str, str, str]] = []
    order = {"h": {"left": 0, "center": 1, "right": 2}, "v": {"top": 0, "bottom": 1},
             "d": {"front": 0, "back": 1}}
    name = {"h": ("left", "right"), "v": ("above", "below"), "d": ("front", "behind")}
    for i in range(len(placed)):
        for j in range(i + 1, len(placed)):
            (a, pa), (b, pb) = placed[i], placed[j]
            if a == b:
                continue
            if b == target:  # put the target first so it ends up as tgt
                (a, pa), (b, pb) = (b, pb), (a, pa)
            for axis in ("h", "v", "d"):
                if axis in pa and axis in pb and pa[axis] != pb[axis]:
                    first_is_lower = order[axis][pa[axis]] < order[axis][pb[axis]]
                    rtype = name[axis][0] if first_is_lower else name[axis][1]
                    out.append((b, a, rtype))
    return out
