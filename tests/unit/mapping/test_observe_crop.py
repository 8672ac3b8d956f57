"""A detection's mask is back-projected on its own box: the same observation as over the whole frame."""

from __future__ import annotations

import numpy as np
import pytest

from services.mapping import instances as inst
from services.mapping.mapper import prepare_frame
from services.mapping.settings import MapParams
from tests.unit.mapping.test_derived_reuse import _walk

pytestmark = pytest.mark.timeout(60)


@pytest.mark.parametrize("stride_px,erode_px", [(2, 2), (3, 1), (1, 0)])
def test_a_detection_cut_to_its_box_gives_the_same_observation_as_the_whole_frame(monkeypatch, stride_px, erode_px):
    frames = _walk(12)
    kw = dict(stride_px=stride_px, erode_px=erode_px, max_range_m=5.0, voxel_m=0.05, min_points=5)
    whole_frame = lambda m: (0, 0, m.shape[1], m.shape[0]) if m.any() else (0, 0, 0, 0)  # noqa: E731
    compared = 0
    for fr, arrs, dets, darrs in frames:
        fd = prepare_frame(fr, arrs, MapParams())
        sim = darrs["similarity"].astype(np.float32)
        for det in dets.detections:
            mask = darrs["masks"][det.mask_index]
            args = (mask, fd.depth_m, fd.intr, fd.T)
            meta = dict(category=det.label, step=fr.step, bbox_xyxy_px=det.bbox_xyxy_px, det_score=0.9,
                        confirmed=True, similarity=sim)
            cut = inst.observe(*args, **meta, **kw)
            with monkeypatch.context() as mp:
                mp.setattr(inst.cv2, "boundingRect", whole_frame)
                full = inst.observe(*args, **meta, **kw)
            # A boolean mask (what a backend may send) is the same mask.
            as_bool = inst.observe(mask.astype(bool), *args[1:], **meta, **kw)
            assert (cut is None) == (full is None) == (as_bool is None)
            if as_bool is not None and cut is not None:
                assert np.array_equal(as_bool.voxels, cut.voxels)
            if cut is not None and full is not None:
                assert np.array_equal(cut.voxels, full.voxels)
                assert cut.view == full.view
                compared += 1
    assert compared >= 5
