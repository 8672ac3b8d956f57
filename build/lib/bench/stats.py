"""Summaries and plain-text tables shared by the benchmarks (medians and p95, never means alone)."""

from __future__ import annotations

from typing import Any, Sequence

import numpy as np


def summarize(values: Sequence[float]) -> dict[str, float]:
    """``{"median", "p95", "mean", "n"}`` of a sample (NaN-free; empty -> zeros with n=0)."""
    arr = np.asarray([v for v in values if np.isfinite(v)], dtype=np.float64)
    if arr.size == 0:
        return {"median": 0.0, "p95": 0.0, "mean": 0.0, "n": 0}
    return {"median": float(np.median(arr)), "p95": float(np.percentile(arr, 95)), "mean": float(arr.mean()),
            "n": int(arr.size)}


def _fmt(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.3f}" if abs(v) < 100 else f"{v:.1f}"
    return str(v)


def table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A Markdown-compatible table, columns padded for terminals."""
    cells = [[_fmt(c) for c in r] for r in rows]
    widths = [max(len(h), *(len(r[i]) for r in cells)) if cells else len(h) for i, h in enumerate(headers)]
    line = lambda r: "| " + " | ".join(c.ljust(w) for c, w in zip(r, widths)) + " |"  # noqa: E731
    return "\n".join([line(headers), "|" + "|".join("-" * (w + 2) for w in widths) + "|", *map(line, cells)])
