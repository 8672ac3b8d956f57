"""Scoring parsed goals against hand-labelled expectations (relation F1, context F1, colour accuracy).

Expectation rows (JSONL): ``{"id", "target", "text" | "intrinsic_text"/"extrinsic_text", "color", "shape",
"context": [canonical labels other than the target], "relations": [[ref, tgt, rtype], ...]}``, and
optionally ``"form"`` (a tag naming the kind of description, for per-form tables), ``"parts"``
(``[[part, atype, value], ...]``), ``"negated_relations"`` (``[[ref, tgt, rtype], ...]``) and
``"negated_attributes"`` (``[[atype, value], ...]``).

- relation F1: micro over all rows; ``near`` is symmetric, so its pair is compared unordered;
- context F1: micro over canonical context labels, the target's own group left out;
- colour / shape accuracy: the fraction of rows whose value matches (``None`` must match ``None``),
  after light normalisation (grey == gray, case, hyphens);
- part F1 and negation F1 (negated relations and negated attributes together): micro, over the rows
  that carry those keys only (older sets are not labelled for them, so they are not counted as misses);
- rows without a relation: rows that expect a relation (stated or negated) and got none at all.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from services.common.messages import ParsedGoal


def load_rows(path: str | Path) -> list[dict]:
    rows = []
    for n, line in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), 1):
        if line.strip():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError as exc:
                raise ValueError(f"{path}:{n}: invalid JSON ({exc.msg})") from None
    return rows


def _triple(ref: str, tgt: str, rtype: str) -> tuple[str, str, str]:
    if rtype == "near":
        a, b = sorted((ref, tgt))
        return (a, b, "near")
    return (ref, tgt, rtype)


def _attr(v: str | None) -> str | None:
    if v is None:
        return None
    v = v.lower().replace("grey", "gray").replace("colour", "color").replace("-", " ")
    return " ".join(v.split()) or None


@dataclass
class Tally:
    """True/false positives and false negatives of one set-valued field, micro-averaged over rows."""

    tp: int = 0
    fp: int = 0
    fn: int = 0
    rows: int = 0  # rows labelled for this field

    @property
    def f1(self) -> float:
        return 1.0 if self.tp + self.fp + self.fn == 0 else 2 * self.tp / (2 * self.tp + self.fp + self.fn)

    def add(self, name: str, expected: set, got: set, diff: dict) -> None:
        """Count one row; a difference goes into ``diff`` under ``{name}_missing`` / ``{name}_extra``."""
        self.rows += 1
        self.tp += len(expected & got)
        self.fp += len(got - expected)
        self.fn += len(expected - got)
        if expected != got:
            diff[f"{name}_missing"] = sorted(expected - got, key=str)
            diff[f"{name}_extra"] = sorted(got - expected, key=str)


@dataclass
class Score:
    rel_tp: int = 0
    rel_fp: int = 0
    rel_fn: int = 0
    ctx_tp: int = 0
    ctx_fp: int = 0
    ctx_fn: int = 0
    color_ok: int = 0
    shape_ok: int = 0
    parts: Tally = field(default_factory=lambda: Tally())
    negations: Tally = field(default_factory=lambda: Tally())
    no_relation_rows: int = 0
    rows: int = 0
    errors: list[dict] = field(default_factory=list)

    @staticmethod
    def _f1(tp: int, fp: int, fn: int) -> float:
        return Tally(tp, fp, fn).f1

    @property
    def relation_f1(self) -> float:
        return self._f1(self.rel_tp, self.rel_fp, self.rel_fn)

    @property
    def context_f1(self) -> float:
        return self._f1(self.ctx_tp, self.ctx_fp, self.ctx_fn)

    @property
    def color_accuracy(self) -> float:
        return self.color_ok / self.rows if self.rows else 1.0

    @property
    def shape_accuracy(self) -> float:
        return self.shape_ok / self.rows if self.rows else 1.0

    def summary(self) -> dict[str, float | int | None]:
        """Rounded scores; part / negation F1 are None for a set that is not labelled for them."""
        return {"rows": self.rows, "relation_f1": round(self.relation_f1, 4),
                "context_f1": round(self.context_f1, 4), "color_accuracy": round(self.color_accuracy, 4),
                "shape_accuracy": round(self.shape_accuracy, 4), "part_f1": _rounded(self.parts),
                "negation_f1": _rounded(self.negations), "rows_without_relation": self.no_relation_rows}


def _rounded(t: Tally) -> float | None:
    return round(t.f1, 4) if t.rows else None


def _parts(items: Iterable) -> set[tuple[str | None, ...]]:
    return {(_attr(p), a, _attr(v)) for p, a, v in items}


def _negations(rels: Iterable, attrs: Iterable) -> set[tuple[str | None, ...]]:
    return {("rel", *_triple(*r)) for r in rels} | {("attr", a, _attr(v)) for a, v in attrs}




def score(pairs: Iterable[tuple[dict, ParsedGoal]]) -> Score:
    """Score (expected row, parsed goal) pairs; ``errors`` lists each row's differences."""
    s = Score()
    for row, got in pairs:
        s.rows += 1
        target = row["target"]
        exp_rel = {_triple(*r) for r in row.get("relations", [])}
        got_rel = {_triple(r.ref, r.tgt, r.rtype.value) for r in got.relations}
        exp_ctx = set(row.get("context", [])) - {target}
        got_ctx = set(got.context) - {target}
        s.rel_tp += len(exp_rel & got_rel)
        s.rel_fp += len(got_rel - exp_rel)
        s.rel_fn += len(exp_rel - got_rel)
        s.ctx_tp += len(exp_ctx & got_ctx)
        s.ctx_fp += len(got_ctx - exp_ctx)
        s.ctx_fn += len(exp_ctx - got_ctx)
        color_ok = _attr(row.get("color")) == _attr(got.intrinsic.color)
        shape_ok = _attr(row.get("shape")) == _attr(got.intrinsic.shape)
        s.color_ok += color_ok
        s.shape_ok += shape_ok
        diff = {}
        if exp_rel != got_rel:
            diff["relations_missing"] = sorted(exp_rel - got_rel)
            diff["relations_extra"] = sorted(got_rel - exp_rel)
        if exp_ctx != got_ctx:
            diff["context_missing"] = sorted(exp_ctx - got_ctx)
            diff["context_extra"] = sorted(got_ctx - exp_ctx)
        if not color_ok:
            diff["color"] = (row.get("color"), got.intrinsic.color)
        if not shape_ok:
            diff["shape"] = (row.get("shape"), got.intrinsic.shape)
        if "parts" in row:
            s.parts.add("parts", _parts(row["parts"]),
                        _parts((p.part, p.atype.value, p.value) for p in got.part_attributes), diff)
        if "negated_relations" in row or "negated_attributes" in row:
            s.negations.add("negations",
                            _negations(row.get("negated_relations", []), row.get("negated_attributes", [])),
                            _negations(((r.ref, r.tgt, r.rtype.value) for r in got.negated_relations),
                                       ((a.atype.value, a.value) for a in got.negated_attributes)), diff)
        expects_relation = bool(row.get("relations") or row.get("negated_relations"))
        if expects_relation and not got.relations and not got.negated_relations:
            s.no_relation_rows += 1
            diff["no_relation"] = True
        if diff:
            s.errors.append({"id": row.get("id"), **diff})
    return s


def score_by_form(pairs: Iterable[tuple[dict, ParsedGoal]]) -> dict[str, Score]:
    """:func:`score` per ``form`` tag (rows without one are grouped under ``"untagged"``)."""
    groups: dict[str, list[tuple[dict, ParsedGoal]]] = {}
    for row, got in pairs:
        groups.setdefault(row.get("form") or "untagged", []).append((row, got))
    return {form: score(items) for form, items in sorted(groups.items())}
