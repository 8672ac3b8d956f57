"""Small pure helpers: mask/box geometry, word normalisation, colour words, the frame ring."""

from __future__ import annotations

import numpy as np
import pytest

from services.perception.backends.base import FrameInput
from services.perception.colors import canonical_colour, colour_in_text
from services.perception.frame_ring import FrameRing, RingEntry
from services.perception.masks import bbox_of_mask, border_fraction, box_iou, box_iou_matrix, erode, nms
from services.perception.vocabulary import lexical_match, normalise, singular


def test_boxes_and_masks():
    m = np.zeros((50, 60), bool)
    assert bbox_of_mask(m) is None
    m[10:20, 5:15] = True
    assert bbox_of_mask(m) == [5.0, 10.0, 15.0, 20.0]
    assert box_iou([0, 0, 10, 10], [5, 0, 15, 10]) == pytest.approx(1 / 3)
    assert box_iou([0, 0, 0, 10], [0, 0, 0, 10]) == 0.0
    mat = box_iou_matrix(np.array([[0, 0, 10, 10]]), np.array([[0, 0, 10, 10], [20, 20, 30, 30]]))
    assert mat.tolist() == [[1.0, 0.0]]
    assert nms(np.array([[0, 0, 10, 10], [1, 0, 11, 10], [20, 20, 30, 30]]), np.array([0.5, 0.9, 0.4]), 0.5) == [1, 2]
    assert int(erode(m, 1).sum()) == 8 * 8
    assert border_fraction(m, 2) == 0.0
    m2 = np.zeros((50, 60), bool)
    m2[0:10, 0:10] = True
    assert border_fraction(m2, 2) == pytest.approx(0.5)


@pytest.mark.parametrize("word,want", [("chairs", "chair"), ("shelves", "shelf"), ("boxes", "box"),
                                       ("bookcases", "bookcase"), ("glass", "glass"), ("libraries", "library"),
                                       ("bus", "bus"), ("tv", "tv")])
def test_singular(word, want):
    assert singular(word) == want


def test_lexical_matches():
    assert normalise("Coffee_Tables") == "coffee table"
    assert lexical_match("lamp", "floor lamp") and lexical_match("night stand", "nightstand")
    assert not lexical_match("coffee table", "dining table") and not lexical_match("floor lamp", "lamp")


def test_colour_words():
    assert canonical_colour("Grey") == "gray" and canonical_colour("navy") == "blue" and canonical_colour("wood") is None
    assert colour_in_text("Is the dresser off-white or cream?") == "white"
    assert colour_in_text("Is it round?") is None


def test_frame_ring_evicts_oldest():
    ring = FrameRing(2)
    for s in range(3):
        ring.put(RingEntry(FrameInput("r0", "e", s, np.zeros((8, 8, 3), np.uint8))))
    assert ring.get("e", 0) is None and ring.get("e", 2) is not None and ring.evicted == 1
    with pytest.raises(ValueError):
        FrameRing(0)
