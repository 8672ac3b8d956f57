"""Paired comparison of two results files: Wilson intervals, exact McNemar, pairing by episode."""

from __future__ import annotations

import math

import pytest

from bench.compare import mcnemar_exact, paired, wilson_interval


def test_wilson_interval_known_values() -> None:
    lo, hi = wilson_interval(40, 60)                  # 0.667: Wilson bounds 0.5406, 0.7727
    assert lo == pytest.approx(0.5406, abs=1e-4) and hi == pytest.approx(0.7727, abs=1e-4)
    assert wilson_interval(0, 10)[0] == 0.0 and wilson_interval(10, 10)[1] == pytest.approx(1.0)
    assert wilson_interval(0, 0) == (0.0, 0.0)


def test_mcnemar_exact_is_the_binomial_tail() -> None:
    assert mcnemar_exact(0, 0) == 1.0
    assert mcnemar_exact(0, 7) == pytest.approx(2 / 2 ** 7)
    assert mcnemar_exact(1, 11) == pytest.approx(2 * (1 + 12) / 2 ** 12)
    assert mcnemar_exact(5, 5) == 1.0 and mcnemar_exact(3, 9) == mcnemar_exact(9, 3)


def test_rows_pair_by_split_and_episode_only() -> None:
    a = [{"split": "s", "episode_id": f"e{i}", "success": i < 5} for i in range(10)] + \
        [{"split": "t", "episode_id": "x", "success": True}]
    b = [{"split": "s", "episode_id": f"e{i}", "success": i < 7, "cause": None if i < 7 else "never-in-view"}
         for i in range(1, 10)]                        # e0 missing on this side
    r = paired(a, b)
    assert set(r) == {"s"}                            # split t has no partner
    s = r["s"]
    assert s["episodes"] == 9 and s["only_a"] == 0 and s["only_b"] == 2
    assert math.isclose(s["sr_a"], 4 / 9) and math.isclose(s["sr_b"], 6 / 9)
    assert s["causes_b"] == {"never-in-view": 3} and s["causes_a"] == {"unattributed": 5}
