"""Acceptance on surveyed buildings with known geometry (rooms, walls, instances, value map, frontiers).

Frames are ray-cast from :class:`bench.mapping.BoxBuilding` (seeded box buildings: walls with doorways and
lintels, furniture), at 320x240 with strides halved so the point density equals 640x480 at the default
strides. Each building is surveyed from every room centre and doorway (6 headings each), which sees it
fully. One module-scoped survey of 20 buildings feeds every test.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

from bench.mapping import BoxBuilding, make_detections, make_frame
from services.mapping.mapper import Mapper, prepare_frame
from services.mapping.settings import MapParams

pytestmark = pytest.mark.timeout(240)
N_BUILDINGS = 20


@dataclass
class Survey:
    building: BoxBuilding
    mapper: Mapper
    sightings: dict[int, int]
    caption_cats: set[str]


def _params() -> MapParams:
    return MapParams(depth_stride_px=2, wall_stride_px=2, instance_stride_px=1)


@pytest.fixture(scope="module")
def surveys() -> list[Survey]:
    out = []
    params = _params()
    for seed in range(N_BUILDINGS):
        b = BoxBuilding.generate(seed)
        poses = b.survey(yaws=6)
        m = Mapper(params, poses[0][0], poses[0][1])
        seen: dict[int, int] = {}
        # The caption names the first object's category: the value map should peak on such objects.
        cats = {b.objects[0].category}
        for k, pose in enumerate(poses):
            fr, arrs, ids = make_frame(b, pose, k, width_px=320, height_px=240)
            dets, darrs = make_detections(b, ids, k, caption=f"the {next(iter(cats))}", caption_categories=cats,
                                          min_pixels=60)
            for d in dets.detections:
                iid = int(np.bincount(ids[darrs["masks"][d.mask_index] > 0]).argmax())
                seen[iid] = seen.get(iid, 0) + 1
            fd = prepare_frame(fr, arrs, params)
            m.add_geometry(fd)
            m.add_semantics(fd, dets, darrs)
        out.append(Survey(b, m, seen, cats))
    return out


def test_room_count_matches_in_90_percent(surveys):
    ok = [len(s.mapper.derive().rooms.areas_m2) == len(s.building.rooms) for s in surveys]
    assert sum(ok) >= 0.9 * len(ok), [(len(s.mapper.derive().rooms.areas_m2), len(s.building.rooms)) for s in surveys]


def test_rooms_match_true_rooms(surveys):
    """Each true room centre lies in its own found room (rooms separate at doors, not only count right)."""
    good = 0
    for s in surveys:
        seg = s.mapper.derive().rooms
        ids = [seg.room_at((x0 + x1) / 2, (y0 + y1) / 2) for x0, y0, x1, y1 in s.building.rooms]
        good += int(all(i >= 0 for i in ids) and len(set(ids)) == len(ids))
    assert good >= 0.9 * len(surveys)


def _dist_to_walls(b: BoxBuilding, x: np.ndarray, y: np.ndarray) -> np.ndarray:
    d = np.full(x.shape, np.inf)
    for w in b.walls:
        if w.lo[2] > 1.0:  # lintels: no wall pixels expected there
            continue
        dx = np.maximum(np.maximum(w.lo[0] - x, x - w.hi[0]), 0)
        dy = np.maximum(np.maximum(w.lo[1] - y, y - w.hi[1]), 0)
        d = np.minimum(d, np.hypot(dx, dy))
    return d


def test_wall_layer_within_10cm_for_95_percent(surveys):
    fracs = []
    for s in surveys:
        d = s.mapper.derive()
        ii, jj = np.nonzero(d.walls)
        assert len(ii) > 100
        x, y = d.spec.to_world(ii, jj)
        fracs.append(float(np.mean(_dist_to_walls(s.building, x, y) <= 0.10)))
    assert np.mean(fracs) >= 0.95 and min(fracs) >= 0.85, fracs


def test_objects_become_exactly_one_instance(surveys):
    good = total = 0
    misses = []
    for s in surveys:
        lms = list(s.mapper.instances.landmarks.instances.values())
        for o in s.building.objects:
            if s.sightings.get(o.instance_id, 0) < 3:
                continue
            total += 1
            cx, cy, cz = o.center
            near = [ins for ins in lms if ins.category == o.category
                    and o.lo[0] - 0.25 <= ins.center[0] <= o.hi[0] + 0.25
                    and o.lo[1] - 0.25 <= ins.center[1] <= o.hi[1] + 0.25]
            if len(near) == 1 and math.dist(near[0].center, (cx, cy, cz)) <= 0.2:
                good += 1
            else:
                misses.append((s.building.seed, o.category, len(near),
                               [np.round(n.center, 2).tolist() for n in near], np.round(o.center, 2).tolist()))
    assert total > 100
    assert good >= 0.9 * total, (good, total, misses[:10])


def test_no_phantom_instances(surveys):
    """Instances away from every true object of their category are rare (no fragments left over)."""
    phantom = total = 0
    for s in surveys:
        for ins in s.mapper.instances.landmarks.instances.values():
            total += 1
            same = [o for o in s.building.objects if o.category == ins.category
                    and o.lo[0] - 0.3 <= ins.center[0] <= o.hi[0] + 0.3 and o.lo[1] - 0.3 <= ins.center[1] <= o.hi[1] + 0.3]
            phantom += int(not same)
    assert phantom <= 0.05 * total


def test_value_map_highest_near_caption_objects(surveys):
    wins = total = 0
    for s in surveys:
        d = s.mapper.derive()
        match = [o for o in s.building.objects if o.category in s.caption_cats]
        other = [o for o in s.building.objects if o.category not in s.caption_cats]
        if not match or not other:
            continue

        def best(objs):
            v = 0.0
            for o in objs:
                i0, j0 = d.spec.to_cell(o.lo[0], o.lo[1])
                i1, j1 = d.spec.to_cell(o.hi[0], o.hi[1])
                patch = d.value[max(0, i0):i1 + 1, max(0, j0):j1 + 1].astype(np.float32)
                v = max(v, float(patch.max()) if patch.size else 0.0)
            return v

        total += 1
        top = np.unravel_index(int(np.argmax(d.value)), d.value.shape)
        x, y = d.spec.to_world(*top)
        near_match = any(o.lo[0] - 0.3 <= x <= o.hi[0] + 0.3 and o.lo[1] - 0.3 <= y <= o.hi[1] + 0.3 for o in match)
        wins += int(near_match and best(match) > best(other) + 0.3)
    assert total >= 10 and wins >= 0.9 * total, (wins, total)


def test_frontiers_vanish_when_fully_explored(surveys):
    left = [(s.building.seed, [(f.x_m, f.y_m, f.size_cells) for f in s.mapper.derive().frontiers])
            for s in surveys if s.mapper.derive().frontiers]
    assert not left, left
