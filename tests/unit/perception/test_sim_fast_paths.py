"""The realistic similarity's cheaper per-frame passes give what the passes they replaced gave: pixel
names bit for bit, per-object colour counts whatever the id range, and one outline judgement per shape."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from services.common.messages import TruthObject
from services.perception.backends.base import FrameInput
from services.perception.colors import (
    _REF_LAB,
    L_WEIGHT,
    VisibilityLimits,
    _lab,
    judge_outline,
    name_pixels,
    score_shape,
)

synth = sys.modules["perception_synth"]


def _names_reference(pixels: np.ndarray, gain: float) -> tuple[np.ndarray, np.ndarray]:
    """name_pixels as first written: an (N, K, 3) difference and an einsum."""
    px = np.clip(pixels.reshape(-1, 3).astype(np.float32) * gain, 0, 255).astype(np.uint8)
    lab = _lab(px[:, None, :])[:, 0, :]
    d = lab[:, None, :] - _REF_LAB[None, :, :]
    d[..., 0] *= L_WEIGHT
    return np.argmin(np.einsum("nkc,nkc->nk", d, d), axis=1), lab[:, 0]


@pytest.mark.parametrize("gain", [1.0, 1.27, 1.6])
def test_pixel_names_are_the_einsum_versions_bit_for_bit(gain: float) -> None:
    grid = np.stack(np.meshgrid(*(np.arange(0, 256, 5),) * 3, indexing="ij"), -1).reshape(-1, 3).astype(np.uint8)
    names, light = name_pixels(grid, gain)
    ref_names, ref_light = _names_reference(grid, gain)
    assert np.array_equal(names, ref_names) and np.array_equal(light, ref_light)


def test_colour_counts_by_id_index_match_the_sorted_path(sim_backend) -> None:
    """Small ids index count rows directly; ids too large for that go through np.unique. Moving every id
    past the threshold must not change a single description."""
    from services.perception.backends import sim as sim_mod

    be = sim_backend(sim_profile="realistic")
    sc = synth.make_scene([("chair", "red", (20, 200, 140, 380)), ("table", "white", (330, 220, 470, 400)),
                           ("lamp", "yellow", (330, 40, 400, 150)), ("sofa", "black", (480, 300, 630, 470))],
                          shade=(0.3, 1.0), round_ids={2})
    small = be._seen_descriptions(FrameInput("r0", "ep", 0, sc.rgb, sc.ids, sc.objects), sc.ids, sc.objects)
    shift = sim_mod._MAX_LUT_ID
    ids = np.where(sc.ids > 0, sc.ids + shift, 0).astype(np.int64)
    objs = [TruthObject(**(o.model_dump() | {"instance_id": o.instance_id + shift})) for o in sc.objects]
    large = be._seen_descriptions(FrameInput("r0", "ep", 0, sc.rgb, ids, objs), ids, objs)
    assert small == large and len(set(small)) == 4


def _ellipse(h: int, w: int, ry: float, rx: float) -> np.ndarray:
    yy, xx = np.mgrid[0:h, 0:w]
    return ((yy - h / 2) / ry) ** 2 + ((xx - w / 2) / rx) ** 2 <= 1.0


@pytest.mark.parametrize("mask", [
    _ellipse(120, 160, 50, 70), np.pad(np.ones((60, 90), bool), 20), np.pad(np.ones((4, 5), bool), 3),
    np.pad(np.tri(80, 80, dtype=bool), 10), np.ones((50, 50), bool)])
def test_one_outline_judgement_answers_as_two_shape_scores_did(mask: np.ndarray) -> None:
    limits = VisibilityLimits().for_image(240, 320)
    j = judge_outline(mask, limits, 0)
    assert (j.unknown is None and j.round) == (score_shape(mask, "round", limits, 0)[0] >= 11)
    assert (j.unknown is None and j.boxy) == (score_shape(mask, "rectangular", limits, 0)[0] >= 11)


def test_exposure_gain_is_the_row_max_versions() -> None:
    from services.perception.colors import exposure_gain

    rng = np.random.default_rng(3)
    for h, w in [(240, 320), (480, 640), (7, 5), (0, 0)]:
        rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        sub = rgb[::4, ::4].reshape(-1, 3)
        hi = float(np.percentile(sub.max(axis=1), 99.0)) if sub.size else 255.0
        assert exposure_gain(rgb) == float(np.clip(250.0 / max(hi, 1.0), 1.0, 1.6))
    dim = (rng.random((240, 320, 3)) * 120).astype(np.uint8)      # a dark frame: the gain is above 1
    sub = dim[::4, ::4].reshape(-1, 3)
    assert exposure_gain(dim) == float(np.clip(250.0 / float(np.percentile(sub.max(axis=1), 99.0)), 1.0, 1.6)) > 1.0
