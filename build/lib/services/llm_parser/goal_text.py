"""The parser's input: one caption (CoIN-Bench style) or separate intrinsic/extrinsic strings
(InstanceNav style), plus an optional target category.
"""

from __future__ import annotations

from dataclasses import dataclass

MAX_TEXT_CHARS = 2000


class GoalTextError(ValueError):
    """Bad input; ``field`` names the offending field."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field = field


def _clean(field: str, value: str | None) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str):
        raise GoalTextError(field, "must be a string")
    if "\x00" in value:
        raise GoalTextError(field, "contains a NUL character")
    v = " ".join(value.split())
    if not v:
        raise GoalTextError(field, "is empty or whitespace")
    if len(v) > MAX_TEXT_CHARS:
        raise GoalTextError(field, f"longer than {MAX_TEXT_CHARS} characters")
    return v


@dataclass(frozen=True)
class GoalText:
    """Validated parser input. ``caption`` is what the value map embeds; ``intrinsic`` is the text that
    attributes come from; ``extrinsic`` the text that context objects and relations come from."""

    caption: str
    intrinsic: str
    extrinsic: str
    target: str | None = None

    @classmethod
    def build(cls, text: str | None = None, target: str | None = None, intrinsic_text: str | None = None,
              extrinsic_text: str | None = None) -> GoalText:
        """Validate and assemble. With only ``text``, it serves as both parts (CoIN-Bench); with
        ``intrinsic_text``/``extrinsic_text`` those parts are used as given (InstanceNav)."""
        text = _clean("text", text)
        intr = _clean("intrinsic_text", intrinsic_text)
        extr = _clean("extrinsic_text", extrinsic_text)
        tgt = _clean("target", target)
        if tgt is not None:
            tgt = tgt.lower()
            if len(tgt) > 128:
                raise GoalTextError("target", "longer than 128 characters")
        if text is None and intr is None and extr is None:
            raise GoalTextError("text", "required (or intrinsic_text / extrinsic_text)")
        if text is None:
            parts = [p if p[-1] in ".!?;" else p + "." for p in (intr, extr) if p]
            caption = " ".join(parts)
            if len(caption) > MAX_TEXT_CHARS:
                raise GoalTextError("text", f"intrinsic + extrinsic longer than {MAX_TEXT_CHARS} characters")
        else:
            caption = text
        # A part that is not given separately comes from the full text (if any), else it is empty.
        return cls(caption=caption, intrinsic=intr if intr is not None else (text or ""),
                   extrinsic=extr if extr is not None else (text or ""), target=tgt)

    @property
    def split(self) -> bool:
        """True for InstanceNav-style input (separate intrinsic/extrinsic parts)."""
        return self.intrinsic != self.caption or self.extrinsic != self.caption
