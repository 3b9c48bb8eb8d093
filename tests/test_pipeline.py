"""agents/pipeline.py: one control pipeline for training and evaluation, saved units of model, plain statistics
and manifest, and loading that never unpickles statistics unless asked to."""
from __future__ import annotations

import json
import os
import pickle
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from stable_baselines3 import PPO
from stable_baselines3.common.vec_env import VecEnvWrapper, VecNormalize

from crashseat_env import make_sb3_vec_env
from crashseat_env.agents import PRETRAINED_MODELS, load_pretrained, load_sb3_policy
from crashseat_env.agents.pipeline import (ControlPipeline, ObsStats, convert_vecnormalize_pickle, copy_unit,
                                           read_unit, settings_path, stats_path)
from crashseat_env.agents.wrappers import ActionRepeat, History, RelativeAction
from crashseat_env.evaluation.policy import ScenarioView

ROOT = Path(__file__).resolve().parents[1]
PIPE = ControlPipeline(history_lags=(2,), normalize_obs=True)


@pytest.fixture(scope="module")
def unit(tmp_path_factory):
    """A small PPO model with normalisation statistics, saved as a unit."""
    folder = tmp_path_factory.mktemp("unit")
    venv = PIPE.wrap(make_sb3_vec_env(4, max_episode_s=0.02))
    model = PPO("MlpPolicy", venv, n_steps=16, batch_size=64, device="cpu", seed=0)
    venv.reset()
    for _ in range(5):
        venv.step(np.zeros((4, 1), np.float32))
    PIPE.save(model, folder / "m.zip", {"note": "kept"})
    return folder / "m.zip"


def _actions(policy, steps=4):
    policy.reset(None)
    rng = np.random.default_rng(0)
    return np.array([policy.act(rng.uniform(-0.9, 0.9, (3, 10)).astype(np.float32),
                                ScenarioView(None, np.full(3, k * 1e-3), 1e-3)) for k in range(steps)])


def _copy(unit_path: Path, folder: Path) -> Path:
    folder.mkdir()
    for f in (unit_path, stats_path(unit_path), settings_path(unit_path)):
        (folder / f.name).write_bytes(f.read_bytes())
    return folder / unit_path.name


def test_the_pipeline_builds_the_training_stack_in_its_one_order():
    venv = ControlPipeline(action_mapping="relative", action_repeat=2, history_lags=(1,), normalize_obs=True).wrap(
        make_sb3_vec_env(2, max_episode_s=0.02))
    kinds = []
    while isinstance(venv, VecEnvWrapper):
        kinds.append(type(venv))
        venv = venv.venv
    assert kinds == [VecNormalize, History, ActionRepeat, RelativeAction]
    assert ControlPipeline().wrap(make_sb3_vec_env(2)).__class__.__name__ == "CrashSeatSB3VecEnv"
    with pytest.raises(ValueError, match="action_repeat must be a positive integer"):
        ControlPipeline(action_repeat=0)


def test_a_unit_is_model_plain_statistics_and_a_manifest_written_last(unit):
    manifest = json.loads(settings_path(unit).read_text())
    assert manifest["normalize_obs"] is True and manifest["obs_stats"] == "m.obs_stats.json"
    assert manifest["history_lags"] == [2] and manifest["note"] == "kept"
    assert set(manifest["sha256"]) == {"m.zip", "m.obs_stats.json"}
    stats = ObsStats.read(stats_path(unit))
    assert stats.mean.shape == (20,) and stats.count > 1
    pol = load_sb3_policy(unit)
    assert pol.history_lags == (2,) and pol.obs_rms is not None
    pipeline, _, _ = read_unit(unit)
    assert pipeline == PIPE


def test_missing_statistics_are_an_error_naming_the_file(unit, tmp_path):
    path = _copy(unit, tmp_path / "c")
    stats_path(path).unlink()
    with pytest.raises(ValueError, match=r"trained with normalised observations but its statistics .*m\.obs_stats"
                                         r"\.json' are missing"):
        load_sb3_policy(path)


def test_a_unit_that_does_not_match_its_manifest_is_refused(unit, tmp_path):
    path = _copy(unit, tmp_path / "c")
    stats = json.loads(stats_path(path).read_text())
    stats["mean"][0] += 1.0                      # statistics of another save
    stats_path(path).write_text(json.dumps(stats))
    with pytest.raises(ValueError, match="does not match its manifest"):
        load_sb3_policy(path)


def test_statistics_given_explicitly_are_used(unit, tmp_path):
    path = _copy(unit, tmp_path / "c")
    elsewhere = tmp_path / "stats.json"
    stats_path(path).rename(elsewhere)
    settings_path(path).unlink()                 # a model copied without its manifest ...
    for f in (path,):
        assert f.is_file()
    with pytest.raises(ValueError, match="trained for observations of shape"):
        load_sb3_policy(path)                    # ... does not know its history
    m = json.loads(settings_path(unit).read_text())
    settings_path(path).write_text(json.dumps({k: m[k] for k in ("observe", "history_lags", "action_repeat",
                                                                  "action_mapping")}))
    np.testing.assert_array_equal(_actions(load_sb3_policy(path, stats=elsewhere)), _actions(load_sb3_policy(unit)))


class Payload:
    """A pickle that runs code when read."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def test_an_old_pickle_is_never_read_without_the_opt_in(unit, tmp_path):
    path = _copy(unit, tmp_path / "c")
    settings = json.loads(settings_path(path).read_text())
    legacy = {k: settings[k] for k in ("observe", "history_lags", "action_repeat", "action_mapping")}
    settings_path(path).write_text(json.dumps(legacy))           # a sidecar of the old train.py
    stats_path(path).unlink()
    marker = tmp_path / "ran"
    path.with_suffix(".vecnormalize.pkl").write_bytes(pickle.dumps(Payload(marker)))
    with pytest.raises(ValueError, match="only as a pickle.*convert-pickle"):
        load_sb3_policy(path)
    assert not marker.exists()
    with pytest.raises(ValueError, match="are a pickle, which runs code"):
        load_sb3_policy(path, stats=path.with_suffix(".vecnormalize.pkl"))
    assert not marker.exists()


def test_an_old_pickle_converts_once_to_the_same_actions(unit, tmp_path):
    path = _copy(unit, tmp_path / "c")
    want = _actions(load_sb3_policy(path))
    stats = ObsStats.read(stats_path(path))
    vn = VecNormalize(make_sb3_vec_env(1, observe="basic", max_episode_s=0.02))
    vn.observation_space = vn.observation_space.__class__(-np.inf, np.inf, (20,), np.float32)
    vn.obs_rms.mean, vn.obs_rms.var, vn.obs_rms.count = stats.mean, stats.var, stats.count
    vn.venv = None                               # pickle only the statistics, as VecNormalize.save does
    with open(path.with_suffix(".vecnormalize.pkl"), "wb") as fh:
        pickle.dump(vn, fh)
    settings = json.loads(settings_path(path).read_text())
    settings_path(path).write_text(json.dumps({k: settings[k] for k in ("observe", "history_lags")}))
    stats_path(path).unlink()
    np.testing.assert_array_equal(_actions(load_sb3_policy(path, allow_pickle=True)), want)
    assert convert_vecnormalize_pickle(path.with_suffix(".vecnormalize.pkl")) == stats_path(path)
    path.with_suffix(".vecnormalize.pkl").unlink()
    assert json.loads(settings_path(path).read_text())["obs_stats"] == "m.obs_stats.json"
    np.testing.assert_array_equal(_actions(load_sb3_policy(path)), want)


def test_copy_unit_renames_the_files_and_keeps_them_matching(unit, tmp_path):
    dest = tmp_path / "shipped" / "model.zip"
    dest.parent.mkdir()
    dest.with_suffix(".vecnormalize.pkl").write_bytes(b"stale")
    copy_unit(unit, dest)
    assert sorted(p.name for p in dest.parent.iterdir()) == ["model.crashseat.json", "model.obs_stats.json",
                                                             "model.zip"]
    assert set(json.loads(settings_path(dest).read_text())["sha256"]) == {"model.zip", "model.obs_stats.json"}
    np.testing.assert_array_equal(_actions(load_sb3_policy(dest)), _actions(load_sb3_policy(unit)))


@pytest.mark.parametrize("name", sorted(PRETRAINED_MODELS))
def test_the_shipped_models_load_from_plain_statistics_without_pickle(name, monkeypatch):
    import crashseat_env.agents.pipeline as pipeline

    monkeypatch.setattr(pipeline.pickle, "load", lambda *a, **k: pytest.fail("statistics were unpickled"))
    path = PRETRAINED_MODELS[name]
    manifest = json.loads(settings_path(path).read_text())
    assert manifest["normalize_obs"] is True and manifest["obs_stats"] == "model.obs_stats.json"
    assert load_pretrained(name).obs_rms.mean.shape == (50,)


@pytest.mark.slow
def test_the_conversion_command_runs_from_anywhere(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "crashseat_env.agents", "convert-pickle", str(tmp_path / "x.pkl"),
                           str(tmp_path / "x.json")], cwd=tmp_path, capture_output=True, text=True,
                          env=dict(os.environ, PYTHONPATH=str(ROOT)), timeout=120)
    assert proc.returncode == 2 and "could not be read" in proc.stderr and "Traceback" not in proc.stderr


def test_a_model_of_another_task_version_is_refused_unless_asked(tmp_path):
    import json
    import shutil

    from crashseat_env import ENV_ID
    from crashseat_env.agents import PRETRAINED_MODELS
    from crashseat_env.agents.pipeline import settings_digests, settings_path
    from crashseat_env.agents.policy import load_sb3_policy

    src = PRETRAINED_MODELS["pretrained"]
    for f in src.parent.glob("model.*"):
        shutil.copy(f, tmp_path / f.name)
    model = tmp_path / src.name
    side = settings_path(model)
    manifest = json.loads(side.read_text())
    manifest["env_id"] = "CrashSeat-v0"
    manifest["settings_sha256"] = settings_digests(manifest)     # as a model saved on CrashSeat-v0
    side.write_text(json.dumps(manifest))
    with pytest.raises(ValueError, match=f"trained on CrashSeat-v0, but this is {ENV_ID}"):
        load_sb3_policy(model)
    assert load_sb3_policy(model, allow_other_env=True) is not None
    manifest["env_id"] = ENV_ID
    manifest["settings_sha256"] = settings_digests(manifest)
    side.write_text(json.dumps(manifest))
    assert load_sb3_policy(model) is not None


def test_act_action_steps_the_default_env_as_act_steps_a_newton_env():
    import numpy as np

    from crashseat_env.agents import load_pretrained
    from crashseat_env.envs.env import CrashSeatVectorEnv
    from crashseat_env.evaluation.policy import ScenarioView

    traces = {}
    for mode in ("normalized", "newtons"):
        pol = load_pretrained()
        env = CrashSeatVectorEnv(3, occupant=["5F", "50M", "95M"], action_space=mode)
        obs, _ = env.reset(seed=0)
        pol.reset(None)
        out = []
        for _ in range(40):
            view = ScenarioView(env.model.params, env.time_s, env.dt)
            a = pol.act_action(obs, view) if mode == "normalized" else pol.act(obs, view)[:, None]
            assert a.shape == (3, 1) and (mode == "newtons" or np.all(np.abs(a) <= 1.0))
            obs, *_ = env.step(a)
            out.append(env._out.ea_force_N.copy())
        traces[mode] = np.array(out)
    np.testing.assert_allclose(traces["normalized"], traces["newtons"], rtol=0, atol=0.05)   # float32 action
