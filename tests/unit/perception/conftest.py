"""Synthetic frames with simulator-style truth for the perception tests (no simulator needed).

A scene is a lit room (wall/floor background, id 0) with box- and ellipse-shaped objects of named
colours under a smooth left-to-right shading ramp, rendered into ``rgb`` and ``instance_ids`` exactly as
the simulator's channels look on the wire.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from services.common.messages import ActiveGoal, ParsedGoal, PlannerOptions, TruthObject

os.environ.setdefault("HF_HUB_OFFLINE", "1")

# sRGB albedos close to (not equal to) the simulator's palette.
ALBEDO = {"white": (232, 232, 228), "black": (28, 28, 30), "gray": (126, 126, 128), "brown": (112, 72, 44),
          "beige": (212, 194, 158), "red": (194, 42, 38), "blue": (42, 82, 188), "green": (48, 138, 62),
          "yellow": (226, 198, 44), "orange": (228, 118, 32), "pink": (228, 138, 168), "purple": (118, 62, 148)}


@dataclass
class Scene:
    rgb: np.ndarray
    ids: np.ndarray
    objects: list[TruthObject]


def make_scene(objs: list[tuple[str, str, tuple[int, int, int, int]]], h: int = 480, w: int = 640,
               shade: tuple[float, float] = (0.75, 1.0), round_ids: set[int] = frozenset(), seed: int = 0) -> Scene:
    """objs: (category, colour, (x0, y0, x1, y1)) painted in order (later ones occlude)."""
    rng = np.random.default_rng(seed)
    ramp = np.linspace(shade[0], shade[1], w, dtype=np.float32)[None, :, None]
    base = np.empty((h, w, 3), np.float32)
    base[: h // 2] = (205, 200, 192)
    base[h // 2:] = (150, 130, 110)
    ids = np.zeros((h, w), np.int32)
    objects = []
    for k, (cat, colour, (x0, y0, x1, y1)) in enumerate(objs, start=1):
        if k in round_ids:
            yy, xx = np.mgrid[0:h, 0:w]
            cx, cy, rx, ry = (x0 + x1) / 2, (y0 + y1) / 2, (x1 - x0) / 2, (y1 - y0) / 2
            sel = ((xx - cx) / rx) ** 2 + ((yy - cy) / ry) ** 2 <= 1.0
        else:
            sel = np.zeros((h, w), bool)
            sel[y0:y1, x0:x1] = True
        base[sel] = ALBEDO[colour]
        ids[sel] = k
        objects.append(TruthObject(instance_id=k, category=cat, color=colour,
                                   center_m=[float(k), 0.0, 0.5], size_m=[0.5, 0.5, 0.5]))
    rgb = np.clip(base * ramp + rng.normal(0, 2.0, base.shape), 0, 255).astype(np.uint8)
    visible = set(np.unique(ids).tolist())
    return Scene(rgb, ids, [o for o in objects if o.instance_id in visible])


def make_goal(target: str, context: list[str], caption: str, robot: str = "r0", episode: str = "ep0",
              mode: str = "contextnav", goal_id: str = "g0") -> ActiveGoal:
    parsed = ParsedGoal(target=target, caption=caption, context={c: [c] for c in context})
    return ActiveGoal(goal_id=goal_id, episode_id=episode, robot=robot, parsed=parsed,
                      options=PlannerOptions(mode=mode))


@pytest.fixture(scope="session")
def embedder():
    from services.perception.text_embedding import TextEmbedder

    e = TextEmbedder()
    e.load()
    return e


@pytest.fixture()
def sim_backend(embedder):
    from services.perception.backends.sim import SimBackend
    from services.perception.settings import Settings

    def build(**kw):
        return SimBackend(Settings(**kw), embedder=embedder)

    return build



# Test modules cannot import conftest under --import-mode=importlib; publish the helpers under a fixed
# module name instead (conftest is always imported before the tests of this folder are collected).
sys.modules.setdefault("perception_synth", sys.modules[__name__])
