"""Tests of cloning a causal teacher in DAgger rounds (agents/imitation.py's teacher path, train.py's
imitation_teacher / imitation_rounds)."""
from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from crashseat_env.agents import train  # noqa: E402 - the script's code (python train.py runs its main)
from crashseat_env.agents import warmstart  # noqa: E402

from crashseat_env.agents.config import TrainConfig  # noqa: E402
from crashseat_env.agents.imitation import (BOUND_MARGIN, command_to_action, phase_weights,  # noqa: E402
                                            teacher_demonstrations)
from crashseat_env.agents.pipeline import cubic_force_N  # noqa: E402
from crashseat_env.baselines.ride import RideCrashSwitched, RidePassive  # noqa: E402
from crashseat_env.evaluation.policy import CallablePolicy  # noqa: E402
from crashseat_env.envs.ride_env import CrashSeatRideVectorEnv  # noqa: E402
from crashseat_env.tasks.task import action_to_force_N  # noqa: E402

#: 0.6 s segments, every one with a crash at 0.5-0.55 s: a few hundred steps each.
SHORT_RIDE = {"segment_s": 0.6, "crash_probability": 1.0, "crash_time_range_s": (0.5, 0.55), "randomize": True,
              "ride_settle_s": 0.2}


def _detector():
    """A switched teacher whose crash mode commands a constant 6 kN (cheap; it reads the basic observation; the
    command as it is, no spring subtracted)."""
    crash = CallablePolicy(lambda obs: np.full(len(obs), 6000.0), name="six-kN")
    return RideCrashSwitched(crash, spring=None)


# ----------------------------------------------------------------------------- labels and weights
def test_commands_inside_the_range_invert_the_mapping_and_the_bounds_go_past_them():
    force = np.array([0.0, 1.0, 2500.0, 7500.0, 14999.0, 15000.0, 20000.0, -5.0])
    a = command_to_action(force, "absolute")
    np.testing.assert_allclose(action_to_force_N(a[1:5]), force[1:5], rtol=1e-12)
    assert a[0] == a[7] == -1.0 - BOUND_MARGIN and a[5] == a[6] == 1.0 + BOUND_MARGIN
    c = command_to_action(force, "cubic")
    np.testing.assert_allclose(cubic_force_N(c[1:5]), force[1:5], rtol=1e-9)
    assert c[0] == -1.0 - BOUND_MARGIN and c[5] == 1.0 + BOUND_MARGIN
    # past the bound is still the bound's force: the clone's mean there gives the teacher's command
    assert action_to_force_N(np.clip(a[0], -1, 1)) == 0.0 and cubic_force_N(c[0]) == 0.0
    with pytest.raises(ValueError, match="action_mapping 'relative'"):
        command_to_action(force, "relative")


def test_phase_weights_make_both_phases_weigh_the_same():
    phase = np.array([True] * 3 + [False] * 97)
    w = phase_weights(phase)
    assert w.mean() == pytest.approx(1.0)
    assert w[phase].sum() == pytest.approx(w[~phase].sum())
    np.testing.assert_array_equal(phase_weights(np.ones(5, dtype=bool)), np.ones(5))
    np.testing.assert_array_equal(phase_weights(np.zeros(4, dtype=bool)), np.ones(4))


# ----------------------------------------------------------------------------- demonstrations
def test_the_teacher_flies_round_zero_and_labels_its_own_commands():
    teacher = _detector()
    d = teacher_demonstrations(teacher, SHORT_RIDE, 3, seed=5, gamma=0.99, task="ride-crash")
    m = len(d["obs"])
    assert d["obs"].shape == (m, 12) and d["actions"].shape == d["returns"].shape == d["phase"].shape == (m,)
    assert 3 * 500 < m <= 3 * 600
    # flight: 0 N, cloned past the bound; crash mode: 6 kN
    np.testing.assert_allclose(d["actions"][~d["phase"]], -1.0 - BOUND_MARGIN)
    np.testing.assert_allclose(d["actions"][d["phase"]], command_to_action(6000.0), rtol=1e-6)
    assert 0 < d["phase"].sum() < m / 4          # it detected each crash, late in the segment
    assert np.all(d["returns"] <= 0.0) and d["returns"].min() < -0.01


def test_a_student_flies_later_rounds_while_the_teacher_labels_its_states():
    """With a passive student the recorded states are the passive seat's (compared with a replay of it),
    and the labels are still the teacher's: 6 kN once it detects the crash the student rides into."""
    d = teacher_demonstrations(_detector(), SHORT_RIDE, 2, seed=6, gamma=0.99, task="ride-crash",
                               student=RidePassive())
    env = CrashSeatRideVectorEnv(2, action_space="newtons", **SHORT_RIDE)
    obs, _ = env.reset(seed=6)
    flown = [obs]
    for _ in range(len(d["obs"]) // 2 - 1):
        obs, *_ = env.step(np.zeros((2, 1)))
        flown.append(obs)
    flown = np.array(flown, dtype=np.float32)          # (T, 2, 12); both episodes last the segment
    assert len(d["obs"]) == 2 * len(flown)
    np.testing.assert_array_equal(d["obs"], flown.reshape(-1, 12))
    assert d["phase"].any() and np.all(d["actions"][d["phase"]] > -1.0)       # labels: the teacher's crash mode
    teacher_flown = teacher_demonstrations(_detector(), SHORT_RIDE, 2, seed=6, gamma=0.99, task="ride-crash")
    assert d["mean_return"] < teacher_flown["mean_return"]        # the passive seat bottoms out


def test_flight_stride_keeps_every_kth_flight_step_and_every_crash_step():
    full = teacher_demonstrations(_detector(), SHORT_RIDE, 2, seed=7, gamma=0.99, task="ride-crash",
                                  history_lags=[2])
    thin = teacher_demonstrations(_detector(), SHORT_RIDE, 2, seed=7, gamma=0.99, task="ride-crash",
                                  history_lags=[2], flight_stride=5)
    assert full["obs"].shape[1] == 24
    assert thin["phase"].sum() == full["phase"].sum()
    n_flight = int((~full["phase"]).sum())
    assert abs(int((~thin["phase"]).sum()) - n_flight / 5) <= 2
    np.testing.assert_array_equal(thin["obs"][thin["phase"]], full["obs"][full["phase"]])
    # the normalisation statistics are those of every step flown, whatever the thinning
    x = full["obs"].astype(np.float64)
    np.testing.assert_allclose(full["obs_mean"], x.mean(axis=0), rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(full["obs_var"], x.var(axis=0), rtol=1e-6, atol=1e-12)
    assert full["obs_count"] == len(x)
    for key in ("obs_mean", "obs_var", "obs_count"):
        np.testing.assert_array_equal(thin[key], full[key])
    with pytest.raises(ValueError, match="flight_stride must be a positive integer"):
        teacher_demonstrations(_detector(), SHORT_RIDE, 2, seed=7, gamma=0.99, task="ride-crash", flight_stride=0)


def test_a_crash_task_teacher_without_phases_keeps_every_step():
    teacher = CallablePolicy(lambda obs: np.full(len(obs), 3000.0), name="three-kN")
    d = teacher_demonstrations(teacher, {"randomize": True}, 2, seed=1, gamma=0.99, flight_stride=4)
    assert d["phase"].all() and d["obs"].shape[1] == 10
    np.testing.assert_allclose(d["actions"], command_to_action(3000.0), rtol=1e-6)


# ----------------------------------------------------------------------------- config and train.py
@pytest.mark.parametrize("kwargs, words", [
    ({"task": "ride-crash", "imitation_scenarios": 4}, "needs an imitation_teacher"),
    ({"imitation_rounds": 3}, "imitation_rounds > 1 (DAgger) needs an imitation_teacher"),
    ({"imitation_rounds": 0}, "imitation_rounds"),
    ({"imitation_scenarios": 4, "imitation_teacher": "vlea", "action_mapping": "relative"}, "'relative' takes the oracle"),
    ({"imitation_teacher": 3}, "imitation_teacher must be a policy name"),
])
def test_bad_imitation_settings_are_clear_errors(kwargs, words):
    with pytest.raises(ValueError, match="config") as err:
        TrainConfig.from_flat(**kwargs)
    assert words in str(err.value)


def test_teacher_settings_are_kept_and_oracle_means_no_teacher():
    c = TrainConfig.from_flat(task="ride-crash", imitation_scenarios=4, imitation_teacher=" ride-crash-switched ",
                              imitation_rounds=3, action_mapping="cubic")
    assert c.imitation.imitation_teacher == "ride-crash-switched" and c.imitation.imitation_rounds == 3
    assert TrainConfig.from_dict(json.loads(json.dumps(c.to_dict()))) == c
    assert TrainConfig.from_flat(imitation_teacher="oracle").imitation.imitation_teacher == ""


@pytest.mark.parametrize("task, teacher, words", [
    ("ride-crash", "pretrained", "unknown ride controller"),
    ("crash", "ride-passive", "unknown policy"),
    ("crash", "constant-ideal", "not causal"),
])
def test_a_teacher_the_run_cannot_clone_is_refused(task, teacher, words):
    extra = {"segment_s": 0.6, "ride_env": {"ride_settle_s": 0.2}} if task == "ride-crash" else {}
    c = TrainConfig.from_flat(task=task, imitation_scenarios=2, imitation_teacher=teacher, **extra)
    with pytest.raises(ValueError, match=words):
        warmstart.teacher(c)


def test_a_teacher_reading_another_observation_is_refused():
    c = TrainConfig.from_flat(imitation_scenarios=2, imitation_teacher="vlea", observe="stopping")
    with pytest.raises(ValueError, match="reads the 'basic' observation; this run's policy reads 'stopping'"):
        warmstart.teacher(c)


@pytest.mark.slow
def test_train_py_clones_a_teacher_in_dagger_rounds_and_keeps_the_clone_as_a_candidate(tmp_path):
    cfg = tmp_path / "c.toml"
    cfg.write_text('task = "ride-crash"\nsegment_s = 0.6\nvalidation_scenarios = 4\nimitation_scenarios = 4\n'
                   'imitation_rounds = 2\nimitation_epochs = 2\nimitation_teacher = "ride-crash-switched"\n'
                   'history_lags = [2]\nnormalize_obs = true\n[ride_env]\ncrash_time_range_s = [0.5, 0.55]\n'
                   'ride_settle_s = 0.2\n'
                   '[algo_kwargs]\nn_steps = 64\nbatch_size = 256\n')
    rc = train.main(["--config", str(cfg), "--total-timesteps", "512", "--num-envs", "4", "--eval-every",
                     "100000", "--checkpoint-every", "100000", "--out", str(tmp_path), "--name", "dagger",
                     "--no-final-eval"])
    assert rc == 0
    run = tmp_path / "dagger"
    summary = json.loads((run / "imitation.json").read_text())
    assert summary["teacher"] == "ride-crash-switched" and summary["scenarios_per_round"] == 4
    assert [r["flown_by"] for r in summary["rounds"]] == ["teacher", "clone"]
    assert summary["rounds"][1]["samples"] > summary["rounds"][0]["samples"] > 100      # the rounds aggregate
    # the clone (step 0) was evaluated and kept: no later evaluation ran in 512 steps
    assert json.loads((run / "best_model.json").read_text())["num_timesteps"] == 0
