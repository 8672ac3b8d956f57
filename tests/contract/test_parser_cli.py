"""`contextnav parse` (single caption and JSONL batch) and `contextnav bench parser`."""

from __future__ import annotations

import io
import json

import pytest

from contextnav.cli import main
from services.common.messages import ParsedGoal


def test_parse_one(capsys: pytest.CaptureFixture) -> None:
    assert main(["parse", "--target", "dresser", "the white dresser with a mirror on top, next to the bed"]) == 0
    g = ParsedGoal.model_validate_json(capsys.readouterr().out)
    assert g.target == "dresser" and len(g.relations) == 2


def test_parse_batch_keeps_order(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture) -> None:
    lines = [{"target": "sofa", "text": "a grey couch by the window"},
             {"target": "chair", "intrinsic_text": "The chair is red.", "extrinsic_text": "It is under the picture."},
             {"target": "lamp", "text": "a lamp on the nightstand"}]
    monkeypatch.setattr("sys.stdin", io.StringIO("\n".join(json.dumps(x) for x in lines) + "\n\n"))
    assert main(["parse", "--batch"]) == 0
    out = [ParsedGoal.model_validate_json(x) for x in capsys.readouterr().out.splitlines()]
    assert [g.target for g in out] == ["sofa", "chair", "lamp"]
    assert out[1].intrinsic.color == "red" and out[1].relations[0].rtype.value == "below"


@pytest.mark.parametrize("argv, stdin, msg", [
    (["parse", "   "], "", "text"),
    (["parse"], "", "TEXT"),
    (["parse", "--batch"], '{"text": 3}\n', "line 1: text"),
    (["parse", "--batch"], "not json\n", "line 1: invalid JSON"),
    (["parse", "--batch"], '{"text": "a sofa", "bogus": 1}\n', "unknown field"),
])
def test_parse_errors_are_one_line(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture,
                                   argv: list[str], stdin: str, msg: str) -> None:
    monkeypatch.setattr("sys.stdin", io.StringIO(stdin))
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert msg in err and "\n" not in err and "Traceback" not in err


def test_bench_parser_json(capsys: pytest.CaptureFixture) -> None:
    assert main(["bench", "parser", "--repeat", "1", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["backend"] == "rules" and out["captions"] >= 80 and out["parses"] == out["captions"]   # one pass
    # The rate counts the whole run (scoring included), so it cannot beat one parse per mean latency.
    assert 0 < out["captions_per_s"] <= 1000.0 / out["latency_ms"]["mean"] * 1.01, out
    assert out["scores"]["captions.jsonl"]["relation_f1"] >= 0.9
