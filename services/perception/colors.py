"""Colour names of masked pixels in CIELAB, and an attribute score 0..15 from them.

Pixels are converted to CIELAB (OpenCV, D65) after a white-patch exposure correction of the frame, and
each is named by its nearest reference colour with lightness down-weighted (shading changes L* far more
than hue). The asked colour's share of the mask decides Yes/No; colour pairs that shading alone can
turn into each other (white/gray, orange/brown, ...) answer Unknown instead of No. A mask that is too
small, too dark or cut by the image border answers Unknown.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import cv2
import numpy as np

from services.perception.masks import bbox_of_mask, border_fraction

# Reference sRGB of the basic colour terms (Berlin-Kay set plus beige).
REFERENCE_RGB: dict[str, tuple[int, int, int]] = {
    "white": (242, 242, 240), "gray": (128, 128, 128), "black": (22, 22, 22),
    "red": (190, 30, 35), "orange": (235, 125, 30), "yellow": (235, 205, 45), "green": (50, 140, 60),
    "blue": (40, 80, 190), "purple": (115, 55, 145), "pink": (235, 140, 175), "brown": (115, 70, 40),
    "beige": (215, 195, 155),
}
# Words that name one of the reference colours.
ALIASES: dict[str, str] = {
    "grey": "gray", "silver": "gray", "charcoal": "gray", "ivory": "white", "cream": "beige", "tan": "beige",
    "khaki": "beige", "navy": "blue", "teal": "blue", "turquoise": "blue", "cyan": "blue", "maroon": "red",
    "crimson": "red", "burgundy": "red", "violet": "purple", "lavender": "purple", "magenta": "pink",
    "gold": "yellow", "golden": "yellow", "olive": "green", "lime": "green", "wooden": "brown",
    "chocolate": "brown", "walnut": "brown",
}
# Pairs that illumination alone can turn into each other: never answer No between them.
NEIGHBOURS: frozenset[frozenset[str]] = frozenset(frozenset(p) for p in [
    ("white", "gray"), ("gray", "black"), ("white", "beige"), ("beige", "yellow"), ("beige", "brown"),
    ("orange", "brown"), ("orange", "yellow"), ("red", "pink"), ("red", "brown"), ("pink", "purple"),
    ("blue", "purple"), ("beige", "gray"), ("orange", "red"),
])
L_WEIGHT = 0.5  # L* counts half in the naming distance


def _lab(rgb: np.ndarray) -> np.ndarray:
    """(..., 3) uint8 sRGB -> (..., 3) float32 L* in [0, 100], a*, b*."""
    f = np.asarray(rgb, dtype=np.float32).reshape(-1, 1, 3) / 255.0
    return cv2.cvtColor(f, cv2.COLOR_RGB2LAB).reshape(np.asarray(rgb).shape[:-1] + (3,))


_NAMES = list(REFERENCE_RGB)
COLOUR_NAMES: tuple[str, ...] = tuple(_NAMES)
_REF_LAB = _lab(np.array([REFERENCE_RGB[n] for n in _NAMES], dtype=np.uint8))


def canonical_colour(word: str | None) -> str | None:
    """The reference colour a word names ("grey" -> "gray"), or None."""
    if not word:
        return None
    w = word.strip().lower()
    return w if w in REFERENCE_RGB else ALIASES.get(w)


def colour_in_text(text: str) -> str | None:
    """The first colour word of a question ("Is the dresser white?" -> "white")."""
    for tok in "".join(ch if ch.isalpha() else " " for ch in text.lower()).split():
        c = canonical_colour(tok)
        if c:
            return c
    return None


def colours_in_text(text: str | None) -> list[str]:
    """Every colour word of a value or question, in order, once ("yellow and blue" -> [yellow, blue])."""
    out: list[str] = []
    for tok in "".join(ch if ch.isalpha() else " " for ch in (text or "").lower()).split():
        c = canonical_colour(tok)
        if c and c not in out:
            out.append(c)
    return out


def score_colours(stats: ColourStats, asked: list[str], limits: VisibilityLimits | None = None
                  ) -> tuple[int, list[str]]:
    """Score 0..15 of "the object is ``asked[0]`` and ``asked[1]`` ...": one colour is :func:`score_colour`;
    for several, Yes when each covers a visible share (>= 10 %) and together most (>= 60 %) of the
    object, No when none of them is there (< 5 % each), Unknown between. A two-coloured lamp is mostly
    its base: asking for its shade's colour alone would say No to the right lamp."""
    limits = limits or VisibilityLimits()
    first, warns = score_colour(stats, asked[0], limits)
    if len(asked) == 1 or warns and first == 6:       # one colour, or not judgeable at all
        return first, warns
    fs = [stats.fractions.get(c, 0.0) for c in asked]
    total = sum(fs)
    if min(fs) >= 0.10 and total >= 0.60:
        return min(15, 11 + int(round((total - 0.60) / 0.40 * 4))), []
    if max(fs) < 0.05:
        return 2, []
    return 5 + int(round(min(total, 0.6) / 0.6 * 5)), [
        f"colours unclear: {', '.join(f'{c} {f:.0%}' for c, f in zip(asked, fs))}"]


def exposure_gain(rgb: np.ndarray, percentile: float = 99.0, max_gain: float = 1.6) -> float:
    """White-patch gain that brings the frame's bright end to white, bounded to [1, max_gain]."""
    sub = np.asarray(rgb)[::4, ::4]
    # Channel maxima by two elementwise maxima: the same values as max(axis=1), which reduces each
    # 3-element row on its own and costs about ten times as much.
    peak = np.maximum(np.maximum(sub[..., 0], sub[..., 1]), sub[..., 2]).ravel()
    hi = float(np.percentile(peak, percentile)) if peak.size else 255.0
    return float(np.clip(250.0 / max(hi, 1.0), 1.0, max_gain))


@dataclass
class ColourStats:
    fractions: dict[str, float]
    median_l: float
    area_px: int
    border: float
    surround_l: float = 100.0  # median L* just around the mask: is the region lit at all?
    warnings: list[str] = field(default_factory=list)

    @property
    def dominant(self) -> tuple[str, float]:
        name = max(self.fractions, key=self.fractions.get) if self.fractions else "none"
        return name, self.fractions.get(name, 0.0)


def colour_stats(rgb: np.ndarray, mask: np.ndarray, border_px: int = 2, max_pixels: int = 6000,
                 gain: float | None = None) -> ColourStats:
    """Shares of reference colour names among the masked pixels (a deterministic subsample)."""
    m = np.asarray(mask, dtype=bool)
    ys, xs = np.nonzero(m)
    area = int(ys.size)
    if area == 0:
        return ColourStats({}, 0.0, 0, 0.0)
    if area > max_pixels:
        idx = np.linspace(0, area - 1, max_pixels).astype(np.int64)
        ys, xs = ys[idx], xs[idx]
    g = exposure_gain(rgb) if gain is None else gain
    nearest, lightness = name_pixels(np.asarray(rgb)[ys, xs], g)
    counts = np.bincount(nearest, minlength=len(_NAMES)) / float(len(nearest))
    return ColourStats({n: float(c) for n, c in zip(_NAMES, counts) if c > 0}, float(np.median(lightness)), area,
                       border_fraction(m, border_px), _surround_l(rgb, m, g))


def name_pixels(pixels: np.ndarray, gain: float) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) uint8 sRGB pixels -> (index into :data:`COLOUR_NAMES` of each pixel's nearest reference
    colour, its L*), after the frame's exposure ``gain``."""
    px = np.clip(np.asarray(pixels).reshape(-1, 3).astype(np.float32) * gain, 0, 255).astype(np.uint8)
    if px.shape[0] == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.float32)
    lab = _lab(px[:, None, :])[:, 0, :]
    # Channel by channel on (N, K) arrays: the same float32 sums as an (N, K, 3) difference and einsum
    # (bit-equal distances, so the same names) at about a third of the cost.
    dl = (lab[:, 0:1] - _REF_LAB[None, :, 0]) * np.float32(L_WEIGHT)
    da = lab[:, 1:2] - _REF_LAB[None, :, 1]
    db = lab[:, 2:3] - _REF_LAB[None, :, 2]
    return np.argmin(dl * dl + da * da + db * db, axis=1), lab[:, 0]


def _surround_l(rgb: np.ndarray, mask: np.ndarray, gain: float, pad_px: int = 12) -> float:
    """Median L* of the pixels in a band around the mask's box (outside the mask)."""
    box = bbox_of_mask(mask)
    if box is None:
        return 0.0
    h, w = mask.shape
    x0, y0 = max(0, int(box[0]) - pad_px), max(0, int(box[1]) - pad_px)
    x1, y1 = min(w, int(box[2]) + pad_px), min(h, int(box[3]) + pad_px)
    ring = ~mask[y0:y1, x0:x1]
    px = np.asarray(rgb)[y0:y1, x0:x1][ring][::7]
    if px.size == 0:
        return 0.0
    px = np.clip(px.astype(np.float32) * gain, 0, 255).astype(np.uint8)
    return float(np.median(_lab(px[:, None, :])[:, 0, 0]))


@dataclass(frozen=True)
class VisibilityLimits:
    """When a pixel-based answer is Unknown. ``min_area_px`` is for a 640x480 image and scales with the
    image (:meth:`for_image`): a VLM sees the picture at its own input size, so what counts is the object's
    share of the view. ``border_fraction`` (a mask cut by the image border) makes shape Unknown, whose
    outline is then partly missing; a colour question is answered from the pixels that are visible
    unless ``border_colour`` asks for the stricter rule."""

    min_area_px: int = 300
    dark_l: float = 18.0
    border_fraction: float = 0.25
    border_colour: bool = False

    def for_image(self, height_px: int, width_px: int) -> "VisibilityLimits":
        scale = (height_px * width_px) / (640 * 480)
        return replace(self, min_area_px=max(20, int(round(self.min_area_px * scale))))


def score_colour(stats: ColourStats, asked: str, limits: VisibilityLimits = VisibilityLimits()) -> tuple[int, list[str]]:
    """Score 0..15 of "the object is ``asked``" from the colour shares; warnings say why Unknown."""
    colour = canonical_colour(asked)
    if colour is None:
        return 7, [f"colour {asked!r} is not a known colour name; answering Unknown"]
    if stats.area_px < limits.min_area_px:
        return 6, [f"mask of {stats.area_px} px is below {limits.min_area_px} px; answering Unknown"]
    if limits.border_colour and stats.border >= limits.border_fraction:
        return 6, [f"mask is cut by the image border ({stats.border:.0%} of its box); answering Unknown"]
    f_ask = stats.fractions.get(colour, 0.0)
    # A dark object in a lit surround is black by nature; dark with a dark surround is just poorly lit.
    if stats.median_l < limits.dark_l and stats.surround_l < 2.0 * limits.dark_l:
        return 6, [f"mask is dark (median L* {stats.median_l:.0f}); answering Unknown"]
    if f_ask >= 0.45:
        return min(15, 11 + int(round((f_ask - 0.45) / 0.55 * 4))), []
    dom, f_dom = max(((n, f) for n, f in stats.fractions.items() if n != colour), key=lambda t: t[1],
                     default=("none", 0.0))
    near = sum(f for n, f in stats.fractions.items() if frozenset((n, colour)) in NEIGHBOURS)
    if f_ask < 0.15 and f_dom >= 0.5 and frozenset((dom, colour)) not in NEIGHBOURS and near < 0.3:
        return max(0, 4 - int(round(f_ask / 0.15 * 4))), []
    return 5 + int(round(min(f_ask, 0.45) / 0.45 * 5)), [
        f"colour unclear: {colour} {f_ask:.0%}, {dom} {f_dom:.0%}"]


# --------------------------------------------------------------------------------------------------
# Shape from the mask outline (the sim backend's shape answers)

ROUND_WORDS = {"round", "circular", "oval", "cylindrical", "curved", "rounded"}
BOXY_WORDS = {"square", "rectangular", "rectangle", "boxy", "cubic", "straight"}


@dataclass(frozen=True)
class OutlineJudgement:
    """What a mask's outline says: clearly ``round`` (8+ hull corners and an ellipse's fill of its
    rotated box), clearly ``boxy`` (6 or fewer corners, box nearly full), or, when it cannot be judged
    (too small, cut by the border), the ``unknown`` (score, warnings) answer."""

    round: bool
    boxy: bool
    unknown: tuple[int, list[str]] | None = None


def judge_outline(mask: np.ndarray, limits: VisibilityLimits = VisibilityLimits(), border_px: int = 2
                  ) -> OutlineJudgement:
    """The outline judgement of one mask (the contour is traced once for either question)."""
    m = np.asarray(mask, dtype=np.uint8)
    area = int(m.sum())
    if area < limits.min_area_px:
        warning = f"mask of {area} px is below {limits.min_area_px} px; answering Unknown"
        return OutlineJudgement(False, False, (6, [warning]))
    if border_fraction(m, border_px) >= limits.border_fraction:
        return OutlineJudgement(False, False, (6, ["mask is cut by the image border; answering Unknown"]))
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    c = max(contours, key=cv2.contourArea)
    (_, _), (rw, rh), _ = cv2.minAreaRect(c)
    rect_fill = area / max(rw * rh, 1.0)
    hull = cv2.convexHull(c)
    approx = cv2.approxPolyDP(hull, 0.02 * cv2.arcLength(hull, True), True)
    corners = len(approx)
    return OutlineJudgement(corners >= 8 and 0.70 <= rect_fill <= 0.86, corners <= 6 and rect_fill >= 0.88)


def score_shape(mask: np.ndarray, asked: str, limits: VisibilityLimits = VisibilityLimits(),
                border_px: int = 2) -> tuple[int, list[str]]:
    """Score 0..15 of "the object is ``asked``" (round or boxy words) from the mask's outline."""
    word = (asked or "").strip().lower()
    kind = "round" if word in ROUND_WORDS else "boxy" if word in BOXY_WORDS else None
    if kind is None:
        return 7, [f"shape {asked!r} cannot be judged from an outline; answering Unknown"]
    j = judge_outline(mask, limits, border_px)
    if j.unknown is not None:
        return j.unknown
    if kind == "round":
        # A straight-sided outline is a box, or a cylinder seen from the side (a bin, a lamp base): it
        # cannot say No to "round", only fail to say Yes.
        return (12, []) if j.round else (6, ["straight-sided outline: a box or a cylinder seen from the "
                                             "side; answering Unknown"]) if j.boxy else \
            (7, ["outline neither clearly round nor boxy"])
    return (12, []) if j.boxy else (3, []) if j.round else (7, ["outline neither clearly round nor boxy"])
