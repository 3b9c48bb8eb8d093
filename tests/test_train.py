"""train.py end to end for a tiny budget: every promised output, resume, determinism, bad input."""
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from crashseat_env.agents import train  # noqa: E402 - the script's code (python train.py runs its main)

#: Minutes of subprocesses, oracle solves or training: outside the inner loop (`pytest -m "not slow"`).
pytestmark = pytest.mark.slow

# select_by iarv: the default, validation, solves the oracle on 48 crashes first (tested with a cheap oracle below)
TINY = ["--total-timesteps", "2048", "--num-envs", "8", "--eval-every", "1024", "--checkpoint-every", "1024",
        "--final-eval-grid", "paper", "--select-by", "iarv"]


def test_train_writes_every_promised_output(tmp_path, capsys):
    rc = train.main(TINY + ["--out", str(tmp_path), "--name", "a"])
    assert rc == 0
    run = tmp_path / "a"
    # the ending: the summary first, the model it is and the targets; the per-scenario table in a file
    out = capsys.readouterr().out
    ending = out[out.index("final evaluation, paper grid (3 crashes): 'learned' is "):]
    assert str(run / "best_model.zip") in ending and "select_by iarv" in ending
    assert "mean oracle ratio <= 1.05: " in ending and "worst oracle ratio <= 1.15: " in ending
    assert f"per-scenario table: {run / 'evaluation.txt'}" in ending and "TensorBoard: tensorboard --logdir" in ending
    assert "stroke mm" not in out                   # no per-scenario table (its header) on the screen
    assert "   5F   paper" in (run / "evaluation.txt").read_text()
    for name in ("config.json", "checkpoint.zip", "checkpoint.obs_stats.json", "checkpoint.crashseat.json",
                 "final_model.zip", "final_model.obs_stats.json", "final_model.crashseat.json", "best_model.zip",
                 "best_model.obs_stats.json", "best_model.crashseat.json", "evaluation.json", "training.json",
                 "evaluation.txt"):
        assert (run / name).is_file(), name
    assert not list(run.rglob("*.pkl"))             # no pickles: the statistics are plain JSON
    manifest = json.loads((run / "best_model.crashseat.json").read_text())
    assert manifest["normalize_obs"] is True and manifest["obs_stats"] == "best_model.obs_stats.json"
    assert set(manifest["sha256"]) == {"best_model.zip", "best_model.obs_stats.json"}
    assert manifest["selection"] == json.loads((run / "best_model.json").read_text())
    assert any((run / "tb").rglob("events.out.tfevents.*"))
    assert (run / "plots" / "peak_over_iarv.png").is_file()
    ev = json.loads((run / "evaluation.json").read_text())
    policies = {r["policy"] for r in ev["results"]}
    assert {"learned", "passive", "skyhook-paper", "skyhook-tuned", "oracle"} <= policies
    assert json.loads((run / "config.json").read_text())["total_timesteps"] == 2048
    assert json.loads((run / "training.json").read_text())["num_timesteps"] >= 2048


def test_keep_checkpoints_keeps_every_checkpoint_loadable(tmp_path):
    from crashseat_env.agents import load_sb3_policy

    cfg = tmp_path / "c.toml"
    cfg.write_text("keep_checkpoints = true\n")
    assert train.main(TINY + ["--config", str(cfg), "--out", str(tmp_path), "--name", "k", "--no-final-eval"]) == 0
    kept = sorted(p.name for p in (tmp_path / "k" / "checkpoints").glob("step*.zip"))
    assert kept == ["step1024.zip", "step2048.zip"]
    policy = load_sb3_policy(tmp_path / "k" / "checkpoints" / "step1024.zip")
    assert policy.history_lags == (2, 5, 10, 20)


def test_same_seed_same_evaluation(tmp_path):
    for name in ("x", "y"):
        assert train.main(TINY + ["--out", str(tmp_path), "--name", name, "--eval-every", "100000"]) == 0
    a = json.loads((tmp_path / "x" / "evaluation.json").read_text())["results"]
    b = json.loads((tmp_path / "y" / "evaluation.json").read_text())["results"]
    learned = [(r["occupant"], r["peak_lumbar_N"]) for r in a if r["policy"] == "learned"]
    assert learned == [(r["occupant"], r["peak_lumbar_N"]) for r in b if r["policy"] == "learned"]


def _interrupt_at(steps: int, monkeypatch):
    """Make train.py's next run raise KeyboardInterrupt (Ctrl-C) once it reaches ``steps``; returns the
    original make_callbacks to restore."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Stop(BaseCallback):
        def _on_step(self):
            if self.model.num_timesteps >= steps:
                raise KeyboardInterrupt
            return True

    original = train.make_callbacks
    monkeypatch.setattr(train, "make_callbacks", lambda *a: original(*a) + [Stop()])
    return original


def test_interrupt_saves_checkpoint_and_resume_finishes_budget(tmp_path, monkeypatch):
    original = _interrupt_at(1024, monkeypatch)
    rc = train.main(["--total-timesteps", "4096", "--num-envs", "8", "--out", str(tmp_path), "--name", "r",
                     "--no-final-eval", "--select-by", "iarv"])
    assert rc == 130
    first = json.loads((tmp_path / "r" / "checkpoint.json").read_text())
    assert 1024 <= first["num_timesteps"] < 4096 and first["wall_s"] > 0
    monkeypatch.setattr(train, "make_callbacks", original)
    assert train.main(["--resume", str(tmp_path / "r"), "--no-final-eval", "--total-timesteps", "5120"]) == 0
    done = json.loads((tmp_path / "r" / "training.json").read_text())
    assert done["num_timesteps"] >= 5120                      # a larger budget is honoured
    assert done["wall_s"] > first["wall_s"]                   # the wall time of both segments
    assert json.loads((tmp_path / "r" / "config.json").read_text())["total_timesteps"] == 5120


def test_saved_model_loads_through_the_policy_interface(tmp_path):
    from crashseat_env.agents import load_sb3_policy
    from crashseat_env.evaluation.evaluate import make_grid, run_policy

    assert train.main(TINY + ["--out", str(tmp_path), "--name", "m", "--no-final-eval"]) == 0
    pol = load_sb3_policy(tmp_path / "m" / "final_model.zip")
    assert pol.obs_rms is not None
    recs = run_policy(pol, make_grid(["50M"], ["paper"], [0.0]))["records"]
    assert recs[0]["peak_lumbar_N"] > 0


@pytest.mark.parametrize("argv, fragment", [
    (["--algo", "a2c"], "invalid choice"),
    (["--total-timesteps", "0"], "total_timesteps"),
    (["--num-envs", "-3"], "num_envs"),
    (["--resume", "/no/such/run"], "holds no run"),
])
def test_bad_input_stops_before_training(argv, fragment, tmp_path, capsys):
    try:
        rc = train.main(argv + ["--out", str(tmp_path)])
    except SystemExit as exc:       # argparse rejects unknown choices itself
        rc = exc.code
    assert rc == 2
    assert fragment in capsys.readouterr().err


@pytest.mark.parametrize("text, fragment", [
    ('algo = "ppo"\nlerning_rate = 3\n', "unknown config key"),
    ('net = "big"\n', "net must be"),
    ('[algo_kwargs]\ngama = 0.9\n', "unknown algo_kwargs ['gama']"),
    ('[policy_kwargs]\nlog_std = -1.0\n', "unknown policy_kwargs ['log_std']"),
    ('action_repeat = 0\n', "action_repeat must be a positive integer"),
    ('history_lags = [0]\n', "history_lags must be a list of integers"),
    ('observe = "internal"\n', "observe must be one of basic, full, stopping"),
    ('eval_condition = "noisy"\n', "eval_condition must be 'training' or 'nominal'"),
    ('keep_checkpoints = 1\n', "keep_checkpoints must be true or false"),
    ('select_by = "val"\n', "select_by must be one of iarv, oracle, validation"),
    ('validation_scenarios = 0\n', "validation_scenarios must be a positive integer"),
    ('range_sampling = "edges"\n', "range_sampling must be one of uniform, arcsine"),
    ('log_std_schedule = [-1.5]\n', "log_std_schedule must be a [start, end] pair"),
    ('algo = "sac"\nlog_std_schedule = [-1.5, -3.0]\n', "log_std_schedule applies to PPO"),
    ('imitation_scenarios = -1\n', "imitation_scenarios must be a non-negative integer"),
    ('occupant_mass_kg = [20.0, 60.0]\n', "occupant_mass_kg"),
])
def test_config_file_unknown_key_and_wrong_type(text, fragment, tmp_path, capsys):
    bad = tmp_path / "c.toml"
    bad.write_text(text)
    assert train.main(["--config", str(bad), "--out", str(tmp_path)]) == 2
    assert fragment in capsys.readouterr().err


@pytest.mark.parametrize("condition, expected", [
    ("training", {"sensor_noise_std": 0.02, "mr_lag_s": 0.01}), ("nominal", None)])
def test_grid_evaluations_run_under_the_training_noise_and_mean_lag(condition, expected, tmp_path, monkeypatch):
    """A robust run keeps its best model by how it does under its own noise and the middle of its lag range."""
    import crashseat_env.evaluation.evaluate as ev

    seen = []
    real = ev.run_policy

    def spy(policy, scenarios, **kw):
        seen.append(kw.get("env_kwargs"))
        return real(policy, scenarios, **kw)

    monkeypatch.setattr(ev, "run_policy", spy)
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({"sensor_noise_std": 0.02, "mr_lag_s": [0.0, 0.02], "eval_condition": condition}))
    assert train.main(TINY + ["--config", str(cfg), "--out", str(tmp_path), "--name", "e", "--no-final-eval"]) == 0
    assert len(seen) == 2 and all(k == expected for k in seen)
    from crashseat_env.agents import evaluation_condition

    nominal = {**train.DEFAULT_CONFIG, "eval_condition": "training"}
    assert evaluation_condition(nominal) is None       # nothing to add for a run trained without either


def test_existing_run_directory_is_not_overwritten(tmp_path, capsys):
    (tmp_path / "ppo-seed0").mkdir()
    (tmp_path / "ppo-seed0" / "keep.txt").write_text("x")
    assert train.main(["--out", str(tmp_path)]) == 2
    assert "already exists" in capsys.readouterr().err


@pytest.mark.parametrize("observe, width", [("full", 27), ("stopping", 11)])
def test_action_repeat_and_overrides_reach_the_model_and_its_policy(observe, width, tmp_path):
    """algo_kwargs / policy_kwargs reach the SB3 model; action_repeat, observe and history_lags are saved
    beside it and used on evaluation."""
    import numpy as np
    import stable_baselines3 as sb3

    from crashseat_env.agents import load_sb3_policy
    from crashseat_env.evaluation.evaluate import make_grid, run_policy

    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({"action_repeat": 4, "algo_kwargs": {"gamma": 0.97},
                               "policy_kwargs": {"log_std_init": -1.0}, "history_lags": [3, 1],
                               "observe": observe}))
    assert train.main(TINY + ["--config", str(cfg), "--out", str(tmp_path), "--name", "r", "--no-final-eval"]) == 0
    run = tmp_path / "r"
    model = sb3.PPO.load(str(run / "final_model.zip"))
    assert model.gamma == 0.97
    assert model.policy_kwargs["log_std_init"] == -1.0
    manifest = json.loads((run / "final_model.crashseat.json").read_text())
    assert {k: manifest[k] for k in ("action_repeat", "observe", "history_lags", "action_mapping", "normalize_obs")} \
        == {"action_repeat": 4, "observe": observe, "history_lags": [1, 3], "action_mapping": "absolute",
            "normalize_obs": True}
    assert model.observation_space.shape == (3 * width,)     # observations now and 1 and 3 decisions ago
    pol = load_sb3_policy(run / "final_model.zip")
    assert pol.action_repeat == 4 and pol.history_lags == (1, 3) and pol.observe == observe
    recs = run_policy(pol, make_grid(["5F", "95M"], ["paper"], [0.0]))["records"]
    assert all(np.isfinite(r["peak_lumbar_N"]) for r in recs)


def test_log_std_schedule_sets_the_action_noise_before_each_rollout(tmp_path):
    """8 systems x 128 steps per rollout, 2048 steps: rollouts start at 0, 1024 steps; the last gets -1.5 + (-1.5) /
    2."""
    import stable_baselines3 as sb3

    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({"log_std_schedule": [-1.5, -3.0]}))
    assert train.main(TINY + ["--config", str(cfg), "--out", str(tmp_path), "--name", "s", "--no-final-eval"]) == 0
    model = sb3.PPO.load(str(tmp_path / "s" / "final_model.zip"))
    assert float(model.policy.log_std.detach()[0]) == pytest.approx(-2.25)


def test_sb3_policy_holds_its_command_for_action_repeat_steps():
    """With action_repeat k the command is re-decided at steps 0, k, 2k, ... of each system's clock."""
    import numpy as np
    from gymnasium import spaces

    from crashseat_env.agents.policy import SB3Policy
    from crashseat_env.evaluation.policy import ScenarioView

    class Echo:  # a stand-in model whose action is observation 0
        action_space = spaces.Box(-1.0, 1.0, (1,), np.float32)

        def predict(self, x, deterministic=True):
            return x[:, :1], None

    pol = SB3Policy(Echo(), action_repeat=3)
    pol.reset(None)
    dt = 1e-3
    seen = []
    for step in range(7):
        obs = np.full((2, 10), 0.1 * step, np.float32)
        t = np.array([step, step + 1]) * dt          # the second system is one step ahead
        seen.append(pol.act(obs, ScenarioView(None, t, dt)))
    seen = np.array(seen)
    decided_at = [[0, 3, 6], [0, 2, 5]]             # system 1 decides on its first call, then at t = 3, 6 ms
    for i in range(2):
        expected = [(0.1 * max(d for d in decided_at[i] if d <= s) + 1.0) * 7500.0 for s in range(7)]
        np.testing.assert_allclose(seen[:, i], expected, rtol=1e-6)


@pytest.mark.parametrize("select_by, scenarios", [("oracle", 24), ("validation", 4)])
def test_select_by_the_bound_keeps_the_best_model_on_its_grid(select_by, scenarios, tmp_path, monkeypatch):
    """``oracle`` scores the default grid against the bound; ``validation`` a small validation set drawn from
    the training ranges (mean + hit rate + worst of peak/bound)."""
    import crashseat_env.evaluation.evaluate as ev
    from crashseat_env.baselines.oracle import Oracle

    from crashseat_env.agents import prefetch

    real = prefetch.resolve_policy
    monkeypatch.setattr(prefetch, "resolve_policy", lambda spec: Oracle(progress=False, knots=5, max_rounds=2, restarts=0,
                                                                   ci_iterations=8) if spec == "oracle" else real(spec))
    played = []
    real_run_policy = ev.run_policy
    monkeypatch.setattr(ev, "run_policy", lambda pol, grid, **k: played.append(len(grid)) or real_run_policy(pol, grid, **k))
    cfg = tmp_path / "c.json"
    cfg.write_text(json.dumps({"validation_scenarios": 4}))
    args = TINY + ["--select-by", select_by, "--config", str(cfg), "--out", str(tmp_path), "--name", "o"]  # last wins
    assert train.main(args + ["--no-final-eval"]) == 0
    best = json.loads((tmp_path / "o" / "best_model.json").read_text())
    assert best["select_by"] == select_by and best["num_timesteps"] in (1024, 2048)
    assert played == [scenarios] * 3           # the bound once, then two evaluations, all on the same grid
    low = 1.0 if select_by == "validation" else 0.0
    assert 0.9 + low < best["score"] < 30.0    # mean peak over a (cheap) bound, plus hits (plus the worst)


def test_resume_keeps_the_best_score_and_evaluates_on_schedule(tmp_path, monkeypatch):
    """A resumed run neither forgets its best model's score nor catches up on missed evaluations in a burst."""
    import crashseat_env.evaluation.evaluate as ev

    original = _interrupt_at(2048, monkeypatch)
    args = ["--total-timesteps", "4096", "--num-envs", "8", "--eval-every", "1024", "--checkpoint-every", "1024",
            "--out", str(tmp_path), "--name", "r", "--no-final-eval", "--select-by", "iarv"]
    assert train.main(args) == 130
    run = tmp_path / "r"
    manifest = json.loads((run / "best_model.crashseat.json").read_text())
    manifest["selection"]["score"] = -1.0                             # the score is saved with its model
    (run / "best_model.crashseat.json").write_text(json.dumps(manifest))
    best_before = (run / "best_model.zip").read_bytes()
    monkeypatch.setattr(train, "make_callbacks", original)
    calls = []
    real_run_policy = ev.run_policy
    monkeypatch.setattr(ev, "run_policy", lambda *a, **k: calls.append(1) or real_run_policy(*a, **k))
    assert train.main(["--resume", str(run), "--no-final-eval"]) == 0
    assert (run / "best_model.zip").read_bytes() == best_before     # nothing beats the stored score of -1
    assert len(calls) == 2                                            # at 3072 and 4096 steps
