"""The rules backend on the forms of real descriptions named in issue 17, one form a test (captions not
in tests/data/parser): verbless noun phrases, part attributes, colours with materials, plurals and
counts, compound heads and mass nouns, denied relations and denied attributes."""

from __future__ import annotations

import pytest

from services.common.messages import ParsedGoal
from services.llm_parser.backends.rules import RulesParser
from services.llm_parser.goal_text import GoalText
from services.llm_parser.negation import alternatives, negation_scopes
from services.llm_parser.nlp import words_of

P = RulesParser()


def parse(text: str | None = None, target: str | None = None, **kw: str) -> ParsedGoal:
    return P.parse(GoalText.build(text=text, target=target, **kw))


def rels(g: ParsedGoal) -> set[tuple[str, str, str]]:
    return {(r.ref, r.tgt, r.rtype.value) for r in g.relations}


def denied(g: ParsedGoal) -> set[tuple[str, str, str]]:
    return {(r.ref, r.tgt, r.rtype.value) for r in g.negated_relations}


def parts(g: ParsedGoal) -> set[tuple[str, str, str]]:
    return {(p.part, p.atype.value, p.value) for p in g.part_attributes}


@pytest.mark.parametrize("text, target, expected", [
    ("Pale blue ottoman underneath a pair of hanging plants.", "ottoman", {("plant", "ottoman", "below")}),
    ("Desk with a laptop on its surface, beside the bookcase.", "desk",
     {("desk", "laptop", "above"), ("bookshelf", "desk", "near")}),
    ("A kettle on the top of the fridge.", "kettle", {("refrigerator", "kettle", "above")}),
    ("Dresser with a jewelry box on the top.", "dresser", {("dresser", "jewelry box", "above")}),
])
def test_verbless_descriptions_keep_their_prepositional_relation(text: str, target: str,
                                                                 expected: set[tuple[str, str, str]]) -> None:
    assert rels(parse(text, target)) == expected


def test_on_the_top_of_an_object_is_not_a_position_in_the_image() -> None:
    g = parse("A bench with a cushion on the top.", "bench")
    assert rels(g) == {("bench", "cushion", "above")}


@pytest.mark.parametrize("text, target, expected_parts, color", [
    ("A recliner with brown leather arms.", "armchair", {("arms", "color", "brown")}, None),
    ("A grey sofa with two yellow throw pillows.", "sofa", {("throw pillows", "color", "yellow")}, "grey"),
    ("The desk has white drawers and a black top.", "desk",
     {("drawers", "color", "white"), ("top", "color", "black")}, None),
    ("The ottoman's legs are gold.", "ottoman", {("legs", "color", "gold")}, None),
    ("Its frame is silver. The mirror hangs in the hall.", "mirror", {("frame", "color", "silver")}, None),
    ("The legs of the table are black.", "table", {("legs", "color", "black")}, None),
    ("A stool with a square seat.", "stool", {("seat", "shape", "square")}, None),
])
def test_part_attributes_belong_to_the_part(text: str, target: str, expected_parts: set, color: str | None) -> None:
    g = parse(text, target)
    assert parts(g) == expected_parts
    assert g.intrinsic.color == color


def test_part_questions_ask_about_the_part_of_the_target() -> None:
    g = parse("A floor lamp with a white fabric shade.", "lamp")
    (p,) = g.part_attributes
    assert p.part == "shade" and p.value == "white"
    assert p.questions[0].q == "Does the lamp have a white fabric shade?"
    assert all(q.value == "white" and "lamp" in q.q and "shade" in q.q and q.q.endswith("?") for q in p.questions)
    (p,) = parse("A sofa with green cushions.", "sofa").part_attributes
    assert p.questions[1].q == "Are the cushions of the outlined sofa green?"
    assert g.questions == []  # no colour of the lamp itself: nothing to ask about the whole lamp


def test_objects_placed_on_the_owner_are_not_its_parts() -> None:
    g = parse("A desk with a red lamp on it.", "desk")
    assert g.part_attributes == [] and rels(g) == {("desk", "lamp", "above")} and g.intrinsic.color is None
    g = parse("A desk with a white chair.", "chair")  # the colour of the target, not a part of the desk
    assert g.intrinsic.color == "white" and g.part_attributes == []


@pytest.mark.parametrize("text, target, color", [
    ("The stool is metal, matte black.", "stool", "matte black"),
    ("A bookshelf made from light oak, beside the desk.", "bookshelf", None),  # a tone of a material only
    ("A bookshelf built of dark grey steel.", "bookshelf", "dark grey"),
    ("An armchair upholstered in mustard corduroy.", "armchair", "mustard"),
    ("A rug in soft pink tones.", "rug", "soft pink"),
    ("A table with a walnut-colored top.", "table", None),  # the top's colour, below
    ("A copper-coloured kettle.", "kettle", "copper"),
    ("The frame of the bed is white steel.", "bed", None),  # a part ("frame of the bed")
])
def test_colours_said_with_a_material(text: str, target: str, color: str | None) -> None:
    assert parse(text, target).intrinsic.color == color


def test_material_nouns_are_not_objects_in_use() -> None:
    g = parse("The lamp base is solid iron, next to a glass.", "lamp")
    assert set(g.context) == {"lamp", "cup"}
    assert "iron" not in g.context


@pytest.mark.parametrize("text, target, expected", [
    ("A shelf above five small framed photos.", "shelf", {("picture", "shelf", "above")}),
    ("A bed under a row of three windows.", "bed", {("window", "bed", "below")}),
    ("A vase beside a stack of magazines.", "vase", {("book", "vase", "near")}),
    ("A table beneath a cluster of pendant lights.", "table", {("light", "table", "below")}),
    ("A sofa across from several folded blankets.", "sofa", {("blanket", "sofa", "near")}),
])
def test_plurals_and_counts_name_context_objects(text: str, target: str, expected: set) -> None:
    g = parse(text, target)
    assert rels(g) == expected
    assert g.relations, "a relation phrase must give a relation"


@pytest.mark.parametrize("text, target, context", [
    ("Glass coffee table near the sofa.", "coffee table", {"coffee table", "sofa"}),
    ("A glass display shelf beside the sofa.", "shelf", {"shelf", "sofa"}),  # "display" tagged as a verb
    ("Glass shower door next to the sink.", "door", {"door", "sink"}),
    ("Bathroom mirror cabinet above the sink.", "cabinet", {"cabinet", "sink"}),
    ("The kitchen cupboard door beside the fridge.", "door", {"door", "refrigerator"}),
    ("A granite worktop next to the stove.", "counter", {"counter", "stove"}),
    ("A mug of coffee on the desk.", "cup", {"cup", "desk"}),
])
def test_compound_heads_and_mass_nouns(text: str, target: str, context: set[str]) -> None:
    g = parse(text, target)
    assert set(g.context) == context
    assert len(g.relations) == 1 and g.relations[0].tgt == target


def test_a_verb_between_two_nouns_is_a_compound_noun_by_agreement() -> None:
    w = {x.lower: x for x in words_of("glass display shelf near the window")}
    assert w["display"].pos == "NOUN"
    w = {x.lower: x for x in words_of("kids display drawings on the fridge")}
    assert w["display"].pos == "VERB"  # plural subject + VBP: a real verb


@pytest.mark.parametrize("text, target, stated, denied_rel", [
    ("The lamp, not the one beside the bed.", "lamp", set(), {("bed", "lamp", "near")}),
    ("A plant that is not on the windowsill.", "plant", set(), {("window", "plant", "above")}),
    ("The rug isn't under the table but in front of the fireplace.", "rug",
     {("fireplace", "rug", "front")}, {("table", "rug", "below")}),
    ("Not the picture above the bed; the one over the desk.", "picture",
     {("desk", "picture", "above")}, {("bed", "picture", "above")}),
    ("The stool next to the counter instead of the one by the door.", "stool",
     {("counter", "stool", "near")}, {("door", "stool", "near")}),
    ("A chair that is neither near the desk nor under the window.", "chair", set(),
     {("desk", "chair", "near"), ("window", "chair", "below")}),
])
def test_denied_relations(text: str, target: str, stated: set, denied_rel: set) -> None:
    g = parse(text, target)
    assert rels(g) == stated
    assert denied(g) == denied_rel
    named = {e for r in g.negated_relations for e in (r.ref, r.tgt)} - {target}
    assert named <= set(g.negated_context) and not named & set(g.context)  # detected, never required
    assert named <= set(g.prompts)


def test_an_object_also_mentioned_outside_the_negation_stays_context() -> None:
    g = parse("A chair by the desk, not the one by the window. The window has curtains.", "chair")
    assert rels(g) == {("desk", "chair", "near")} and denied(g) == {("window", "chair", "near")}
    assert "window" in g.context and "window" not in g.negated_context


def test_negation_words_inside_relation_phrases_and_emphasis_deny_nothing() -> None:
    g = parse("The bench is not far from the door.", "bench")
    assert rels(g) == {("door", "bench", "near")} and g.negated_relations == []
    g = parse("The lamp is not only tall but also beside the sofa.", "lamp")
    assert rels(g) == {("sofa", "lamp", "near")} and g.negated_relations == []


@pytest.mark.parametrize("text, target, color, denied_values", [
    ("A mug that is neither green nor orange.", "cup", None, {("color", "green"), ("color", "orange")}),
    ("The blanket isn't grey.", "blanket", None, {("color", "grey")}),
    ("Not the black armchair but the brown one.", "armchair", "brown", {("color", "black")}),
    ("The mirror is oval, not rectangular.", "mirror", None, {("shape", "rectangular")}),
    ("A rug that is not red or orange, by the sofa.", "rug", None, {("color", "red"), ("color", "orange")}),
    ("The lamp is never the white one.", "lamp", None, {("color", "white")}),
])
def test_denied_attributes(text: str, target: str, color: str | None, denied_values: set) -> None:
    g = parse(text, target)
    assert g.intrinsic.color == color
    assert {(n.atype.value, n.value) for n in g.negated_attributes} == denied_values
    for n in g.negated_attributes:
        assert n.questions and all(q.value == n.value and target in q.q for q in n.questions)
    assert all(q.q.count(" not ") == 0 for q in g.questions)


def test_a_denied_colour_is_never_the_target_colour() -> None:
    g = parse("A chair that isn't black, next to the desk.", "chair")
    assert g.intrinsic.color is None and g.questions == []
    assert [n.value for n in g.negated_attributes] == ["black"]


def test_a_denied_colour_ends_at_a_new_predicate() -> None:
    g = parse("The cabinet is not brown and stands by the fridge.", "cabinet")
    assert rels(g) == {("refrigerator", "cabinet", "near")} and g.negated_relations == []
    assert [n.value for n in g.negated_attributes] == ["brown"]


def test_negation_scopes_and_alternatives() -> None:
    words = words_of("A chair, not the one by the window, near the desk.")
    (scope,) = negation_scopes(words)
    assert [w.lower for w in words[scope[0]:scope[1]]] == ["not", "the", "one", "by", "the", "window"]
    assert negation_scopes(words_of("It is not only big but also red.")) == []
    assert alternatives("red or blue") == ["red", "blue"] and alternatives("black and white") == ["black and white"]


def test_old_conventions_still_hold() -> None:
    g = parse("A white chair with a red cushion, placed next to a glass dining table.", "chair")
    assert g.intrinsic.color == "white" and parts(g) == {("cushion", "color", "red")}
    assert set(g.context) == {"chair", "cushion", "dining table"} and rels(g) == {("dining table", "chair", "near")}
    g = parse("A rectangular rug with red and blue patterns lies beneath the dining table.", "rug")
    assert g.intrinsic.color == "red and blue" and g.part_attributes == []
