"""The category lexicon: size, synonym groups, canonical names shared with the rest of the stack."""

from __future__ import annotations

from services.llm_parser import lexicon as lx


def test_at_least_150_categories_with_synonyms() -> None:
    labels = lx.canonical_labels()
    assert len(labels) >= 150
    assert len(lx.surface_to_canonical()) > 3 * len(labels)


def test_step_loop_canonical_names() -> None:
    # docs/step-loop.md, "Categories"
    expect = {"couch": "sofa", "television": "tv", "bedside table": "nightstand", "fridge": "refrigerator",
              "bookcase": "bookshelf", "painting": "picture", "potted plant": "plant",
              "chest of drawers": "dresser", "trash can": "trash can", "coffee table": "coffee table"}
    for surface, canon in expect.items():
        assert lx.canonical_of(surface) == canon, surface


def test_no_surface_form_in_two_groups() -> None:
    seen: dict[str, str] = {}
    for canon, syns in lx.CATEGORIES.items():
        for s in (canon, *syns):
            assert seen.setdefault(s, canon) == canon, f"{s!r} in {seen[s]!r} and {canon!r}"


def test_word_classes_do_not_overlap_objects() -> None:
    table = lx.surface_to_canonical()
    assert not (set(table) & lx.COLORS)
    assert not (set(table) & lx.NON_OBJECTS)
    assert lx.is_color_word("blue-green") and lx.is_color_word("off-white") and not lx.is_color_word("wooden")
    assert lx.is_shape_word("l-shaped") and lx.is_shape_word("round") and not lx.is_shape_word("-shaped")


def test_parents() -> None:
    assert lx.is_ancestor("chair", "armchair")
    assert lx.is_ancestor("table", "coffee table")
    assert not lx.is_ancestor("table", "sofa")
