"""The shipped ride-and-crash controller (agents/pretrained/ride-compensated/; v3 in ride-settled/, v2 in ride-helicopter/,
v1 in ride/) loads as
a ride policy, is measured by the
ride commands and is refused by the crash task's."""
import json
import tomllib
from pathlib import Path

import numpy as np
import pytest

from crashseat_env import RIDE_ENV_ID
from crashseat_env.tasks.registry import RIDE_CRASH
from crashseat_env.tasks.ride_task import RideConfig
from crashseat_env.agents.config import TrainConfig
from crashseat_env import agents as agents_package
from crashseat_env.agents import PRETRAINED_MODELS, RIDE_PRETRAINED_MODELS, load_pretrained
from crashseat_env.agents.pipeline import settings_path
from crashseat_env.agents.registry import resolve_policy
from crashseat_env.cli import main
from crashseat_env.reports.ride_results import resolve, run_ride

NAME = "pretrained-ride"


def test_it_is_installed_with_its_recipe_and_is_not_a_crash_task_model():
    path = RIDE_PRETRAINED_MODELS[NAME]
    assert path.is_file() and NAME not in PRETRAINED_MODELS
    manifest = json.loads(settings_path(path).read_text())
    assert manifest["task"] == "ride-crash" and manifest["observe"] == "ride" and manifest["normalize_obs"] is True
    meta = json.loads(path.with_name("training_summary.json").read_text())
    assert meta["command"].startswith("python train.py") and "--export-pretrained pretrained-ride" in meta["command"]
    assert meta["env_id"] == RIDE_ENV_ID and meta["config"]["task"] == "ride-crash"
    assert meta["config"]["imitation_teacher"] == "ride-crash-switched-co+pretrained"
    assert meta["config"]["ride_env"] == {"vibration": {"preset": "helicopter"}}
    assert meta["selection"]["select_by"] == "validation" and meta["selection"]["num_timesteps"] >= 0
    # trained on v1's settled segments: its config is the shipped recipe's, every key but the run folder
    assert meta["config"]["segment_s"] == 6.0 and "ride_settle_s" not in meta["config"]["ride_env"]
    assert RideConfig().ride_settle_s == "auto"
    recipe_file = Path(agents_package.__file__).parent / "configs" / "ride-crash-compensated.toml"
    assert "agents/configs/ride-crash-compensated.toml" in meta["command"]
    recipe = TrainConfig.from_dict(tomllib.loads(recipe_file.read_text())).to_dict()
    assert {k: v for k, v in recipe.items() if k != "out"} == {k: v for k, v in meta["config"].items() if k != "out"}


def test_its_third_version_stays_loadable_with_its_recipe():
    old = RIDE_PRETRAINED_MODELS[NAME + "-v3"]
    assert old.is_file() and old != RIDE_PRETRAINED_MODELS[NAME]
    meta = json.loads(old.with_name("training_summary.json").read_text())
    assert meta["env_id"] == RIDE_ENV_ID and meta["config"]["segment_s"] == 6.0
    recipe_file = Path(agents_package.__file__).parent / "configs" / "ride-crash-settled.toml"
    recipe = TrainConfig.from_dict(tomllib.loads(recipe_file.read_text())).to_dict()
    assert {k: v for k, v in recipe.items() if k != "out"} == {k: v for k, v in meta["config"].items() if k != "out"}
    policy = resolve(NAME + "-v3")
    assert policy.observe == "ride" and policy.obs_rms.mean.shape == (60,)


def test_its_second_version_stays_loadable_and_was_made_on_v0():
    old = RIDE_PRETRAINED_MODELS[NAME + "-v2"]
    assert old.is_file() and old != RIDE_PRETRAINED_MODELS[NAME]
    meta = json.loads(old.with_name("training_summary.json").read_text())
    assert meta["env_id"] in RIDE_CRASH.compatible_env_ids and meta["config"]["segment_s"] == 3.0
    assert meta["config"]["ride_env"] == {"vibration": {"preset": "helicopter"}}
    policy = resolve(NAME + "-v2")
    assert policy.observe == "ride" and policy.obs_rms.mean.shape == (60,)


def test_its_first_version_stays_loadable_as_the_tones_presets_controller():
    old = RIDE_PRETRAINED_MODELS[NAME + "-v1"]
    assert old.is_file() and old != RIDE_PRETRAINED_MODELS[NAME]
    meta = json.loads(old.with_name("training_summary.json").read_text())
    assert meta["config"]["imitation_teacher"] == "ride-crash-switched+pretrained"
    assert not (meta["config"].get("ride_env") or {}).get("vibration")
    policy = resolve(NAME + "-v1")
    assert policy.observe == "ride" and policy.obs_rms.mean.shape == (60,)


def test_it_loads_as_a_ride_policy_by_every_route():
    for policy in (load_pretrained(NAME), resolve_policy(NAME), resolve(NAME)):
        assert policy.observe == "ride" and policy.obs_rms.mean.shape == (60,)
        assert not getattr(policy, "uses_scenario", False)


def test_it_flies_soft_and_responds_to_a_crash():
    scenarios = [{"occupant": "50M", "pulse": "paper"}, {"occupant": "5F", "pulse": "paper", "equipment_kg": 20.0}]
    out = run_ride(resolve(NAME), scenarios, crash_probability=1.0, segment_s=1.0, seed=3,
                   env_kwargs={"crash_time_range_s": (0.6, 0.7), "ride_settle_s": 0.3})
    assert not out["false_alarm"].any()
    assert np.all(np.isfinite(out["response_s"])) and np.all(out["response_s"] < 0.02)
    assert np.all(np.isfinite(out["lumbar_iarv_ratio"]))


def test_the_crash_tasks_evaluation_refuses_it(capsys):
    assert main(["evaluate", "--policy", NAME, "--occupants", "50M", "--pulses", "paper", "--equipment", "0",
                 "--no-oracle"]) == 2
    assert "crashseat ride" in capsys.readouterr().err


def test_an_unknown_shipped_name_lists_it():
    with pytest.raises(ValueError, match="pretrained-ride"):
        load_pretrained("ride")
