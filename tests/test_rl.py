"""RL: smoke training (PPO, SAC), save → load → act, shipped policies, rl:PATH in the
benchmark, hyperparameter records, seeds, mismatch conditions and bolus trains in the benchmark."""

import json

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import mrinav  # noqa: F401
from mrinav.bench import controllers as bc
from mrinav.cli import main
from mrinav.config import ConfigError
from mrinav.envs.navigate import NavigateEnv
from mrinav.rl import hyperparams as hpm
from mrinav.rl.evaluate import evaluate, training_seed
from mrinav.rl.policy import Policy, shipped_policies

SMOKE = """
n_envs = 4
eval_freq = 1024
eval_episodes = 4
final_eval_episodes = 4
[ppo]
n_steps = 128
batch_size = 256
n_epochs = 2
[sac]
learning_starts = 256
batch_size = 64
gradient_steps = 1
net_arch = [32, 32]
"""


def _observations(scenario, n=16):
    env = NavigateEnv(scenario)
    rng = np.random.default_rng(0)
    out = []
    for s in range(4):
        o, _ = env.reset(seed=20_000 + s)
        out.append(o)
        for _ in range(n // 4 - 1):
            o = env.step(rng.uniform(-1, 1, env.action_space.shape).astype(np.float32))[0]
            out.append(o)
    return np.array(out)


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A PPO smoke training of 2048 steps on the phantom through the CLI."""
    d = tmp_path_factory.mktemp("rl")
    (d / "hp.toml").write_text(SMOKE)
    out = d / "ppo"
    rc = main(["train", "--algo", "ppo", "--task", "phantom", "--total-steps", "2048", "--seed", "1",
               "--out", str(out), "--hyperparams", str(d / "hp.toml"), "--no-progress"])
    assert rc == 0
    return out


def test_smoke_training_writes_everything(trained):
    for f in ("policy.zip", "policy.json", "best_policy.zip", "best_policy.json", "evaluations.json",
              "learning_curve.png", "summary.json", "hyperparams.toml"):
        assert (trained / f).exists(), f
    assert any((trained / "tb").rglob("events.out.tfevents*"))
    s = json.loads((trained / "summary.json").read_text())
    assert s["env_steps"] == 2048 and s["seeds"]["training_envs"] == [100, 103]
    assert s["seeds"]["validation"][0] == 9000 and s["seeds"]["heldout"][0] == 9500
    assert {"policy", "best_policy"} <= set(s["heldout"])
    assert 0 <= s["heldout"]["policy"]["success_ci"][0] <= s["heldout"]["policy"]["success_rate"] <= 1
    assert s["hyperparameters"]["n_envs"] == 4 and s["hyperparameters"]["n_steps"] == 128
    assert "--seed 1" in s["command"] and s["load_average"]["start"]
    recs = json.loads((trained / "evaluations.json").read_text())["records"]
    assert recs[0]["steps"] == 0 and recs[-1]["steps"] == 2048 and all("wall_s" in r for r in recs)
    meta = json.loads((trained / "policy.json").read_text())
    assert meta["obs_normalization"] is not None and len(meta["obs_normalization"]["mean"]) == meta["obs_size"]
    # the resolved hyperparameters reproduce the run's record
    hp, _ = hpm.resolve("ppo", "phantom", trained / "hyperparams.toml")
    assert hp.model_dump() == s["hyperparameters"]


def test_save_load_act_identical(trained):
    from stable_baselines3 import PPO

    from mrinav.rl.policy import normalize

    obs = _observations("phantom")
    a, b = Policy(trained / "policy.zip"), Policy(trained / "policy.zip")
    np.testing.assert_array_equal(a.act(obs), b.act(obs))
    # single observations act as the batch does (the benchmark feeds one at a time)
    np.testing.assert_allclose(np.array([a.act(o) for o in obs]), a.act(obs), rtol=0, atol=1e-6)
    # the loaded policy = the SB3 model on the normalised observation
    m = PPO.load(trained / "policy.zip", device="cpu")
    ref = m.predict(normalize(obs, a.meta["obs_normalization"]), deterministic=True)[0]
    np.testing.assert_array_equal(a.act(obs), ref)


def test_training_is_reproducible(trained, tmp_path):
    """The same command and seed give the same policy (what the shipped policies rely on)."""
    (tmp_path / "hp.toml").write_text(SMOKE)
    rc = main(["train", "--algo", "ppo", "--task", "phantom", "--total-steps", "2048", "--seed", "1",
               "--out", str(tmp_path / "again"), "--hyperparams", str(tmp_path / "hp.toml"), "--no-progress"])
    assert rc == 0
    obs = _observations("phantom")
    np.testing.assert_array_equal(Policy(tmp_path / "again" / "policy.zip").act(obs),
                                  Policy(trained / "policy.zip").act(obs))
    a = json.loads((tmp_path / "again" / "policy.json").read_text())["obs_normalization"]
    b = json.loads((trained / "policy.json").read_text())["obs_normalization"]
    assert a == b


def test_shipped_policies_load_and_act_identically():
    """Every shipped policy: ≤ 1 MB, its exact command and seed and a held-out result in its
    JSON, an observation size equal to its rung's environment on this code, and two loads
    acting identically (batch and single observations) on observations of that rung."""
    shipped = shipped_policies()
    assert {"ppo_bifurcation_heat", "ppo_tree_lookahead"} <= set(shipped)
    for name, path in shipped.items():
        assert path.stat().st_size <= 1_000_000, name
        meta = json.loads(path.with_suffix(".json").read_text())
        cmd = meta["training"]["command"]
        assert cmd.startswith("mrinav train") and f"--seed {meta['training']['seed']}" in cmd, name
        assert meta["heldout"]["n"] > 0 and 0 <= meta["heldout"]["successes"] <= meta["heldout"]["n"], name
        env = NavigateEnv(meta["scenario"])
        assert env.observation_space.shape == (meta["obs_size"],), name
        assert env.action_space.shape == (meta["action_dim"],), name
        obs = _observations(meta["scenario"])
        a, b = Policy(path), Policy(path)
        acts = a.act(obs)
        assert acts.shape == (len(obs), meta["action_dim"]) and np.all(np.isfinite(acts)), name
        np.testing.assert_array_equal(acts, b.act(obs))
        np.testing.assert_array_equal(a.act(obs[3]), b.act(obs[3]))
        np.testing.assert_allclose(a.act(obs[3]), acts[3], atol=1e-6)


def test_smoke_training_sac(tmp_path):
    (tmp_path / "hp.toml").write_text(SMOKE)
    from mrinav.rl.train import train

    s = train("sac", "phantom", 1024, 0, tmp_path / "sac", hyperparams=tmp_path / "hp.toml", progress=False)
    assert s["env_steps"] == 1024 and s["algo"] == "sac"
    obs = _observations("phantom", 8)
    a, b = Policy(tmp_path / "sac" / "policy.zip"), Policy(tmp_path / "sac" / "policy.zip")
    np.testing.assert_array_equal(a.act(obs), b.act(obs))
    assert np.all(np.abs(a.act(obs)) <= 1.0)


def test_rl_controller_in_the_benchmark(trained, tmp_path):
    out = tmp_path / "b.json"
    rc = main(["bench", "controllers", "--json", str(out), "--scenarios", "phantom", "artery_clinical",
               "--controllers", "push", f"rl:{trained}", "--episodes", "2", "--seed", "3", "--no-progress",
               "--no-plots"])
    assert rc == 0
    data = json.loads(out.read_text())
    rows = {(r["scenario"], r["controller"]): r for r in data["results"]}
    assert ("phantom", f"rl:{trained}") in rows and rows[("phantom", f"rl:{trained}")]["episodes"] == 2
    # a policy trained on the phantom does not act in another task: skipped, not run
    assert ("artery_clinical", f"rl:{trained}") not in rows
    assert data["skipped"] == [{"scenario": "artery_clinical", "controller": f"rl:{trained}",
                                "reason": data["skipped"][0]["reason"]}]
    assert "rl:ppo" in out.with_suffix(".md").read_text()
    seeds = [e["seed"] for e in data["episodes"] if e["controller"] == f"rl:{trained}"]
    assert seeds == [10_003, 10_004]


def test_rl_controller_acts_on_the_observation_only(trained):
    """``act`` gets the read-only observation; equal to the policy's action on it."""
    from mrinav.controllers import make_controller

    ctrl = make_controller(f"rl:{trained}/policy.zip", "phantom")
    pol = Policy(trained / "policy.zip")
    env = NavigateEnv("phantom")
    obs, _ = env.reset(seed=10_000)
    ctrl.reset(10_000)
    for _ in range(30):
        view = obs.copy()
        view.flags.writeable = False
        a = ctrl.act(view)
        np.testing.assert_array_equal(a, np.clip(pol.act(obs), -1, 1))
        obs, _, term, _, _ = env.step(a)
        if term:
            break


def test_batched_evaluation_equals_the_benchmark(trained):
    """evaluate(): sub-environment i seeded s_i = the benchmark's episode from s_i."""
    pol = Policy(trained / "policy.zip")
    seeds = [10_000, 10_001, 10_002]
    res = evaluate(pol.act, "phantom", seeds)
    for e in res["episodes"]:
        r = bc.run_episode("phantom", f"rl:{trained}/policy.zip", e["seed"])
        assert r["success"] == e["success"] and r["steps"] == e["length"]
        assert r["return"] == pytest.approx(e["return"], rel=1e-5, abs=1e-6)


def test_bad_rl_paths_and_unknown_prefixes(tmp_path, capsys):
    out = tmp_path / "x.json"
    assert main(["bench", "controllers", "--json", str(out), "--controllers", "rl:/no/such/policy"]) == 2
    assert "no such policy" in capsys.readouterr().err
    assert main(["bench", "controllers", "--json", str(out), "--controllers", "xx:foo"]) == 2
    assert "prefix" in capsys.readouterr().err
    assert not out.exists()


def test_hyperparameter_records_and_files(tmp_path):
    hp, src = hpm.resolve("ppo", "mrinav/Navigate-bifurcation_heat-v0")
    d = hpm.defaults("ppo", "bifurcation_heat")
    assert hp.train_length == d["train_length"] == 16 and hp.eval_boluses == 16
    assert "bifurcation_heat" in src[0]
    f = tmp_path / "h.toml"
    f.write_text("n_envs = 8\ngamma = 0.98\n[ppo]\nn_steps = 128\n[sac]\nbuffer_size = 10\n")
    hp, src = hpm.resolve("ppo", "tree_lookahead", f, n_envs=4)
    assert (hp.n_envs, hp.gamma, hp.n_steps) == (4, 0.98, 128) and len(src) == 3
    assert hpm.resolve("sac", "tree_lookahead", f)[0].buffer_size == 10
    f.write_text("n_step = 64\n")
    with pytest.raises(ConfigError, match="n_steps"):
        hpm.resolve("ppo", "phantom", f)
    with pytest.raises(ConfigError, match="allowed"):
        hpm.resolve("ppo", "nowhere")
    for algo in hpm.ALGOS:
        for name, default, doc in hpm.documented_fields(algo):
            assert doc, f"{algo}.{name} has no docstring"
        for tid in ("mrinav/Navigate-bifurcation_heat-v0", "mrinav/Navigate-tree_lookahead-v0"):
            hpm.resolve(algo, tid)           # every packaged default validates


def test_training_seeds_stay_below_the_validation_seeds():
    assert training_seed(0, 16) == 0 and training_seed(3, 16) == 300
    with pytest.raises(ConfigError):
        training_seed(90, 16)
    with pytest.raises(ConfigError):
        training_seed(0, 101)


def test_train_cli_errors(tmp_path, capsys):
    assert main(["train", "--algo", "ppo", "--task", "nowhere", "--out", str(tmp_path / "o")]) == 2
    assert "tree_lookahead" in capsys.readouterr().err
    assert main(["train", "--algo", "ppo", "--task", "phantom", "--seed", "-1", "--out", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o" / "summary.json").exists()


def test_mismatch_conditions_in_the_benchmark(tmp_path):
    rep, _ = bc.benchmark(["phantom"], ["zero", "push"], 3, 0, progress=False,
                          conditions=["radius+20", "latency+1"])
    assert rep["protocol"]["conditions"] == ["nominal", "radius+20", "latency+1"]
    cells = {(r["condition"], r["controller"]): r for r in rep["results"]}
    assert len(cells) == 6
    # paired: the same seeds under every condition; nominal = the plain benchmark
    for k in ("nominal", "radius+20", "latency+1"):
        assert sorted(e["seed"] for e in rep["episodes"] if e["condition"] == k and e["controller"] == "push") == \
            [10_000, 10_001, 10_002]
    plain, _ = bc.benchmark(["phantom"], ["zero", "push"], 3, 0, progress=False)
    strip = {"decision_ms_median", "decision_ms_p99", "decision_ms_max"}
    nominal = [{k: v for k, v in e.items() if k not in strip} for e in rep["episodes"] if e["condition"] == "nominal"]
    assert nominal == [{k: v for k, v in e.items() if k not in strip} for e in plain["episodes"]]
    # the robustness rows account for every paired episode
    for row in rep["robustness"]:
        assert row["paired"] == 3 and row["lost"] + row["gained"] <= 3
    table = bc.robustness_table(rep)
    assert "latency+1" in table and table.count("\n| phantom") == 2
    with pytest.raises(ConfigError, match="allowed"):
        bc.benchmark(["phantom"], ["zero"], 1, 0, progress=False, conditions=["gravity+1"])


def test_bolus_train_mode_in_the_benchmark():
    assert bc.boluses_for("bifurcation_heat") == bc.BOLUS_TRAIN and bc.boluses_for("tree_lookahead") == 1
    eps = bc.run_train("bifurcation_heat", "push", 10_000, 3)
    assert [e["bolus"] for e in eps] == [0, 1, 2] and {e["seed"] for e in eps} == {10_000}
    first = bc.run_episode("bifurcation_heat", "push", 10_000)
    strip = {"decision_ms_median", "decision_ms_p99", "decision_ms_max"}
    assert {k: v for k, v in first.items() if k not in strip} == {k: v for k, v in eps[0].items() if k not in strip}
    rep, _ = bc.benchmark(["bifurcation_heat"], ["push"], 1, 0, progress=False, boluses=2)
    cell = rep["results"][0]
    assert cell["episodes"] == 2 and cell["trains"] == 1 and cell["boluses"] == 2
    assert rep["scenarios"][0]["boluses"] == 2
    assert "1 trains × 2" in bc.markdown_table(rep)


def test_docs_hyperparameter_tables_match_the_records():
    """docs/rl.md's per-task defaults tables are the records' resolved defaults (regenerate
    with ``mrinav.rl.hyperparams.defaults_table`` when they change)."""
    from pathlib import Path

    doc = (Path(__file__).resolve().parent.parent / "docs" / "rl.md").read_text()
    for algo in hpm.ALGOS:
        missing = [line for line in hpm.defaults_table(algo).strip().splitlines() if line not in doc]
        assert not missing, (algo, missing[:3])


def test_v1_task_ids_train_on_the_v1_motion(tmp_path):
    """``--task mrinav/Navigate-<scenario>-v1`` trains on the v1 body motion with the task's
    (v0 id's) hyperparameter table; a scenario without a v1 id is refused."""
    assert hpm.task_id_of("mrinav/Navigate-tree_lookahead-v1") == ("mrinav/Navigate-tree_lookahead-v1",
                                                                  "tree_lookahead")
    assert hpm.task_id_of("tree_lookahead") == ("mrinav/Navigate-tree_lookahead-v0", "tree_lookahead")
    assert hpm.physics_of("mrinav/Navigate-tree_lookahead-v1") == "v1"
    assert hpm.defaults("ppo", "mrinav/Navigate-tree_lookahead-v1") == hpm.defaults("ppo", "tree_lookahead")
    _, sources = hpm.resolve("ppo", "mrinav/Navigate-tree_lookahead-v1")
    assert '["mrinav/Navigate-tree_lookahead-v0"]' in sources[0]
    with pytest.raises(ConfigError, match="allowed"):
        hpm.task_id_of("mrinav/Navigate-swarm_injection-v1")
    (tmp_path / "hp.toml").write_text(SMOKE)
    out = tmp_path / "ppo_v1"
    rc = main(["train", "--algo", "ppo", "--task", "mrinav/Navigate-phantom-v1", "--total-steps", "512", "--seed", "1",
               "--out", str(out), "--hyperparams", str(tmp_path / "hp.toml"), "--no-progress"])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["task"] == "mrinav/Navigate-phantom-v1" and s["env_steps"] >= 512
    assert json.loads((out / "policy.json").read_text())["task"] == "mrinav/Navigate-phantom-v1"


def test_train_takes_a_fluid(tmp_path, capsys):
    """``mrinav train --fluid``: the training and evaluation environments run in that fluid
    (the scenario's), recorded in summary.json and the policies' metadata and repeated in the
    recorded command; a bad value is refused in one line naming --fluid and the range, before
    the output folder exists."""
    from mrinav import fluids

    (tmp_path / "hp.toml").write_text(SMOKE)
    out = tmp_path / "water"
    rc = main(["train", "--algo", "ppo", "--task", "phantom", "--total-steps", "512", "--seed", "1",
               "--out", str(out), "--hyperparams", str(tmp_path / "hp.toml"), "--no-progress",
               "--fluid", "water,temperature=37 degC"])
    assert rc == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["fluid"]["spec"] == {"name": "water", "temperature": "37 degC"}
    assert s["fluid"]["name"].startswith("water")
    assert s["fluid"]["viscosity_pa_s"] == pytest.approx(fluids.water_viscosity(310.15), rel=1e-12)
    assert s["fluid"]["viscosity_pa_s"] < 0.8e-3          # not the task's blood (3.5 mPa s)
    meta = json.loads((out / "policy.json").read_text())
    assert meta["training"]["fluid"] == s["fluid"]
    assert "--fluid" in s["command"]
    capsys.readouterr()
    bad = tmp_path / "bad"
    assert main(["train", "--algo", "ppo", "--task", "phantom", "--out", str(bad),
                 "--fluid", "water,temperature=500 K"]) == 2
    err = capsys.readouterr().err.strip()
    assert "--fluid" in err and "[273.15, 373.15]" in err and "\n" not in err
    assert not bad.exists()


def test_a_policy_acts_only_in_its_own_physics_and_fluid():
    """A shipped policy trained on a v0 task is not applicable to the v1 rung (nor in
    another carrier fluid) unless asked to transfer; the convergence study falls back to the
    v0 task's policy as a transfer, and prefers the v1 task's when one is shipped."""
    from mrinav.bench import convergence as cv
    from mrinav.controllers import make_controller
    from mrinav.controllers.base import NotApplicable
    from mrinav.envs.scenarios import make_scenario
    from mrinav.rl.policy import shipped_for

    assert shipped_for("mrinav/Navigate-tree_lookahead-v0") == "ppo_tree_lookahead"   # not the DR policy
    assert shipped_for("mrinav/Navigate-no_such_task-v0") is None
    v0, v1 = make_scenario("phantom"), make_scenario("phantom", physics="v1")
    assert make_controller("rl:ppo_phantom", v0).policy.task == "mrinav/Navigate-phantom-v0"
    with pytest.raises(NotApplicable, match="physics v1"):
        make_controller("rl:ppo_phantom", v1)
    moved = make_controller("rl:ppo_phantom", v1, any_physics=True)
    obs = _observations("phantom", 1)[0]
    np.testing.assert_array_equal(moved.command(obs), Policy("ppo_phantom").act(obs))
    with pytest.raises(NotApplicable, match="water"):
        make_controller("rl:ppo_phantom", make_scenario("phantom", fluid="water"))
    assert shipped_for("mrinav/Navigate-tree_lookahead-v1") == "ppo_tree_lookahead_v1"
    v1_tl = make_scenario("tree_lookahead", physics="v1")
    assert make_controller("rl:ppo_tree_lookahead_v1", v1_tl).policy.task == "mrinav/Navigate-tree_lookahead-v1"
    with pytest.raises(NotApplicable, match="physics v0"):
        make_controller("rl:ppo_tree_lookahead_v1", make_scenario("tree_lookahead"))
