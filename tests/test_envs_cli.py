"""`mrinav navigate` and `mrinav bench env` (small) from the command line."""

import json

from mrinav.cli import main


def test_navigate_writes_plot_gif_and_summary(tmp_path):
    out = tmp_path / "run"
    assert main(["navigate", "--scenario", "phantom", "--policy", "push", "--out", str(out), "--frames", "4",
                 "--no-progress"]) == 0
    s = json.loads((out / "summary.json").read_text())
    for key in ("success", "steps", "sim_time_s", "final_segment", "target_segment", "gradient"):
        assert key in s
    assert s["success"] is True and s["final_segment"] == s["target_segment"] == 2
    assert s["gradient"]["max_abs_T_per_m"][1] == 0.04 and s["feasibility"]["feasible"] is True
    assert (out / "episode.png").stat().st_size > 0 and (out / "episode.gif").read_bytes()[:3] == b"GIF"


def test_navigate_bad_scenario_is_a_one_line_error(tmp_path, capsys):
    assert main(["navigate", "--scenario", "aorta", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "scenario = 'aorta'" in err and "phantom" in err
    assert not (tmp_path / "x").exists()


def test_bench_env_json_shape(tmp_path):
    f = tmp_path / "b.json"
    assert main(["bench", "env", "--json", str(f), "--sizes", "4", "--repeats", "1", "--seconds", "0.02",
                 "--no-compare"]) == 0
    r = json.loads(f.read_text())
    assert r["single"]["steps_per_s"] > 0 and r["cartpole"]["steps_per_s"] > 0
    assert r["vector"][0]["num_envs"] == 4 and r["vector"][0]["steps_per_s"] > 0
