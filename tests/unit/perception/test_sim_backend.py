"""The sim backend on synthetic simulator-style frames: matching, misses, confusions, masks, similarity."""

from __future__ import annotations

import numpy as np
import pytest
from perception_synth import make_goal, make_scene

from services.perception.backends.base import FrameInput
from services.perception.goals import GoalSpec


def _frame(scene, step=0, episode="ep0"):
    return FrameInput("r0", episode, step, scene.rgb, scene.ids, scene.objects)


def _spec(target, context, caption="x", mode="contextnav"):
    return GoalSpec.from_active(make_goal(target, context, caption, mode=mode))


def test_open_vocabulary_labels_are_prompts(sim_backend):
    scene = make_scene([("couch", "red", (20, 200, 200, 320)), ("dining table", "brown", (250, 250, 400, 330)),
                        ("coffee table", "brown", (420, 300, 560, 360)), ("television", "black", (300, 40, 420, 120))])
    goal = _spec("sofa", ["coffee table", "tv"])
    res = sim_backend().perceive([(_frame(scene), goal)])[0]
    got = {c.label: c for c in res.candidates}
    assert set(got) == {"sofa", "coffee table", "tv"}
    # Each label sits on the right object: the couch, the coffee table (not the dining table), the tv.
    assert scene.ids[got["sofa"].mask].min() == 1
    assert set(np.unique(scene.ids[got["coffee table"].mask])) == {3}
    assert set(np.unique(scene.ids[got["tv"].mask])) == {4}
    assert all(c.confirmed and c.confirm_source == "sim" and 0.45 <= c.score <= 1 for c in res.candidates)
    assert set(res.timings_ms) == {"detect_ms", "segment_ms", "confirm_ms", "similarity_ms"}


def test_masks_are_eroded_and_boxes_tight(sim_backend):
    scene = make_scene([("bed", "white", (100, 100, 300, 300))])
    res = sim_backend(sim_erosion_px=2).perceive([(_frame(scene), _spec("bed", []))])[0]
    (c,) = res.candidates
    assert c.bbox_xyxy_px == [102.0, 102.0, 298.0, 298.0]
    assert int(c.mask.sum()) == 196 * 196


def test_min_area_hides_tiny_objects(sim_backend):
    scene = make_scene([("vase", "blue", (10, 10, 16, 16)), ("vase", "red", (100, 100, 140, 140))])
    res = sim_backend(sim_min_area_px=60, sim_erosion_px=0).perceive([(_frame(scene), _spec("vase", []))])[0]
    assert len(res.candidates) == 1 and res.candidates[0].bbox_xyxy_px == [100.0, 100.0, 140.0, 140.0]


def _random_scenes(n, seed=1, w=160, h=120):
    rng = np.random.default_rng(seed)
    cats = ["chair", "bed", "sofa", "lamp", "plant", "table"]
    colours = ["white", "red", "blue", "green", "brown"]
    for i in range(n):
        objs = []
        for k in range(8):
            x0, y0 = int(rng.integers(0, w - 30)), int(rng.integers(0, h - 30))
            objs.append((cats[k % len(cats)], colours[int(rng.integers(len(colours)))],
                         (x0, y0, x0 + int(rng.integers(12, 30)), y0 + int(rng.integers(12, 30)))))
        yield make_scene(objs, h=h, w=w, seed=i)


def test_recall_and_configured_miss_rate(sim_backend):
    goal = _spec("chair", ["bed", "sofa", "lamp", "plant", "table"])
    full = sim_backend(sim_miss_rate=0.0, sim_erosion_px=0, sim_min_area_px=20)
    lossy = sim_backend(sim_miss_rate=0.2, sim_erosion_px=0, sim_min_area_px=20)
    visible = found = found_lossy = 0
    for step, scene in enumerate(_random_scenes(250)):
        f = _frame(scene, step=step)
        areas = np.bincount(scene.ids.ravel(), minlength=9)
        vis = {o.instance_id for o in scene.objects if areas[o.instance_id] >= 20}
        a = full.perceive([(f, goal)])[0]
        b = lossy.perceive([(f, goal)])[0]
        got = {int(np.bincount(scene.ids[c.mask]).argmax()) for c in a.candidates}
        visible += len(vis)
        found += len(got & vis)
        found_lossy += len(b.candidates)
    assert visible > 1500
    assert found / visible >= 0.99
    miss = 1.0 - found_lossy / found
    assert abs(miss - 0.2) <= 0.02, miss


def test_misses_are_deterministic_per_episode_and_step(sim_backend):
    scene = next(_random_scenes(1))
    goal = _spec("chair", ["bed", "sofa", "lamp", "plant", "table"])
    be = sim_backend(sim_miss_rate=0.5, sim_min_area_px=5)
    runs = [[c.bbox_xyxy_px for c in be.perceive([(_frame(scene, step=s), goal)])[0].candidates]
            for s in (3, 3, 4, 5, 6, 7)]
    assert runs[0] == runs[1]
    assert any(r != runs[0] for r in runs[2:])


def test_label_confusion_with_similar_categories(sim_backend):
    scene = make_scene([("armchair", "red", (50, 50, 200, 200)), ("toilet", "white", (300, 50, 400, 200))])
    goal = _spec("sofa", [])
    assert sim_backend(sim_confusion_rate=0.0).perceive([(_frame(scene), goal)])[0].candidates == []
    res = sim_backend(sim_confusion_rate=1.0, sim_confusion_min_similarity=0.5).perceive([(_frame(scene), goal)])[0]
    # The armchair (similar to "sofa") is reported as a sofa; the toilet (unrelated) never is.
    assert [c.label for c in res.candidates] == ["sofa"]
    assert set(np.unique(scene.ids[res.candidates[0].mask])) == {1}


def test_similarity_follows_the_caption(sim_backend):
    scene = make_scene([("dresser", "white", (40, 100, 200, 300)), ("chair", "red", (400, 200, 500, 320))])
    be = sim_backend()
    caption = "the white dresser with a mirror on top, next to the bed"
    res = be.perceive([(_frame(scene), _spec("dresser", ["bed", "mirror"], caption))])[0]
    sim = res.similarity
    assert sim.shape == scene.ids.shape and sim.dtype == np.float32
    assert 0.0 <= sim.min() and sim.max() <= 1.0
    dresser, chair, bg = sim[scene.ids == 1].mean(), sim[scene.ids == 2].mean(), sim[scene.ids == 0].mean()
    assert dresser > bg and dresser > chair + 0.2
    # vlfm mode: the caption is the bare category; a white dresser still scores high.
    spec = _spec("dresser", ["bed"], caption, mode="vlfm")
    assert spec.caption == "dresser"


@pytest.mark.parametrize("colour,other", [("white", "red"), ("black", "yellow"), ("red", "blue"),
                                          ("blue", "orange"), ("green", "pink"), ("yellow", "purple"),
                                          ("orange", "blue"), ("brown", "white"), ("pink", "green"),
                                          ("purple", "yellow"), ("gray", "red"), ("beige", "blue")])
def test_colour_answers_from_pixels(sim_backend, colour, other):
    from services.common.messages import AttributeType, Verdict, verdict_of_score

    scene = make_scene([("dresser", colour, (200, 150, 400, 350))])
    be = sim_backend()
    f = _frame(scene)
    m = scene.ids == 1
    yes = be.attribute(f, m, f"Is the dresser {colour}?", AttributeType.COLOR, colour)
    no = be.attribute(f, m, f"Is the dresser {other}?", AttributeType.COLOR, other)
    assert verdict_of_score(yes.score_0_15) is Verdict.YES, yes
    assert verdict_of_score(no.score_0_15) is Verdict.NO, no
    # The colour may come from the question alone.
    assert verdict_of_score(be.attribute(f, m, f"Is it {colour}?", None, None).score_0_15) is Verdict.YES


def test_colour_unknown_when_small_dark_or_truncated(sim_backend):
    from services.common.messages import AttributeType, Verdict, verdict_of_score

    be = sim_backend()
    small = make_scene([("vase", "red", (300, 200, 310, 210))])
    dark = make_scene([("dresser", "white", (200, 150, 400, 350))], shade=(0.06, 0.08))
    cut = make_scene([("dresser", "red", (0, 100, 200, 479))])
    for scene, why in ((small, "below"), (dark, "dark")):
        ans = be.attribute(_frame(scene), scene.ids == 1, "Is it blue?", AttributeType.COLOR, "blue")
        assert verdict_of_score(ans.score_0_15) is Verdict.UNKNOWN, (why, ans)
        assert any(why in w for w in ans.warnings)
    # A cut-off object still shows its colour: a No from the visible pixels; the stricter rule on demand.
    ans = be.attribute(_frame(cut), cut.ids == 1, "Is it blue?", AttributeType.COLOR, "blue")
    assert verdict_of_score(ans.score_0_15) is Verdict.NO
    ans = sim_backend(vqa_border_colour=True).attribute(_frame(cut), cut.ids == 1, "Is it blue?",
                                                          AttributeType.COLOR, "blue")
    assert verdict_of_score(ans.score_0_15) is Verdict.UNKNOWN and any("border" in w for w in ans.warnings)
    ans = be.attribute(_frame(cut), cut.ids == 1, "Is it rectangular?", AttributeType.SHAPE, "rectangular")
    assert verdict_of_score(ans.score_0_15) is Verdict.UNKNOWN          # its outline is cut: shape unknown


def test_min_area_scales_with_the_image(sim_backend):
    """300 px of a 640x480 frame is the same share as 42 px of a 240x180 one."""
    from services.common.messages import AttributeType, Verdict, verdict_of_score

    scene = make_scene([("vase", "red", (100, 80, 108, 88))], h=180, w=240)    # 64 px: 0.15% of the view
    ans = sim_backend().attribute(_frame(scene), scene.ids == 1, "Is it red?", AttributeType.COLOR, "red")
    assert verdict_of_score(ans.score_0_15) is Verdict.YES


def test_category_confirmation_and_box_segmentation(sim_backend):
    scene = make_scene([("couch", "red", (50, 50, 300, 300)), ("lamp", "white", (320, 40, 360, 200))])
    be = sim_backend()
    f = _frame(scene)
    assert be.confirm(f, scene.ids == 1, "sofa").probability >= 0.9
    assert be.confirm(f, scene.ids == 1, "bed").probability <= 0.1
    m = be.segment_box(f, [40.0, 40.0, 310.0, 310.0])
    assert set(np.unique(scene.ids[m])) == {1}


def test_an_object_answers_to_every_name_the_simulator_gives_it(sim_backend):
    """A perfect detector knows a sideboard when it sees a dresser; text similarity alone does not
    (MiniLM puts 'sideboard' at 0.29 of 'dresser', below the 0.7 match threshold)."""
    scene = make_scene([("dresser", "white", (100, 200, 300, 380)), ("lamp", "red", (400, 100, 460, 200))])
    scene.objects[0] = scene.objects[0].model_copy(update={"names": ["sideboard", "chest of drawers"]})
    goal = _spec("sideboard", ["lamp"])
    got = {c.label for c in sim_backend().perceive([(_frame(scene), goal)])[0].candidates}
    assert got == {"sideboard", "lamp"}
    got = {c.label for c in sim_backend(sim_use_names=False).perceive([(_frame(scene), goal)])[0].candidates}
    assert got == {"lamp"}
    box = sim_backend().confirm(_frame(scene), scene.ids == 1, "sideboard")
    assert box.probability >= 0.9


def test_shape_from_the_outline_never_calls_a_side_view_not_round(sim_backend):
    """A cylinder seen from the side has a straight-sided outline, like a box: 'round?' is Unknown
    there, never No; 'rectangular?' is Yes, and an elliptical outline is round."""
    from services.common.messages import AttributeType, Verdict, verdict_of_score

    be = sim_backend()
    box = make_scene([("trash can", "gray", (200, 150, 300, 330))])
    disc = make_scene([("table", "brown", (150, 150, 450, 330))], round_ids={1})
    v = lambda sc, word: verdict_of_score(be.attribute(_frame(sc), sc.ids == 1, f"Is it {word}?",  # noqa: E731
                                                       AttributeType.SHAPE, word).score_0_15)
    assert v(box, "round") is Verdict.UNKNOWN and v(box, "rectangular") is Verdict.YES
    assert v(disc, "round") is Verdict.YES and v(disc, "rectangular") is Verdict.NO


def test_a_two_coloured_question_asks_for_both_colours(sim_backend):
    """'Is the lamp yellow and blue?' of a blue lamp with a yellow shade (a quarter of it) is Yes; of a
    red lamp, No; the old reading took the first colour alone and said No to the right lamp."""
    from services.common.messages import AttributeType, Verdict, verdict_of_score

    be = sim_backend()
    lamp = make_scene([("lamp", "blue", (200, 160, 300, 400)), ("lamp", "yellow", (200, 100, 300, 160))])
    mask = (lamp.ids == 1) | (lamp.ids == 2)
    v = lambda sc, m, q: verdict_of_score(be.attribute(_frame(sc), m, q, AttributeType.COLOR,  # noqa: E731
                                                       q.split("is it ")[-1].rstrip("?")).score_0_15)
    assert v(lamp, mask, "is it yellow and blue?") is Verdict.YES
    red = make_scene([("lamp", "red", (200, 100, 300, 400))])
    assert v(red, red.ids == 1, "is it yellow and blue?") is Verdict.NO
    assert v(lamp, mask, "is it yellow?") is not Verdict.YES          # one colour still means mostly that
