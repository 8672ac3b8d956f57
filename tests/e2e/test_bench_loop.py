"""``contextnav bench loop`` through the whole stack at a tiny size: two robots, a short window.

Timings are whatever this machine gives; the test checks that every figure the command promises is
there and consistent (steps counted in the window for both robots, p95 not below p50, CPU per step for
every service and the step spans each service measures), and that bad arguments are refused."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.timeout(300)
ROOT = Path(__file__).parents[2]


def _loop(*args: str, timeout_s: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "contextnav.cli", "bench", "loop", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=timeout_s)


def test_bench_loop_two_robots() -> None:
    r = _loop("--robots", "2", "--width-px", "96", "--height-px", "72", "--duration-s", "14", "--warmup-s", "4",
              "--episodes", "3", "--max-steps", "25", "--json")
    assert r.returncode == 0, r.stderr[-2000:]
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert (out["robots"], out["width_px"], out["height_px"]) == (2, 96, 72)
    assert out["steps"] > 0 and out["steps_per_s"] > 0
    assert out["steps_per_s"] == pytest.approx(out["steps"] / out["window_s"], rel=0.02)
    assert out["steps_per_s_per_robot"] == pytest.approx(out["steps_per_s"] / 2, rel=0.02)
    assert set(out["steps_per_s_by_robot"]) == {"loop0", "loop1"}
    assert 0 < out["step_ms_p50"] <= out["step_ms_p95"]
    cpu = out["cpu_ms_per_step"]
    assert {"sim", "perception", "mapping", "planner", "router"} <= set(cpu)
    for svc, stage in [("sim", "step"), ("perception", "frames"), ("mapping", "frame"), ("mapping", "detections"),
                       ("planner", "decide")]:
        row = cpu[svc]
        assert row["process_cpu_ms"] > 0, svc
        assert 0 < row[f"{stage}_cpu_ms"] and row[f"{stage}_wall_ms"] > 0, (svc, stage)
        assert 0.5 < row[f"{stage}_per_step"] < 2.0, (svc, stage)    # about one span per step
    assert out["renderer"] in ("raster", "raycast")
    assert len(out["load_avg_start"]) == 3 and out["errors"] == []


@pytest.mark.parametrize("args, msg", [(["--robots", "0"], "--robots"), (["--warmup-s", "9", "--duration-s", "5"],
                                                                          "--warmup-s")])
def test_bench_loop_refuses_bad_arguments(args: list[str], msg: str) -> None:
    r = _loop(*args, timeout_s=60)
    assert r.returncode == 2
    assert msg in r.stderr and len(r.stderr.strip().splitlines()) == 1
