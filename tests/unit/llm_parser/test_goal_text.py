"""Input validation and assembly of caption / intrinsic / extrinsic parts."""

from __future__ import annotations

import pytest

from services.llm_parser.goal_text import MAX_TEXT_CHARS, GoalText, GoalTextError


def test_single_caption_serves_both_parts() -> None:
    g = GoalText.build(text="  a red  sofa ", target="Sofa")
    assert (g.caption, g.intrinsic, g.extrinsic, g.target) == ("a red sofa", "a red sofa", "a red sofa", "sofa")
    assert not g.split


def test_instancenav_parts() -> None:
    g = GoalText.build(target="chair", intrinsic_text="The chair is blue", extrinsic_text="It is near the bed.")
    assert g.caption == "The chair is blue. It is near the bed."
    assert g.intrinsic == "The chair is blue" and g.extrinsic == "It is near the bed." and g.split


@pytest.mark.parametrize("kwargs, field", [
    ({"text": "   "}, "text"),
    ({"text": "x" * (MAX_TEXT_CHARS + 1)}, "text"),
    ({}, "text"),
    ({"text": "a sofa", "target": " "}, "target"),
    ({"text": 5}, "text"),
    ({"intrinsic_text": "a\x00b"}, "intrinsic_text"),
])
def test_bad_input_names_the_field(kwargs: dict, field: str) -> None:
    with pytest.raises(GoalTextError) as exc:
        GoalText.build(**kwargs)
    assert exc.value.field == field
    assert str(exc.value).startswith(field)
