"""TGIN episodes: the episode model, the episode-set file format, and seeded generation per split.

File format (``.json.gz``, close to CoIN-Bench's so one loader shape serves both)::

    {"format": "contextnav-sim-episodes", "version": 1, "split": "coin-seen", "seed": 0,
     "generator": {...}, "episodes": [Episode, ...]}

An :class:`Episode` names its scene (``scene_seed`` for the embedded simulator, ``scene_id`` for
Habitat scans), the start pose, the target instance (``object_instance_id``), its same-category
distractors, the caption the agent gets (``instruction``; InstanceNav also has ``intrinsic_text`` and
``extrinsic_text``) and the ground truth it was written from (``truth``: target attributes, context
objects, relation triples and the narrator viewpoint). Success follows the split: 0.25 m / 500 steps
(CoIN-Bench style) or 1.0 m / 1,000 steps (InstanceNav style).

Splits: ``coin-seen``, ``coin-seen-synonyms`` (same targets; captions and target names use synonyms),
``coin-unseen`` (target categories disjoint from ``coin-seen``), ``instancenav`` (six categories,
separate intrinsic and extrinsic strings).
"""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from services.common.messages import RelationType
from services.sim.captions import describe
from services.sim.scene import Scene, build_scene

FORMAT = "contextnav-sim-episodes"
VERSION = 1

SEEN = ("cabinet", "bed", "table", "chair", "tv", "wardrobe", "desk", "nightstand", "lamp", "kitchen cabinet",
        "shelf", "trash can", "sofa", "armchair", "bookshelf", "towel")
UNSEEN = ("mirror", "picture", "dresser", "plant", "vase", "clock", "cushion", "rug", "book", "radiator", "stool",
          "bench", "ottoman", "coffee table")
INSTANCENAV = ("chair", "sofa", "tv", "bed", "toilet", "plant")


class SplitSpec(BaseModel):
    name: str
    targets: tuple[str, ...]
    min_distractors: int
    success_radius_m: float
    max_steps: int
    synonyms: bool = False
    separate: bool = False


SPLITS: dict[str, SplitSpec] = {
    "coin-seen": SplitSpec(name="coin-seen", targets=SEEN, min_distractors=2, success_radius_m=0.25, max_steps=500),
    "coin-seen-synonyms": SplitSpec(name="coin-seen-synonyms", targets=SEEN, min_distractors=2,
                                    success_radius_m=0.25, max_steps=500, synonyms=True),
    "coin-unseen": SplitSpec(name="coin-unseen", targets=UNSEEN, min_distractors=2, success_radius_m=0.25,
                             max_steps=500),
    "instancenav": SplitSpec(name="instancenav", targets=INSTANCENAV, min_distractors=0, success_radius_m=1.0,
                             max_steps=1000, separate=True),
}
MIN_START_GEODESIC_M = 3.0

Num = Annotated[float, Field(allow_inf_nan=False)]


class Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class StartPose(Model):
    x_m: Num
    y_m: Num
    yaw_rad: Num


class ContextTruth(Model):
    instance_id: int
    category: str
    name: str = Field(description="Word the caption uses (a synonym in the synonyms split)")
    color: str = ""


class RelationTruth(Model):
    """``tgt`` is ``rtype`` of ``ref`` (categories, with instance ids), worded as ``phrase``."""

    ref: str
    tgt: str
    ref_id: int
    tgt_id: int
    rtype: RelationType
    phrase: str = ""


class CaptionTruth(Model):
    target_color: str = ""
    target_shape: str | None = None
    stated_color: str | None = None
    stated_shape: str | None = None
    room: str | None = None
    context: list[ContextTruth] = Field(default_factory=list)
    relations: list[RelationTruth] = Field(default_factory=list)
    viewpoint_xy: list[Num] | None = Field(default=None, description="Narrator viewpoint (x, y), m")
    anchor_xy: list[Num] | None = None


class Episode(Model):
    episode_id: str
    split: str
    source: Literal["procgen", "coin-bench", "instancenav"] = "procgen"
    scene_id: str
    scene_seed: int | None = Field(default=None, description="Seed of the embedded simulator's scene")
    start: StartPose
    object_instance_id: int
    target_category: str
    target_name: str = Field(description="Target word given to the agent (a synonym in the synonyms split)")
    distractor_ids: list[int] = Field(default_factory=list)
    instruction: str
    intrinsic_text: str = ""
    extrinsic_text: str = ""
    truth: CaptionTruth = Field(default_factory=CaptionTruth)
    success_radius_m: float = Field(gt=0)
    max_steps: int = Field(gt=0)
    geodesic_start_m: float | None = None
    view_points: list[list[Num]] = Field(default_factory=list, description="External formats: goal view points")


class EpisodeSet(Model):
    format: Literal["contextnav-sim-episodes"] = FORMAT
    version: int = VERSION
    split: str
    seed: int | None = None
    generator: dict[str, float | int | str] = Field(default_factory=dict)
    episodes: list[Episode]


class EpisodeFileError(ValueError):
    """An episode file that cannot be read (reason in the text, one line)."""


def _round(v: float, nd: int = 4) -> float:
    return float(round(float(v), nd))


def generate(split: str, n: int, seed: int = 0, per_scene: int = 2, max_scenes: int | None = None,
             n_rooms: int | None = None) -> EpisodeSet:
    """``n`` episodes of ``split``, deterministic for ``seed``; no rendering involved.

    Scenes are drawn as seeds ``seed * 100_000 + k``; each gives up to ``per_scene`` episodes with
    distinct targets.
    """
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; known: {', '.join(SPLITS)}")
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if per_scene < 1:
        raise ValueError("per_scene must be >= 1")
    spec = SPLITS[split]
    eps: list[Episode] = []
    k = 0
    limit = max_scenes if max_scenes is not None else 50 * max(n, 1) + 50
    while len(eps) < n and k < limit:
        scene_seed = int(seed) * 100_000 + k
        k += 1
        rng = np.random.default_rng([int(seed), list(SPLITS).index(split), k])
        scene = build_scene(scene_seed, n_rooms)
        for ep in _episodes_in_scene(scene, spec, rng, min(per_scene, n - len(eps)), len(eps)):
            eps.append(ep)
    if len(eps) < n:
        raise ValueError(f"could only generate {len(eps)} of {n} episodes for {split} in {limit} scenes")
    return EpisodeSet(split=split, seed=int(seed), episodes=eps,
                      generator={"per_scene": per_scene, "n_rooms": n_rooms or 0, "view_radius_m": scene.view_radius_m
                                 if eps else 0.0})


def _episodes_in_scene(scene: Scene, spec: SplitSpec, rng: np.random.Generator, want: int,
                       offset: int) -> list[Episode]:
    counts: dict[str, int] = {}
    for o in scene.objects:
        counts[o.category] = counts.get(o.category, 0) + 1
    cands = [o for o in scene.objects if o.category in spec.targets and counts[o.category] - 1 >= spec.min_distractors]
    order = [cands[int(i)] for i in rng.permutation(len(cands))]
    out: list[Episode] = []
    used_cats: set[str] = set()
    for target in order:
        if len(out) >= want:
            break
        if target.category in used_cats:
            continue
        field = scene.distance_field(target.id)
        reach = np.isfinite(field) & scene.navigable
        if not reach.any():
            continue
        facts = describe(scene, target, rng, synonyms=spec.synonyms, separate=spec.separate)
        if facts is None:
            continue
        starts = np.argwhere(reach & (field >= MIN_START_GEODESIC_M))
        if len(starts) == 0:
            continue
        i, j = starts[int(rng.integers(len(starts)))]
        x, y = scene.grid.to_world(int(i), int(j))
        yaw = float(rng.uniform(-math.pi, math.pi))
        objs = scene.by_id
        distractors = [o.id for o in scene.objects if o.category == target.category and o.id != target.id]
        truth = CaptionTruth(
            target_color=target.color_name, target_shape=target.shape, stated_color=facts.color,
            stated_shape=facts.shape, room=facts.room,
            context=[ContextTruth(instance_id=i_, category=objs[i_].category, name=nm, color=objs[i_].color_name)
                     for i_, nm in facts.context],
            relations=[RelationTruth(ref=objs[s.ref_id].category, tgt=objs[s.tgt_id].category, ref_id=s.ref_id,
                                     tgt_id=s.tgt_id, rtype=RelationType(s.rtype), phrase=s.phrase)
                       for s in facts.relations],
            viewpoint_xy=[_round(facts.viewpoint_xy[0]), _round(facts.viewpoint_xy[1])],
            anchor_xy=[_round(facts.anchor_xy[0]), _round(facts.anchor_xy[1])])
        idx = offset + len(out)
        out.append(Episode(
            episode_id=f"{spec.name}-{idx:05d}", split=spec.name, scene_id=f"procgen-{scene.seed}",
            scene_seed=scene.seed, start=StartPose(x_m=_round(float(x)), y_m=_round(float(y)), yaw_rad=_round(yaw)),
            object_instance_id=target.id, target_category=target.category, target_name=facts.target_name,
            distractor_ids=distractors, instruction=facts.text, intrinsic_text=facts.intrinsic_text,
            extrinsic_text=facts.extrinsic_text, truth=truth, success_radius_m=spec.success_radius_m,
            max_steps=spec.max_steps, geodesic_start_m=_round(float(field[int(i), int(j)]))))
        used_cats.add(target.category)
    return out


# --------------------------------------------------------------------------------------------------
# Files


def dumps(es: EpisodeSet) -> bytes:
    """Deterministic gzip bytes of an episode set (no timestamp in the gzip header)."""
    raw = json.dumps(es.model_dump(mode="json"), separators=(",", ":"), ensure_ascii=False).encode()
    return gzip.compress(raw, compresslevel=6, mtime=0)


def save(es: EpisodeSet, path: str | Path) -> None:
    p = Path(path)
    if p.parent and not p.parent.exists():
        raise EpisodeFileError(f"{p.parent}: directory does not exist")
    data = dumps(es) if str(p).endswith(".gz") else json.dumps(es.model_dump(mode="json"), indent=1).encode()
    p.write_bytes(data)


def read_json(path: str | Path) -> object:
    """Parse a ``.json`` or ``.json.gz`` file; :class:`EpisodeFileError` on any failure."""
    p = Path(path)
    if not p.is_file():
        raise EpisodeFileError(f"{p}: no such file")
    try:
        raw = p.read_bytes()
        if raw[:2] == b"\x1f\x8b":
            raw = gzip.decompress(raw)
        return json.loads(raw.decode("utf-8"))
    except (OSError, EOFError, gzip.BadGzipFile, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise EpisodeFileError(f"{p}: not a readable JSON(.gz) file ({type(exc).__name__}: {exc})") from None


def from_data(data: object, where: str = "episodes") -> EpisodeSet:
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise EpisodeFileError(f"{where}: not a {FORMAT} file")
    try:
        return EpisodeSet.model_validate(data)
    except ValidationError as exc:
        e = exc.errors()[0]
        loc = ".".join(str(x) for x in e.get("loc", ()))
        raise EpisodeFileError(f"{where}: invalid at {loc or '<root>'}: {e.get('msg')}") from None
