"""train.py's config as one typed schema: bad values fail at validation with one line naming the key
and the value, before anything runs; --resume refuses options that conflict with the run it continues."""
import json
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from crashseat_env.agents import train  # noqa: E402 - the script's code (python train.py runs its main)

from crashseat_env.agents.config import DEFAULT_CONFIG, TrainConfig  # noqa: E402
from crashseat_env.agents.resume import resume_config  # noqa: E402


def _run(argv, capsys) -> tuple[int, str]:
    try:
        rc = train.main(argv)
    except SystemExit as exc:       # argparse rejects option types itself
        rc = exc.code
    return rc, capsys.readouterr().err


@pytest.mark.parametrize("text, fragment", [
    ("torch_threads = 1000000\n", "torch_threads must be a positive integer up to 256, got 1000000"),
    ("torch_threads = 10000\n", "torch_threads must be a positive integer up to 256, got 10000"),
    ("[algo_kwargs]\ngamma = 5\n", "algo_kwargs.gamma must be a number in (0, 1], got 5"),
    ("[policy_kwargs]\nlog_std_init = nan\n", "policy_kwargs.log_std_init must be a number in [-10, 2], got nan"),
    ("[policy_kwargs]\nlog_std_init = 1e6\n", "policy_kwargs.log_std_init must be a number in [-10, 2]"),
    ("[reward_weights]\npeak = 1e308\n", "reward_weights.peak must be a number in [0, 1000], got 1e+308"),
    ("[algo_kwargs]\nn_epochs = 0\n", "algo_kwargs.n_epochs must be a positive integer up to 10000, got 0"),
    ("[algo_kwargs]\nbatch_size = 1.5\n", "algo_kwargs.batch_size must be a positive integer up to 100000000, got 1.5"),
    ('[algo_kwargs]\ntarget_kl = "x"\n', "algo_kwargs.target_kl must be a number in (0, 1000], got 'x'"),
    ("[algo_kwargs]\nclip_range = -1\n", "algo_kwargs.clip_range must be a number in (0, 10], got -1"),
    ("sensor_noise_std = true\n", "sensor_noise_std must be a non-negative number, got True"),
    ('sensor_noise_std = "0.1"\n', "sensor_noise_std must be a non-negative number, got '0.1'"),
    ("sensor_noise_std = [1]\n", "sensor_noise_std must be a non-negative number, got [1]"),
    ("equipment_kg = [false, true]\n", "equipment_kg must be a [low, high] pair of numbers, got [False, True]"),
    ("out = 5\n", "config out must be a folder path, got 5"),
    ('name = "../../escape"\n', "name must be a plain folder name (no path), got '../../escape'"),
    ('name = "/abs"\n', "name must be a plain folder name (no path), got '/abs'"),
    ("normalize_obs = 1\n", "normalize_obs must be true or false, got 1"),
    ('device = "tpu"\n', "device must be one of cpu, cuda, auto, got 'tpu'"),
    ('action_mapping = "log"\n', "action_mapping must be one of absolute, relative, cubic, got 'log'"),
    ("seed = -1\n", "seed must be a non-negative integer up to 4294967295, got -1"),
])
def test_bad_config_values_are_one_line_errors_naming_key_and_value(text, fragment, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text(text)
    rc, err = _run(["--config", str(cfg), "--out", str(tmp_path)], capsys)
    assert rc == 2
    assert fragment in err
    assert err.startswith("train.py: error: ") and err.count("\n") == 1 and "Traceback" not in err
    assert list(tmp_path.iterdir()) == [cfg]          # nothing ran, no run folder


@pytest.mark.parametrize("text, fragment", [("null", "must hold a table of config keys, got None"),
                                            ("[1, 2]", "must hold a table of config keys, got [1, 2]"),
                                            ("{", "is not valid JSON")])
def test_a_config_file_that_is_not_a_table_is_refused(text, fragment, tmp_path, capsys):
    cfg = tmp_path / "c.json"
    cfg.write_text(text)
    rc, err = _run(["--config", str(cfg), "--out", str(tmp_path)], capsys)
    assert rc == 2 and fragment in err


def test_a_seed_numpy_cannot_take_is_refused(tmp_path, capsys):
    rc, err = _run(["--seed", "5000000000", "--out", str(tmp_path)], capsys)
    assert rc == 2 and "seed must be a non-negative integer up to 4294967295, got 5000000000" in err


def test_the_schema_is_the_defaults_and_round_trips():
    c = TrainConfig.from_flat()
    assert c.to_dict() == {**DEFAULT_CONFIG, "reward_weights": c.env.reward_weights}
    assert c.env.reward_weights["peak"] == 3.0
    assert DEFAULT_CONFIG is train.DEFAULT_CONFIG and DEFAULT_CONFIG["reward_weights"] is None
    # the task decides the default reward weights, the ride task its own
    assert TrainConfig.from_dict({"task": "ride-crash"}).env.reward_weights["peak"] == 1.0
    assert TrainConfig.from_dict({"reward_weights": {"iarv": 2.0}}).env.reward_weights == {"iarv": 2.0}
    assert TrainConfig.from_dict(json.loads(json.dumps(DEFAULT_CONFIG))) == c
    assert train.validate_config({**DEFAULT_CONFIG, "history_lags": [5, 2], "dv_ftps": [30, 40]})["history_lags"] \
        == [2, 5]
    p = c.pipeline
    assert (p.observe, p.action_mapping, p.action_repeat, p.history_lags, p.normalize_obs) == \
        ("basic", "absolute", 1, (2, 5, 10, 20), True)
    with pytest.raises(ValueError, match=r"unknown config key\(s\) \['lerning_rate'\] in x.toml"):
        TrainConfig.from_dict({"lerning_rate": 3}, where="x.toml")


def test_the_shipped_recipes_are_valid_configs():
    for name in ("pretrained", "robust", "dagger-mpc-ce"):
        path = ROOT / "agents" / "configs" / f"{name}.toml"
        assert TrainConfig.from_dict(train.read_config_file(path)).selection.select_by == "validation"
    # the DAgger recipe's teacher is mpc-ce's labeller, which the warm start accepts (causal, basic, MREA)
    dagger = TrainConfig.from_dict(train.read_config_file(ROOT / "agents" / "configs" / "dagger-mpc-ce.toml"))
    assert train.teacher(dagger).name == "mpc-ce-labeller" and dagger.imitation.imitation_rounds > 1


def test_sections_hold_every_key_once_and_a_sectioned_config_is_the_flat_one(tmp_path):
    from crashseat_env.agents.config import SECTIONS

    keys = [k for keys in SECTIONS.values() for k in keys]
    assert sorted(keys) == sorted(DEFAULT_CONFIG) and len(keys) == len(set(keys))
    config = TrainConfig.from_dict({"num_envs": 8, "total_timesteps": 4096, "seed": 3, "name": "x",
                                    "reward_weights": {"peak": 2.0}, "algo_kwargs": {"gamma": 0.9}})
    nested = config.to_nested()
    assert set(nested) == set(SECTIONS) and nested["env"]["num_envs"] == 8 and nested["run"]["seed"] == 3
    assert TrainConfig.from_dict(nested) == config
    assert config.section("model")["algo_kwargs"] == {"gamma": 0.9}
    # a sectioned file and its flat twin read the same; the command line still overrides a sectioned key
    (tmp_path / "nested.toml").write_text('[env]\nnum_envs = 8\n[env.reward_weights]\npeak = 2.0\n'
                                          '[model]\ntotal_timesteps = 4096\n[run]\nseed = 3\n')
    (tmp_path / "flat.toml").write_text('num_envs = 8\ntotal_timesteps = 4096\nseed = 3\n[reward_weights]\n'
                                        'peak = 2.0\n')
    assert train.read_config_file(tmp_path / "nested.toml") == train.read_config_file(tmp_path / "flat.toml")
    args = train.parse_args(["--config", str(tmp_path / "nested.toml"), "--total-timesteps", "2048"])
    loaded = train.load_config(args)
    assert (loaded.model.total_timesteps, loaded.env.num_envs, loaded.run.seed, loaded.env.reward_weights) == (
        2048, 8, 3, {"peak": 2.0})
    with pytest.raises(ValueError, match="config section must be one of env, model"):
        config.section("algo")


def test_a_config_stores_its_keys_in_its_sections_and_reads_them_there_only():
    from dataclasses import fields

    from crashseat_env.agents.config import FLAT_KEY_ORDER, SECTION_TYPES, SECTIONS

    config = TrainConfig.from_flat(num_envs=8, algo="sac", seed=3, select_by="iarv", imitation_epochs=5)
    for name, section_type in SECTION_TYPES.items():
        section = getattr(config, name)
        assert type(section) is section_type and tuple(f.name for f in fields(section)) == SECTIONS[name]
        assert config.section(name) == {key: getattr(section, key) for key in SECTIONS[name]}
    assert (config.env.num_envs, config.model.algo, config.run.seed, config.selection.select_by,
            config.imitation.imitation_epochs) == (8, "sac", 3, "iarv", 5)
    for key in DEFAULT_CONFIG:                      # one way to read a key: through its section
        with pytest.raises(AttributeError):
            getattr(config, key)
    assert tuple(config.to_dict()) == tuple(DEFAULT_CONFIG) == FLAT_KEY_ORDER     # config.json's key order
    with pytest.raises(ValueError, match=r"unknown config key\(s\) \['env', 'num_env'\] in config; valid: task, algo, "
                                         r"num_envs, total_timesteps, seed,"):
        TrainConfig.from_flat(num_env=8, env={"num_envs": 8})      # flat keys only
    with pytest.raises(ValueError, match="config env must be of type EnvSection, got {'num_envs': 8}"):
        TrainConfig(env={"num_envs": 8})


def test_a_flat_table_and_its_sectioned_twin_give_one_config_and_one_config_json():
    from crashseat_env.agents.config import SECTIONS

    flat = {"task": "ride-crash", "num_envs": 4, "segment_s": 5, "ride_env": {"ride_settle_s": 1.0},
            "algo": "ppo", "total_timesteps": 2048, "action_mapping": "cubic", "history_lags": [5, 2],
            "algo_kwargs": {"gamma": 0.99}, "validation_scenarios": 4, "eval_every": 1024,
            "imitation_scenarios": 2, "imitation_teacher": "ride-crash-switched", "seed": 7, "name": "twin"}
    nested = {name: {k: v for k, v in flat.items() if k in keys} for name, keys in SECTIONS.items()}
    assert all(nested.values())                         # the twin fills every section
    config = TrainConfig.from_flat(**flat)
    assert TrainConfig.from_dict(flat) == TrainConfig.from_dict(nested) == config
    assert TrainConfig.from_dict(nested).to_dict() == config.to_dict()
    assert json.dumps(TrainConfig.from_dict(nested).to_dict(), indent=2) == json.dumps(config.to_dict(), indent=2)
    assert config.env.segment_s == 5.0 and config.model.history_lags == [2, 5]     # normalised in their sections
    assert config.to_nested()["model"]["action_mapping"] == "cubic"


def test_every_shipped_config_still_loads():
    """The flat configs saved with the shipped models (training_summary.json) and the recipes of agents/configs/:
    a saved config reads back to its own values."""
    summaries = [p for p in (ROOT / "agents" / "pretrained").rglob("training_summary.json")
                 if "config" in json.loads(p.read_text())]
    assert len(summaries) >= 6
    for path in summaries:
        saved = json.loads(path.read_text())["config"]
        config = TrainConfig.from_dict(saved, where=str(path))
        assert {key: config.to_dict()[key] for key in saved} == saved, path
        assert TrainConfig.from_dict({**DEFAULT_CONFIG, **saved}) == config
    recipes = sorted((ROOT / "agents" / "configs").glob("*.toml"))
    assert len(recipes) >= 7
    for path in recipes:
        assert TrainConfig.from_dict(train.read_config_file(path), where=str(path)).to_dict()["algo"] == "ppo"


@pytest.mark.parametrize("data, fragment", [
    ({"env": {"seed": 1}}, "env.seed: 'seed' belongs in [run]; [env] takes task, num_envs"),
    ({"model": {"lerning_rate": 1}}, "model.lerning_rate: 'lerning_rate' is not a config key"),
    ({"seed": 1, "run": {"seed": 2}}, "'seed' is given twice, at the top level and in [run]"),
    ({"selection": 5}, "[selection] must be a table of config keys, got 5"),
])
def test_a_key_in_the_wrong_section_or_twice_is_refused_by_name(data, fragment):
    with pytest.raises(ValueError) as exc:
        TrainConfig.from_dict(data, where="x.toml")
    assert fragment in str(exc.value) and "x.toml" in str(exc.value)


@pytest.fixture
def saved_run(tmp_path):
    """A run folder as train.py leaves it, enough for --resume's checks (they come before any loading)."""
    run = tmp_path / "r"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({**DEFAULT_CONFIG, "total_timesteps": 4096}))
    (run / "checkpoint.zip").write_bytes(b"not read before the checks")
    return run


@pytest.mark.parametrize("extra, fragment", [
    (["--seed", "3"], "--seed 3 conflicts with the run's seed 0"),
    (["--algo", "sac"], "--algo 'sac' conflicts with the run's algo 'ppo'"),
    (["--total-timesteps", "1024"], "--total-timesteps 1024 conflicts with the run's total_timesteps 4096"),
    (["--num-envs", "4"], "--num-envs 4 conflicts with the run's num_envs 256"),
    (["--force"], "takes no --force"),
])
def test_resume_refuses_options_that_conflict_with_the_run(saved_run, extra, fragment, capsys):
    rc, err = _run(["--resume", str(saved_run)] + extra, capsys)
    assert rc == 2 and fragment in err and err.count("\n") == 1


def test_resume_refuses_a_config_file(saved_run, tmp_path, capsys):
    cfg = tmp_path / "c.toml"
    cfg.write_text("seed = 0\n")
    rc, err = _run(["--resume", str(saved_run), "--config", str(cfg)], capsys)
    assert rc == 2 and "takes no --config" in err


def test_resume_takes_a_larger_budget_and_options_that_agree(saved_run):
    args = train.parse_args(["--resume", str(saved_run), "--total-timesteps", "8192", "--seed", "0"])
    assert resume_config(saved_run, train.cli_overrides(args)).model.total_timesteps == 8192


def test_resume_refuses_a_checkpoint_that_does_not_match_its_manifest(saved_run, capsys):
    (saved_run / "checkpoint.crashseat.json").write_text(json.dumps({
        "observe": "basic", "history_lags": [2, 5, 10, 20], "normalize_obs": True,
        "obs_stats": "checkpoint.obs_stats.json", "sha256": {"checkpoint.zip": "0" * 64}}))
    rc, err = _run(["--resume", str(saved_run)], capsys)
    assert rc == 2 and "does not match its manifest" in err and "Traceback" not in err


def test_ppo_batch_is_a_quarter_of_the_rollout_unless_set():
    from crashseat_env.agents.hyperparams import algo_arguments

    assert algo_arguments("ppo", 256, {})["batch_size"] == 8192        # train.py's default run
    assert algo_arguments("ppo", 64, {})["batch_size"] == 2048         # the study's 64-system runs
    assert algo_arguments("ppo", 64, {"n_steps": 256})["batch_size"] == 4096
    assert algo_arguments("ppo", 256, {"batch_size": 1024})["batch_size"] == 1024
    assert algo_arguments("ppo", 1, {})["batch_size"] == 32
    assert algo_arguments("sac", 256, {})["batch_size"] == 1024      # SAC and TD3 keep their own


@pytest.mark.parametrize("task", ["crash", "ride-crash"])
def test_training_by_default_pays_the_reward_the_env_pays_by_default(task):
    """gym.make of the task's env and train.py with no reward_weights optimise one reward."""
    import gymnasium as gym

    import crashseat_env
    from crashseat_env.agents.config import TrainConfig as Config

    c = Config.from_dict({"task": task})
    env = gym.make({"crash": crashseat_env.ENV_ID, "ride-crash": crashseat_env.RIDE_ENV_ID}[task]).unwrapped
    paid = env.config.weights                      # what the env pays with no reward_weights given
    assert type(paid).from_dict(c.env.reward_weights) == paid
    assert c.env_config().weights == paid
    env.close()


def test_python_train_py_and_crashseat_train_run_the_same_main(monkeypatch, capsys, tmp_path):
    import train as script                  # the repository's train.py

    from crashseat_env.cli import main as crashseat

    assert script.parse_args is train.parse_args                  # the same flags
    assert crashseat(["train", "--total-timesteps", "0", "--out", str(tmp_path)]) == 2       # the same checks
    err = capsys.readouterr().err
    assert err.startswith("crashseat train: error: config total_timesteps must be a positive integer")
    seen = []
    monkeypatch.setattr(train, "main", lambda argv=None, callbacks=(), prog="train.py": seen.append((argv, prog)) or 0)
    assert crashseat(["train", "--force", "--seed", "3"]) == 0   # every option is train.py's
    assert script.main(["--force", "--seed", "3"]) == 0
    assert seen == [(["--force", "--seed", "3"], "crashseat train"), (["--force", "--seed", "3"], "train.py")]
    capsys.readouterr()
    with pytest.raises(SystemExit) as stop:                       # --help is train.py's too, and runs no training
        crashseat(["train", "--help"])
    assert stop.value.code == 0 and "--export-pretrained" in capsys.readouterr().out and len(seen) == 2
    with pytest.raises(SystemExit) as stop:
        crashseat(["train", "--bogus"])
    assert stop.value.code == 2 and len(seen) == 2
    assert "crashseat train: error: unrecognized arguments: --bogus" in capsys.readouterr().err
