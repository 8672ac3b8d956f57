"""``contextnav sim`` commands: outputs and one-line errors."""

from __future__ import annotations

import json

import cv2
import pytest

from contextnav.cli import main


def test_episodes_stats_render_view(tmp_path, capsys) -> None:
    out = tmp_path / "e.json.gz"
    assert main(["sim", "episodes", "--split", "coin-unseen", "--n", "3", "--seed", "2", "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["sim", "stats", str(out), "--json"]) == 0
    st = json.loads(capsys.readouterr().out)
    for k in ("episodes", "categories", "min_distractors", "unique_captions", "mean_caption_words",
              "relations_per_episode"):
        assert k in st
    assert st["episodes"] == 3 and st["min_distractors"] >= 2
    png = tmp_path / "plan.png"
    traj = tmp_path / "traj.json"
    traj.write_text("[[1.0, 1.0], [1.5, 1.2]]")
    assert main(["sim", "render", "--episodes", str(out), "--index", "1", "--out", str(png),
                 "--trajectory", str(traj)]) == 0
    img = cv2.imread(str(png))
    assert img is not None and img.shape[0] > 200 and img.shape[1] > 200
    view = tmp_path / "view.png"
    assert main(["sim", "view", "--episodes", str(out), "--index", "0", "--out", str(view)]) == 0
    assert cv2.imread(str(view)).shape == (480, 1920, 3)


@pytest.mark.parametrize("argv, needle", [
    (["sim", "episodes", "--split", "nope", "--n", "2", "--out", "{tmp}/x.json.gz"], "unknown split"),
    (["sim", "episodes", "--split", "coin-seen", "--n", "-3", "--out", "{tmp}/x.json.gz"], "--n must be"),
    (["sim", "episodes", "--split", "coin-seen", "--n", "1", "--out", "/no/such/dir/x.json.gz"], "does not exist"),
    (["sim", "stats", "{tmp}/corrupt.json.gz"], "not a readable"),
    (["sim", "stats", "{tmp}/wrong.json"], "not an episode file"),
    (["sim", "stats", "{tmp}/missing.json.gz"], "no such file"),
    (["sim", "render", "--episodes", "tests/fixtures/sim/coin_bench_small.json.gz", "--out", "{tmp}/p.png"],
     "Habitat scene"),
    (["sim", "render", "--episodes", "{tmp}/good.json.gz", "--index", "9", "--out", "{tmp}/p.png"], "--index"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, capsys, argv, needle) -> None:
    (tmp_path / "corrupt.json.gz").write_bytes(b"\x1f\x8b\x08garbage")
    (tmp_path / "wrong.json").write_text('{"episodes": 3}')
    main(["sim", "episodes", "--split", "coin-seen", "--n", "1", "--out", str(tmp_path / "good.json.gz")])
    capsys.readouterr()
    rc = main([a.replace("{tmp}", str(tmp_path)) for a in argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and needle in err and "\n" not in err and "Traceback" not in err
