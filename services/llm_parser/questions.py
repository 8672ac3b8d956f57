"""Yes/no verification questions from intrinsic attributes (the deterministic question generator).

Each present attribute gets several paraphrases (the paper asks several because one wording can be
brittle); every question names the target and the attribute value, and refers to the outlined
instance the VLM is shown.
"""

from __future__ import annotations

from services.common.messages import AttributeQuestion, AttributeType, Intrinsic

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


def template_questions(target: str, intrinsic: Intrinsic) -> list[AttributeQuestion]:
    """Three paraphrased yes/no questions per present attribute."""
    out: list[AttributeQuestion] = []
    if intrinsic.color:
        out += [AttributeQuestion(atype=AttributeType.COLOR, q=t.format(t=target, v=intrinsic.color))
                for t in _COLOR_TEMPLATES]
    if intrinsic.shape:
        for i, t in enumerate(_SHAPE_TEMPLATES):
            v = _shape_phrase(intrinsic.shape) if i == 1 else intrinsic.shape
            out.append(AttributeQuestion(atype=AttributeType.SHAPE, q=t.format(t=target, v=v)))
    return out


def question_is_valid(q: str, atype: str, target: str, intrinsic: Intrinsic) -> bool:
    """A question must be a yes/no question naming the target and the attribute's value."""
    value = intrinsic.color if atype == "color" else intrinsic.shape if atype == "shape" else None
    if not value:
        return False
    ql = q.lower()
    head = target.lower().split()[-1]
    core = _shape_phrase(value.lower()) if atype == "shape" else value.lower()
    return ql.rstrip().endswith("?") and head in ql and core in ql and 3 <= len(q) <= 300
