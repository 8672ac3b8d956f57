"""``contextnav relations`` and ``contextnav bench verify`` as a user runs them (subprocesses)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(120)
ROOT = Path(__file__).resolve().parents[2]


def cli(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "contextnav.cli", *args], input=stdin, capture_output=True,
                          text=True, cwd=ROOT, timeout=100)


QUERY = {"relations": [["cabinet", "picture", "above"], ["bed", "cabinet", "left"]],
         "instances": {"cabinet": {"center": [1.0, 1.0], "z": 0.4}, "picture": {"center": [1.0, 1.05], "z": 1.6},
                       "bed": {"center": [2.5, 1.0], "z": 0.3}}}


def test_relations_json_file(tmp_path: Path) -> None:
    f = tmp_path / "q.json"
    f.write_text(json.dumps(QUERY))
    r = cli("relations", "--json", str(f))
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["accepted"] is True and len(out["viewpoint"]) == 2
    assert [p["rtype"] for p in out["per_relation"]] == ["above", "left"]


def test_relations_batch_and_errors(tmp_path: Path) -> None:
    impossible = {"relations": [["a", "b", "left"], ["a", "b", "right"]],
                  "instances": {"a": {"center": [0, 0]}, "b": {"center": [1, 0]}}}
    lines = "\n".join([json.dumps(QUERY), json.dumps(impossible), "{not json"]) + "\n"
    r = cli("relations", "--batch", stdin=lines)
    out = [json.loads(x) for x in r.stdout.strip().splitlines()]
    assert [o.get("accepted") for o in out[:2]] == [True, False] and "error" in out[2]
    assert r.returncode == 2 and "1 input line" in r.stderr and "Traceback" not in r.stderr
    r = cli("relations", "--json", str(tmp_path / "missing.json"))
    assert r.returncode == 2 and "cannot read" in r.stderr and "Traceback" not in r.stderr
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"relations": [["a", "b", "sideways"]], "instances": {}}))
    r = cli("relations", "--json", str(bad))
    assert r.returncode == 2 and "sideways" in r.stderr


def test_bench_verify_json() -> None:
    r = cli("bench", "verify", "--json", "--reps", "200")
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    assert out["relations"] == 3 and out["viewpoints"] == 384 and out["median_us"] > 0
    assert 0 < out["accepted_fraction"] < 1


def test_run_rejects_bad_arguments() -> None:
    r = cli("run", "--split", "coin-seen", "--n", "1", "--ablation", "no-such-thing", "--out", "/tmp/x.jsonl")
    assert r.returncode == 2 and "no-such-thing" in r.stderr and "Traceback" not in r.stderr
