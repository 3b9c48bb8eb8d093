"""train.py --task ride-crash: the config's task, the ride pipeline and model unit, a tiny run end to end."""
import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from crashseat_env.agents import train  # noqa: E402 - the script's code (python train.py runs its main)

from crashseat_env.agents.config import TrainConfig  # noqa: E402
from crashseat_env.agents.final import final_ride_evaluation  # noqa: E402
from crashseat_env.envs.ride_env import CrashSeatRideVectorEnv  # noqa: E402
from crashseat_env.agents.pipeline import ControlPipeline, read_unit  # noqa: E402
from crashseat_env.tasks.config import EnvConfig  # noqa: E402
from crashseat_env.tasks.ride_task import RideConfig  # noqa: E402

#: A short segment keeps the tiny runs quick: 0.6 s = 600 steps, crash onsets from 0.5 s to the end.
SHORT = {"task": "ride-crash", "segment_s": 0.6, "ride_env": {"crash_time_range_s": [0.5, 0.55], "ride_settle_s": 0.2}}


# ----------------------------------------------------------------------------- config
@pytest.mark.parametrize("bad", ["ride", "Crash", "", None, 1])
def test_task_must_be_a_known_task(bad):
    with pytest.raises(ValueError, match="task"):
        TrainConfig.from_flat(task=bad)


def test_the_crash_task_is_unchanged_by_default():
    c = TrainConfig.from_flat()
    assert c.env.task == "crash" and c.model.observe == "basic"
    assert type(c.env_config()) is EnvConfig
    assert set(c.env_kwargs()) == {"randomize", "randomize_sampling", "sensor_noise_std", "reward_weights", "observe"}


def test_ride_crash_env_config_is_a_ride_config_reading_ride():
    c = TrainConfig.from_flat(task="ride-crash", segment_s=1.5, crash_probability=0.8,
                              reward_weights={"ride": 2.0, "peak": 3.0}, ride_env={"ride_settle_s": 0.5})
    cfg = c.env_config()
    assert isinstance(cfg, RideConfig) and cfg.observe == "ride" and c.model.observe == "ride"
    assert cfg.segment_s == 1.5 and cfg.crash_probability == 0.8
    assert cfg.weights.ride == 2.0 and cfg.weights.peak == 3.0
    assert c.pipeline.obs_shape == (12 * 5,)          # 12 ride values, now and 4 lags
    assert TrainConfig.from_flat(task="ride-crash").env_config().segment_s == 6.0     # RideConfig's default (v1)


@pytest.mark.parametrize("kwargs, words", [
    ({"task": "ride-crash", "observe": "basic"}, "observe must be 'ride'"),
    ({"task": "ride-crash", "observe": "full"}, "observe must be 'ride'"),
    ({"observe": "ride"}, "task = 'ride-crash'"),
    ({"segment_s": 1.0}, "segment_s applies to task ride-crash only"),
    ({"crash_probability": 0.3}, "crash_probability applies"),
    ({"reward_weights": {"ride": 1.0}}, "reward_weights.ride"),
    ({"task": "ride-crash", "select_by": "iarv"}, "select_by must be 'validation'"),
    ({"task": "ride-crash", "imitation_scenarios": 4}, "imitation_scenarios"),
    ({"task": "ride-crash", "action_mapping": "relative"}, "action_mapping"),
    ({"task": "ride-crash", "ride_env": {"segment": 1}}, "unknown config ride_env"),
    ({"task": "ride-crash", "crash_probability": 1.5}, "crash_probability"),
    ({"task": "ride-crash", "segment_s": 0.4, "ride_env": {"ride_settle_s": 0.5}}, "ride_settle_s"),  # RideConfig's check
])
def test_bad_ride_settings_are_clear_errors(kwargs, words):
    with pytest.raises(ValueError, match="config") as err:
        TrainConfig.from_flat(**kwargs)
    assert words in str(err.value)


def test_task_from_the_command_line_and_the_shipped_config(tmp_path):
    c = train.load_config(train.parse_args(["--task", "ride-crash"]))
    assert c.env.task == "ride-crash" and c.model.observe == "ride"
    shipped = train.load_config(train.parse_args(["--config", str(ROOT / "agents" / "configs" / "ride-crash.toml")]))
    assert shipped.env.task == "ride-crash" and isinstance(shipped.env_config(), RideConfig)
    assert 0.995 <= shipped.model.algo_kwargs["gamma"] < 1.0 and shipped.model.normalize_obs
    heli = train.load_config(train.parse_args(["--config", str(ROOT / "agents" / "configs" /
                                                            "ride-crash-helicopter.toml")]))
    assert heli.env_config().vibration == {"preset": "helicopter"}
    assert heli.imitation.imitation_teacher == "ride-crash-switched-co+pretrained"
    cfg = tmp_path / "c.toml"
    cfg.write_text('task = "ride-crash"\nsegment_s = 0.6\n[ride_env]\nride_settle_s = 0.2\n[reward_weights]\nride = 4.0\n')
    c = train.load_config(train.parse_args(["--config", str(cfg)]))
    assert c.env_config().segment_s == 0.6 and c.env_config().weights.ride == 4.0
    assert TrainConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c     # config.json round trip
    with pytest.raises(SystemExit):
        train.parse_args(["--task", "ride"])


# ----------------------------------------------------------------------------- pipeline and model unit
def test_ride_pipeline_wraps_the_ride_env_and_refuses_the_crash_env():
    c = TrainConfig.from_flat(**SHORT, num_envs=2)
    venv = train.make_env(c)
    assert venv.observation_space.shape == (60,)
    assert venv.reset().shape == (2, 60)
    import crashseat_env

    with pytest.raises(ValueError, match="observe 'ride' reads 12 values"):
        ControlPipeline(observe="ride").wrap(crashseat_env.make_sb3_vec_env(2))


def test_a_saved_ride_model_records_its_task_and_loads_as_a_ride_policy(tmp_path):
    import stable_baselines3 as sb3

    from crashseat_env.agents.registry import resolve_policy

    c = TrainConfig.from_flat(**SHORT, num_envs=2)
    venv = train.make_env(c)
    model = sb3.PPO("MlpPolicy", venv, n_steps=8, batch_size=16, seed=0)
    c.pipeline.save(model, tmp_path / "m.zip")
    manifest = json.loads((tmp_path / "m.crashseat.json").read_text())
    assert manifest["task"] == "ride-crash" and manifest["env_id"] == "CrashSeatRide-v1"
    assert manifest["observe"] == "ride"
    pipeline, stats, _ = read_unit(tmp_path / "m.zip")
    assert pipeline.observe == "ride" and stats.mean.shape == (60,)
    policy = resolve_policy(str(tmp_path / "m.zip"))
    assert policy.observe == "ride"
    obs = np.zeros((3, 12))
    from crashseat_env.evaluation.policy import ScenarioView

    env = CrashSeatRideVectorEnv(3, segment_s=0.6, ride_settle_s=0.2)
    env.reset(seed=0)
    force = policy.act(obs, ScenarioView(env.model.params, env.time_s, env.dt))
    assert force.shape == (3,) and np.all((force >= 0) & (force <= 15000))
    # a ride manifest naming the crash task's env id is another task's model: refused
    manifest["env_id"] = "CrashSeat-v1"
    (tmp_path / "m.crashseat.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="CrashSeatRide-v1"):
        read_unit(tmp_path / "m.zip")
    # one trained on the previous version (same observation, action and physics; 3 s segments) loads
    from crashseat_env.agents.pipeline import check_env_version
    check_env_version({"task": "ride-crash", "env_id": "CrashSeatRide-v0"}, "m")
    with pytest.raises(ValueError, match="trained on CrashSeatRide-v9"):
        check_env_version({"task": "ride-crash", "env_id": "CrashSeatRide-v9"}, "m")
    # a task that disagrees with its observation
    manifest.update(env_id="CrashSeat-v1", task="crash")
    (tmp_path / "m.crashseat.json").write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match="not an observation of task"):
        read_unit(tmp_path / "m.zip")


def test_crash_models_still_record_the_crash_task(tmp_path):
    import stable_baselines3 as sb3

    c = TrainConfig.from_flat(num_envs=2)
    model = sb3.PPO("MlpPolicy", train.make_env(c), n_steps=8, batch_size=16, seed=0)
    c.pipeline.save(model, tmp_path / "m.zip")
    manifest = json.loads((tmp_path / "m.crashseat.json").read_text())
    assert manifest["task"] == "crash" and manifest["env_id"] == "CrashSeat-v1" and manifest["observe"] == "basic"


def test_initial_action_mean_sets_the_fresh_ppo_policy_mean(tmp_path):
    c = TrainConfig.from_flat(**SHORT, num_envs=2, initial_action_mean=-1.0)
    model = train.make_model(c, train.make_env(c), tmp_path)
    action, _ = model.predict(np.zeros((4, 60), dtype=np.float32), deterministic=True)
    assert np.allclose(action, -1.0, atol=0.05)             # 0 N: soft in flight
    assert TrainConfig.from_flat().model.initial_action_mean is None
    with pytest.raises(ValueError, match="initial_action_mean applies to PPO only"):
        TrainConfig.from_flat(algo="sac", initial_action_mean=-1.0)
    with pytest.raises(ValueError, match="initial_action_mean"):
        TrainConfig.from_flat(initial_action_mean=5.0)


# ----------------------------------------------------------------------------- the cubic action mapping
def test_cubic_mapping_values_inverse_and_monotonicity():
    from crashseat_env.agents.pipeline import ACTION_MAPPINGS, cubic_force_N, force_to_cubic_action

    assert "cubic" in ACTION_MAPPINGS and TrainConfig.from_flat().model.action_mapping == "absolute"   # the default
    a = np.array([-1.0, -0.8, -0.5, 0.0, 1.0])
    assert np.allclose(cubic_force_N(a), [0.0, 15.0, 234.375, 1875.0, 15000.0])
    assert np.allclose(cubic_force_N([-3.0, 2.0]), [0.0, 15000.0])                      # clipped to [-1, 1]
    grid = np.linspace(-1.0, 1.0, 2001)
    force = cubic_force_N(grid)
    assert np.all(np.diff(force) > 0) and force[0] == 0.0 and force[-1] == 15000.0        # strictly increasing
    assert np.allclose(force_to_cubic_action(force), grid)
    # fine near 0 N: the ride band 0-100 N takes a sixth of the action range (absolute: 1/150 of it)
    assert force_to_cubic_action(100.0) - (-1.0) > 0.3


def test_cubic_training_env_sends_the_cubic_force_for_either_task():
    from crashseat_env.agents.wrappers import CubicAction, cubic_force_N
    from crashseat_env.tasks.task import action_to_force_N

    for c in (TrainConfig.from_flat(**SHORT, num_envs=3, action_mapping="cubic"),
              TrainConfig.from_flat(num_envs=3, action_mapping="cubic")):
        venv = train.make_env(c)
        inner = venv
        while not isinstance(inner, CubicAction):
            inner = inner.venv
        sent = []
        bare = inner.venv
        step_async = bare.step_async
        bare.step_async = lambda actions: (sent.append(np.array(actions)), step_async(actions))[1]
        venv.reset()
        a = np.array([[-1.0], [-0.8], [0.0]], dtype=np.float32)
        venv.step(a)
        assert np.allclose(action_to_force_N(sent[0][:, 0]), cubic_force_N(a[:, 0]), atol=0.01)


def test_a_saved_cubic_model_applies_the_mapping_when_loaded(tmp_path):
    import torch

    from crashseat_env.agents.registry import resolve_policy
    from crashseat_env.evaluation.policy import ScenarioView

    c = TrainConfig.from_flat(**SHORT, num_envs=2, action_mapping="cubic", initial_action_mean=-0.5)
    model = train.make_model(c, train.make_env(c), tmp_path)
    with torch.no_grad():
        model.policy.action_net.weight.zero_()       # the deterministic action is the bias: -0.5
    c.pipeline.save(model, tmp_path / "m.zip")
    manifest = json.loads((tmp_path / "m.crashseat.json").read_text())
    assert manifest["action_mapping"] == "cubic" and manifest["task"] == "ride-crash"
    pipeline, _, _ = read_unit(tmp_path / "m.zip")
    assert pipeline.action_mapping == "cubic"
    policy = resolve_policy(str(tmp_path / "m.zip"))
    env = CrashSeatRideVectorEnv(3, segment_s=0.6, ride_settle_s=0.2)
    obs, _ = env.reset(seed=0)
    view = ScenarioView(env.model.params, env.time_s, env.dt)
    policy.reset(view)
    assert np.allclose(policy.act(obs, view), 234.375, atol=1e-3)          # absolute would be 3750 N
    # the same during training (ride_validation's policy)
    live = c.pipeline.policy(model)
    live.reset(view)
    assert np.allclose(live.act(obs, view), 234.375, atol=1e-3)


@pytest.mark.parametrize("bad", ["log", "Cubic", "", None, 3])
def test_a_bad_action_mapping_is_refused(bad, tmp_path):
    with pytest.raises(ValueError, match="action_mapping must be one of absolute, relative, cubic"):
        ControlPipeline(action_mapping=bad)
    with pytest.raises(ValueError, match="action_mapping"):
        TrainConfig.from_flat(task="ride-crash", action_mapping=bad)
    if isinstance(bad, str):
        with pytest.raises(SystemExit):
            train.parse_args(["--action-mapping", bad])
        with pytest.raises(ValueError, match="action_mapping"):        # a manifest naming it
            ControlPipeline.from_settings({"observe": "ride", "action_mapping": bad})


def test_cubic_is_a_cli_flag_and_its_limits():
    c = train.load_config(train.parse_args(["--task", "ride-crash", "--action-mapping", "cubic"]))
    assert c.model.action_mapping == "cubic" and c.pipeline.action_mapping == "cubic"
    assert TrainConfig.from_flat(action_mapping="cubic").pipeline.action_mapping == "cubic"  # the crash task takes it
    with pytest.raises(ValueError, match="action_mapping 'cubic' takes none"):
        TrainConfig.from_flat(action_mapping="cubic", imitation_scenarios=4)  # the clone's actions: absolute / relative
    with pytest.raises(ValueError, match="'absolute' or 'cubic'"):
        ControlPipeline(observe="ride", action_mapping="relative")


# ----------------------------------------------------------------------------- end to end
@pytest.mark.slow
def test_tiny_ride_crash_run_saves_a_ride_model_that_ride_results_measures(tmp_path, capsys):
    from crashseat_env.reports import ride_results
    from crashseat_env.agents.registry import resolve_policy

    cfg = tmp_path / "ride.toml"
    cfg.write_text('segment_s = 0.6\nvalidation_scenarios = 4\n[ride_env]\ncrash_time_range_s = [0.5, 0.55]\nride_settle_s = 0.2\n')
    rc = train.main(["--task", "ride-crash", "--config", str(cfg), "--total-timesteps", "2048", "--num-envs", "8",
                     "--eval-every", "1024", "--checkpoint-every", "1024", "--out", str(tmp_path), "--name", "r",
                     "--no-final-eval"])
    assert rc == 0
    out = capsys.readouterr()
    assert "eval at 1,024 steps: mean_return" in out.err + out.out
    run = tmp_path / "r"
    assert json.loads((run / "config.json").read_text())["task"] == "ride-crash"
    for name in ("final_model.zip", "best_model.zip", "checkpoint.zip"):
        assert json.loads((run / name.replace(".zip", ".crashseat.json")).read_text())["task"] == "ride-crash"
    assert json.loads((run / "best_model.json").read_text())["select_by"] == "validation"
    policy = resolve_policy(str(run / "final_model.zip"))
    assert policy.observe == "ride"
    m = ride_results.measure_controller(str(run / "final_model.zip"), flight_systems=6)
    assert np.isfinite(m["ride_aw_mps2"]) and len(m["crash_lumbar_iarv"]) == 24
    # a resumed ride run continues to a larger budget
    assert train.main(["--resume", str(run), "--total-timesteps", "3072", "--no-final-eval"]) == 0
    assert json.loads((run / "training.json").read_text())["num_timesteps"] >= 3072


@pytest.mark.slow
def test_final_ride_table_says_it_is_the_reduced_set(tmp_path, capsys):
    import stable_baselines3 as sb3

    c = TrainConfig.from_flat(**SHORT, num_envs=2)
    model = sb3.PPO("MlpPolicy", train.make_env(c), n_steps=8, batch_size=16, seed=0)
    c.pipeline.save(model, tmp_path / "m.zip")
    from crashseat_env.reports import ride_results

    heli = {"vibration": {"preset": "helicopter"}}
    data = final_ride_evaluation(tmp_path / "m.zip", tmp_path, 6, baselines=("ride-passive",), crash_only=(),
                                 env_kwargs=heli)
    out = capsys.readouterr().out
    assert "REDUCED" in out and "| `learned` |" in out and "| `ride-passive` |" in out and "helicopter" in out
    assert [r["controller"] for r in data["controllers"]] == ["learned", "ride-passive"]
    written = json.loads((tmp_path / "evaluation_ride.json").read_text())
    assert written["flight_systems"] == 6 and written["env_kwargs"] == heli
    # the table flies the run's vibration, not the task's default
    passive = data["controllers"][1]["ride_aw_mps2"]
    assert passive == pytest.approx(ride_results.measure_controller("ride-passive", flight_systems=6,
                                                                    env_kwargs=heli)["ride_aw_mps2"], rel=1e-12)
    assert passive > 2.0 * ride_results.measure_controller("ride-passive", flight_systems=6)["ride_aw_mps2"]


def test_the_final_ride_table_flies_the_runs_physics_not_its_protocol():
    from crashseat_env.agents.final import ride_physics

    c = TrainConfig.from_flat(task="ride-crash", ride_env={"vibration": {"preset": "helicopter"}, "ride_settle_s": 1.0,
                                                           "crash_time_range_s": [0.5, 1.0], "device": "mr-yield"})
    assert ride_physics(c) == {"vibration": {"preset": "helicopter"}, "device": "mr-yield"}
    assert ride_physics(TrainConfig.from_flat(task="ride-crash")) == {}
    from crashseat_env.agents.final import RIDE_BASELINES, ride_baselines

    assert ride_baselines(TrainConfig.from_flat(task="ride-crash")) == RIDE_BASELINES
    co = TrainConfig.from_flat(task="ride-crash", imitation_teacher="ride-crash-switched-co+pretrained",
                               imitation_scenarios=8)
    assert ride_baselines(co) == RIDE_BASELINES + ("ride-crash-switched-co+pretrained",)


def test_a_versioned_ride_export_is_still_refused_for_a_crash_run():
    """--export-pretrained takes versioned names (an old recipe exports into its own folder); the task check
    holds for them too."""
    args = train.parse_args(["--export-pretrained", "pretrained-ride-v1"])
    assert args.export_pretrained == "pretrained-ride-v1"
    with pytest.raises(ValueError, match="ships a policy of task 'ride-crash'"):
        train.open_run(args)
    assert train.parse_args(["--export-pretrained", "pretrained-v1"]).export_pretrained == "pretrained-v1"
    with pytest.raises(SystemExit):
        train.parse_args(["--export-pretrained", "pretrained-v9"])
