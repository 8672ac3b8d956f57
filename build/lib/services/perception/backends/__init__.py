"""Perception backends behind one interface (:class:`base.PerceptionBackend`), chosen by
``CNAV_PERCEPTION_BACKEND``: ``sim`` (default, embedded) or ``models`` (transformers, GPU host)."""

from __future__ import annotations

from services.perception.backends.base import (
    AttributeAnswer,
    BackendError,
    Candidate,
    Confirmation,
    FrameInput,
    Perception,
    PerceptionBackend,
)
from services.perception.settings import Settings

__all__ = ["AttributeAnswer", "BackendError", "Candidate", "Confirmation", "FrameInput", "Perception",
           "PerceptionBackend", "make_backend"]


def make_backend(settings: Settings) -> PerceptionBackend:
    """The backend named by ``settings.backend`` (heavy imports happen here, not at import time)."""
    if settings.backend == "sim":
        from services.perception.backends.sim import SimBackend

        return SimBackend(settings)
    if settings.backend == "models":
        from services.perception.backends.models import ModelsBackend

        return ModelsBackend(settings)
    raise BackendError(f"unknown perception backend {settings.backend!r} (sim, models)")
