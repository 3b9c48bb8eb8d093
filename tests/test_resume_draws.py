"""``train.py --resume`` continues the training env's scenario draws where the checkpoint left them.

One tiny PPO run (4 systems, 64-step rollouts) is stopped with Ctrl-C after 2048 steps; each test resumes a copy
of it and looks at the env at the start of the resumed segment (after SB3's reset), then stops it again.
"""
import json
import shutil
import sys
from pathlib import Path

import pytest
from stable_baselines3.common.callbacks import BaseCallback

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from crashseat_env.agents import train  # noqa: E402 - the script's code (python train.py runs its main)
from crashseat_env.agents.pipeline import read_unit, settings_path  # noqa: E402

#: Seconds of training: outside the inner loop, as tests/test_train.py.
pytestmark = pytest.mark.slow

NUM_ENVS = 4
STOP_AT = 2048          # 512 steps of each system: two or more of its episodes (at most 250 steps each)


class StopAt(BaseCallback):
    """Ctrl-C once the run reaches ``steps`` (train.py then saves a checkpoint and exits 130)."""

    def __init__(self, steps: int):
        super().__init__()
        self.steps = steps

    def _on_step(self):
        if self.model.num_timesteps >= self.steps:
            raise KeyboardInterrupt
        return True


class Probe(BaseCallback):
    """The training env's draw state and scenarios at the start of a segment (SB3 has reset the env), then
    Ctrl-C at the first step."""

    def _on_training_start(self):
        self.steps_at_start = self.model.num_timesteps
        self.draws = self.training_env.env_method("draw_state")[0]
        self.scenarios = self.training_env.get_attr("scenarios")

    def _on_step(self):
        raise KeyboardInterrupt


@pytest.fixture(scope="module")
def interrupted_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs")
    cfg = out / "tiny.json"
    cfg.write_text(json.dumps({"algo_kwargs": {"n_steps": 64, "batch_size": 256, "n_epochs": 1}}))
    rc = train.main(["--config", str(cfg), "--total-timesteps", "4096", "--num-envs", str(NUM_ENVS),
                     "--eval-every", "100000", "--checkpoint-every", "100000", "--select-by", "iarv",
                     "--no-final-eval", "--out", str(out), "--name", "r"], callbacks=[StopAt(STOP_AT)])
    assert rc == 130
    return out / "r"


@pytest.fixture
def run(interrupted_run, tmp_path):
    """A copy of the interrupted run, for one test to resume."""
    copy = tmp_path / "r"
    shutil.copytree(interrupted_run, copy)
    return copy


def _config(run):
    return train.TrainConfig.from_dict(json.loads((run / "config.json").read_text()))


def _first_scenarios(venv):
    venv.reset()
    return venv.get_attr("scenarios")


def test_resume_continues_the_checkpoints_scenario_draws(run, capsys):
    _, _, manifest = read_unit(run / "checkpoint.zip")
    saved = manifest["draws"]
    assert manifest["num_timesteps"] >= STOP_AT
    assert len(saved["seeds"]) == len(saved["episodes"]) == NUM_ENVS
    assert min(saved["episodes"]) >= 1                       # every system is past its first episode
    assert "draws" not in json.loads((run / "checkpoint.json").read_text())   # the progress file stays small

    probe = Probe()
    assert train.main(["--resume", str(run), "--no-final-eval"], callbacks=[probe]) == 130
    assert "records no scenario draws" not in capsys.readouterr().err
    assert probe.steps_at_start == manifest["num_timesteps"]
    # the same seeds, each system one episode on: the episode in progress at the checkpoint is abandoned
    assert probe.draws == {"seeds": saved["seeds"], "episodes": [e + 1 for e in saved["episodes"]]}

    c = _config(run)
    fresh = _first_scenarios(train.make_env(c))              # what a resume that re-seeded would replay
    assert fresh != probe.scenarios
    assert probe.scenarios == _first_scenarios(train.make_env(c, draws=saved))
    # and the checkpoint saved at the next Ctrl-C records where the resumed segment stood
    assert read_unit(run / "checkpoint.zip")[2]["draws"] == probe.draws


def test_a_checkpoint_without_draws_resumes_from_episode_0_with_a_note(run, capsys):
    side = settings_path(run / "checkpoint.zip")
    manifest = json.loads(side.read_text())
    del manifest["draws"]                                     # as a checkpoint saved before draws were kept
    side.write_text(json.dumps(manifest))

    probe = Probe()
    assert train.main(["--resume", str(run), "--no-final-eval"], callbacks=[probe]) == 130
    err = capsys.readouterr().err
    assert "records no scenario draws" in err and "from episode 0 of seed 0" in err
    fresh = train.make_env(_config(run))
    assert probe.scenarios == _first_scenarios(fresh)
    assert probe.draws == fresh.env_method("draw_state")[0]
    assert probe.draws["episodes"] == [0] * NUM_ENVS


def test_a_draw_state_for_another_number_of_systems_is_refused_before_anything_is_written(run, capsys):
    side = settings_path(run / "checkpoint.zip")
    manifest = json.loads(side.read_text())
    manifest["draws"] = {key: values[:3] for key, values in manifest["draws"].items()}
    side.write_text(json.dumps(manifest))
    config_before = (run / "config.json").read_bytes()

    assert train.main(["--resume", str(run), "--no-final-eval", "--total-timesteps", "8192"]) == 2
    err = capsys.readouterr().err
    assert "scenario draws" in err and "4 integers" in err and "Traceback" not in err
    assert (run / "config.json").read_bytes() == config_before   # the larger budget was not recorded


def test_resume_takes_a_larger_budget_and_refuses_a_smaller_one():
    saved = train.TrainConfig.from_flat(total_timesteps=4096)
    assert saved.resumed({"total_timesteps": 8192, "seed": 0}).model.total_timesteps == 8192
    assert saved.model.total_timesteps == 4096                      # the saved config is not changed
    with pytest.raises(ValueError, match="--total-timesteps 1024 conflicts with the run's total_timesteps 4096"):
        saved.resumed({"total_timesteps": 1024})
    with pytest.raises(ValueError, match="--algo 'sac' conflicts with the run's algo 'ppo'"):
        saved.resumed({"algo": "sac"})
