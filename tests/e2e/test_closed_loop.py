"""The whole stack as separate processes over Zenoh: seeded simulator episodes, lock-step, scored.

Starts the router and the five services with the launcher (fresh loopback ports), then drives
``bench.closed_loop`` (what ``contextnav run`` uses): coin-seen episode 3 of seed 0 (a lamp, found from
the start room in about 60 steps) is an easy one that the full pipeline must solve; the result has to be published by
the simulator, stored in the results file, and answerable from the simulator's and the planner's HTTP APIs.
A second call resumes without re-running the stored episode.
"""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest

from bench.closed_loop import Endpoints, read_results, run
from contextnav.launcher import Launcher, free_port_offset, stack_ports

pytestmark = [pytest.mark.timeout(420), pytest.mark.slow]
EASY = "coin-seen-00003"


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    zport, ports = stack_ports(free_port_offset())
    run_dir = tmp_path_factory.mktemp("stack")
    env = {"CNAV_SIM_SPLIT": "coin-seen", "CNAV_SIM_N": "4", "CNAV_SIM_SEED": "0",
           "CNAV_SIM_RELIABLE_FRAMES": "true", "CNAV_PLANNER_VIEWER": "false"}
    launcher = Launcher(run_dir, zport, ports, extra_env=env, health_timeout_s=180)
    launcher.up(progress=False)
    urls = launcher.stack.urls()
    try:
        yield Endpoints(urls["sim"], urls["planner"], launcher.stack.zenoh_endpoint), run_dir
    finally:
        launcher.down()


def test_easy_episode_succeeds_through_all_services(stack, tmp_path: Path) -> None:
    ep, run_dir = stack
    out = tmp_path / "results.jsonl"
    summary = run("coin-seen", 1, 0, "contextnav", [], out, ep, log=lambda s: None, step_budget_s=1.0,
                  only=[EASY])
    rows = read_results(out)
    assert len(rows) == 1 and summary["episodes"] == 1, (summary, _logs(run_dir))
    row = rows[0]
    assert row["episode_id"] == EASY
    assert row["success"] is True and row["outcome"] == "success", (row, _logs(run_dir))
    assert 0 < row["spl"] <= 1 and row["steps"] < 500
    assert row["planner_state"] in ("succeeded", "stopped")
    # Published and stored: the simulator answers for it, and the planner's record carries it.
    res = httpx.get(f"{ep.sim_url}/episodes/{EASY}/result", params={"robot": "r0"}, timeout=10)
    assert res.status_code == 200 and res.json()["success"] is True
    goal = httpx.get(f"{ep.planner_url}/goals/{row['goal_id']}", timeout=10).json()
    assert goal["result"] is not None and goal["result"]["episode_id"] == EASY
    # Resuming: the stored episode is not run again.
    again = run("coin-seen", 1, 0, "contextnav", [], out, ep, log=lambda s: None, only=[EASY])
    assert len(read_results(out)) == 1 and again["sr"] == 1.0


def _logs(run_dir: Path) -> str:
    tails = []
    for f in sorted((Path(run_dir) / "logs").glob("*.log")):
        lines = f.read_text(errors="replace").splitlines()[-5:]
        tails.append(f"--- {f.name}\n" + "\n".join(lines))
    return "\n".join(tails)
