"""Yes/no verification questions from attributes (the deterministic question generator).

Each present attribute gets several paraphrases (the paper asks several because one wording can be
brittle); every question names the target and the attribute value, and refers to the outlined
instance the VLM is shown. A denied attribute ("not the white one") is asked the same way, and a
part's attribute is asked about the part of the target ("Does the sofa have green cushions?"); both
carry their value in the question (``AttributeQuestion.value``), because it is not the target's own.
"""

from __future__ import annotations

from services.common.messages import (
    AttributeQuestion,
    AttributeType,
    Intrinsic,
    NegatedAttribute,
    PartAttribute,
)

_COLOR_TEMPLATES = (
    "Is the outlined {t} {v}?",
    "Is the {t} in the highlighted region mainly {v} in color?",
    "Would you describe the color of the outlined {t} as {v}?",
)
_SHAPE_TEMPLATES = (
    "Is the outlined {t} {v}?",
    "Does the highlighted {t} have a {v} shape?",
    "Would you describe the shape of the outlined {t} as {v}?",
)


def _shape_phrase(v: str) -> str:
    # "l-shaped" reads badly in "a l-shaped shape": use the bare letter/word form for that template.
    return v.removesuffix("-shaped")


def value_questions(target: str, atype: AttributeType, value: str, *, carry_value: bool = False
                    ) -> list[AttributeQuestion]:
    """Three paraphrased yes/no questions asking whether the outlined ``target`` has ``value``;
    ``carry_value``: record the value in each question (for values that are not the goal's intrinsic)."""
    templates = _COLOR_TEMPLATES if atype is AttributeType.COLOR else _SHAPE_TEMPLATES
    out = []
    for i, t in enumerate(templates):
        v = _shape_phrase(value) if atype is AttributeType.SHAPE and i == 1 else value
        out.append(AttributeQuestion(atype=atype, q=t.format(t=target, v=v), value=value if carry_value else None))
    return out


def template_questions(target: str, intrinsic: Intrinsic) -> list[AttributeQuestion]:
    """Three paraphrased yes/no questions per present attribute."""
    out: list[AttributeQuestion] = []
    if intrinsic.color:
        out += value_questions(target, AttributeType.COLOR, intrinsic.color)
    if intrinsic.shape:
        out += value_questions(target, AttributeType.SHAPE, intrinsic.shape)
    return out


def negated_attribute(target: str, atype: AttributeType, value: str) -> NegatedAttribute:
    """A denied attribute with its questions (a Yes to any of them rules a candidate out)."""
    return NegatedAttribute(atype=atype, value=value, questions=value_questions(target, atype, value, carry_value=True))


def part_attribute(target: str, part: str, atype: AttributeType, value: str, phrase: str | None = None,
                   plural: bool = False) -> PartAttribute:
    """A part's attribute with three questions about that part of the outlined target.

    ``phrase``: how the description words the part with its attribute ("black metal legs"; default
    value + part); ``plural``: the part is plural ("legs"), which picks the verb and article.
    """
    phrase = phrase or f"{value} {part}"
    article = "" if plural else ("an " if phrase[:1].lower() in "aeiou" else "a ")
    be = "Are" if plural else "Is"
    qs = [f"Does the {target} have {article}{phrase}?",
          f"{be} the {part} of the outlined {target} {value}?",
          f"Would you describe the {part} of the highlighted {target} as {value}?"]
    return PartAttribute(part=part, atype=atype, value=value,
                         questions=[AttributeQuestion(atype=atype, q=q, value=value) for q in qs])


def question_is_valid(q: str, atype: str, target: str, intrinsic: Intrinsic) -> bool:
    """A question must be a yes/no question naming the target and the attribute's value."""
    value = intrinsic.color if atype == "color" else intrinsic.shape if atype == "shape" else None
    if not value:
        return False
    ql = q.lower()
    head = target.lower().split()[-1]
    core = _shape_phrase(value.lower()) if atype == "shape" else value.lower()
    return ql.rstrip().endswith("?") and head in ql and core in ql and 3 <= len(q) <= 300
