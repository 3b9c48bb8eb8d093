"""The model-predictive yardstick (baselines/mpc.py): causal, within the device's limits, no worse than passive,
deterministic, its observer tracks the body, its diagnostic twin reads the true state, its parameters are checked."""
import json

import numpy as np
import pytest

from crashseat_env.baselines import POLICY_NAMES, SENSOR_FEEDBACK, get_policy
from crashseat_env.baselines import mpc as mpc_mod
from crashseat_env.envs.env import CrashSeatVectorEnv
from crashseat_env.evaluation.evaluate import run_policy
from crashseat_env.physics.params import MR_MAX_FORCE_N, make_params
from crashseat_env.evaluation.policy import ScenarioView


def _play(policies, steps, occupant=("5F", "95M"), pulse=("paper", "severe"), observe="basic", views=None):
    """Feed the same observations to every policy; return each one's commands (steps, N)."""
    env = CrashSeatVectorEnv(len(occupant), occupant=list(occupant), pulse=list(pulse), action_space="newtons",
                             observe=observe)
    obs, _ = env.reset(seed=0)
    views = views or [None] * len(policies)
    out = [[] for _ in policies]
    for _ in range(steps):
        acts = [pol.act(obs, view) for pol, view in zip(policies, views)]
        for o, a in zip(out, acts):
            o.append(a)
        obs, *_ = env.step(acts[0][:, None])
    return [np.array(o) for o in out], env


def test_registered_as_its_own_yardstick_not_a_sensor_feedback_law():
    assert {"mpc", "mpc-true-state"} <= set(POLICY_NAMES)
    assert "mpc" not in SENSOR_FEEDBACK and "mpc-true-state" not in SENSOR_FEEDBACK
    pol, diag = get_policy("mpc"), get_policy("mpc-true-state")
    assert not pol.uses_scenario and pol.observe == "basic" and pol.name == "mpc"
    assert diag.observe == "full" and diag.name == "mpc-true-state"


@pytest.mark.slow
def test_causal_commands_do_not_depend_on_the_scenario():
    """Same observations, scenario withheld or a different scenario's parameters shown: the same commands."""
    a, b, c = (get_policy("mpc") for _ in range(3))
    env0 = CrashSeatVectorEnv(2, occupant=["5F", "95M"], pulse=["paper", "severe"])
    true_view = ScenarioView(env0.model.params, np.zeros(2), 1e-3)
    other = make_params(occupant=["95M", "5F"], pulse=["far27", "sled"], absorber="mrea", equipment_kg=[20.0, 0.0])
    wrong_view = ScenarioView(other, np.full(2, 0.05), 1e-3)
    (ca, cb, cc), _ = _play([a, b, c], 45, views=[None, true_view, wrong_view])
    np.testing.assert_array_equal(ca, cb)
    np.testing.assert_array_equal(ca, cc)
    assert np.all((ca >= 0) & (ca <= MR_MAX_FORCE_N))
    assert np.ptp(ca) > 1000.0                                 # it does control: the command moves


@pytest.mark.slow
def test_beats_passive_within_limits_and_is_deterministic():
    crash = [{"occupant": "50M", "pulse": "paper", "equipment_kg": 0.0}]
    passive = run_policy(get_policy("passive"), crash)["records"][0]
    first = run_policy(get_policy("mpc"), crash, record=True)
    second = run_policy(get_policy("mpc"), crash)["records"][0]
    rec = first["records"][0]
    assert rec["peak_lumbar_N"] <= passive["peak_lumbar_N"]
    assert not rec["end_stop_hit"]
    force = first["history"]["ea_force_N"]
    assert np.nanmax(np.abs(force)) <= MR_MAX_FORCE_N * (1 + 1e-9)
    assert rec == second


@pytest.mark.slow
def test_observer_tracks_the_body_from_the_seat_sensors():
    """Where the internal model is right (no equipment) the estimate is the body's state to a millimetre; 20 kg of
    equipment, which the seat-pan weight cannot tell from occupant, leaves the spine within 2 cm."""
    pol = get_policy("mpc")
    env = CrashSeatVectorEnv(3, occupant=["50M", "95M", "95M"], pulse=["paper", "severe", "severe"],
                             action_space="newtons", equipment_kg=[0.0, 0.0, 20.0])
    obs, _ = env.reset(seed=0)
    worst = np.zeros(3)
    for _ in range(80):
        a = pol.act(obs, None)
        est, true = np.asarray(pol._state.x), env._state.x        # both at the time of the observation
        worst = np.maximum(worst, np.abs(est[:, :4] - true[:, :4]).max(axis=1))   # head to pelvis
        obs, *_ = env.step(a[:, None])
    assert worst[0] < 1e-3 and worst[1] < 1e-3
    assert worst[2] < 0.02


@pytest.mark.slow
def test_the_diagnostic_reads_the_true_state_and_needs_the_full_observation():
    diag = get_policy("mpc-true-state")
    env = CrashSeatVectorEnv(2, occupant=["5F", "95M"], pulse=["paper", "severe"], action_space="newtons",
                             observe="full")
    obs, _ = env.reset(seed=0)
    for _ in range(40):
        cmds = diag.act(obs, None)
        assert np.all((cmds >= 0) & (cmds <= MR_MAX_FORCE_N))
        # its internal state is the body's true one (to the observation's float32 rounding)
        np.testing.assert_allclose(np.asarray(diag._state.x)[:, :12], env._state.x[:, :12], atol=1e-5)
        obs, *_ = env.step(cmds[:, None])
    basic = CrashSeatVectorEnv(1, occupant="50M", pulse="paper")
    obs, _ = basic.reset(seed=0)
    with pytest.raises(ValueError, match="full"):
        get_policy("mpc-true-state").act(obs, None)
    crash = [{"occupant": "50M", "pulse": "paper", "equipment_kg": 0.0}]
    rec = run_policy(diag, crash)["records"][0]
    assert rec["peak_lumbar_N"] <= run_policy(get_policy("passive"), crash)["records"][0]["peak_lumbar_N"]


@pytest.mark.slow
def test_a_system_that_starts_a_new_episode_is_planned_afresh():
    pol, fresh = get_policy("mpc"), get_policy("mpc")
    _play([pol], 120, occupant=("50M",), pulse=("paper",))
    (again, new), _ = _play([pol, fresh], 10, occupant=("50M",), pulse=("paper",))
    np.testing.assert_allclose(again, new)


@pytest.mark.parametrize("bad, name", [
    ({"horizon_s": -0.1}, "horizon_s"), ({"horizon_s": 0.004, "plan_dt_s": 0.005}, "horizon_s"),
    ({"levels": 1}, "levels"), ({"levels": 3.5}, "levels"), ({"margin_m": 0.5}, "margin_m"),
    ({"penalty": float("nan")}, "penalty"), ({"replan_every": 0}, "replan_every"),
    ({"forecast": "crystal-ball"}, "forecast"), ({"ramps_s": "fast"}, "ramps_s"), ({"ramps_s": [-1.0]}, "ramps_s"),
    ({"slopes_Nps": [1e9]}, "slopes_Nps"), ({"equipment_kg": True}, "equipment_kg"), ({"gain": 1.0}, "unknown"),
])
def test_bad_parameters_name_themselves(bad, name):
    with pytest.raises(ValueError, match=name):
        mpc_mod.MPC(**bad)


def test_bad_construction_and_tuned_file_errors(tmp_path):
    with pytest.raises(ValueError, match="dt_s"):
        mpc_mod.MPC(dt_s=0.5)
    with pytest.raises(ValueError, match="unknown MPC variant"):
        mpc_mod.tuned("mpc-oracle")
    with pytest.raises(ValueError, match="not found"):
        mpc_mod.tuned("mpc", tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(ValueError, match="malformed"):
        mpc_mod.tuned("mpc", tmp_path / "bad.json")


def test_occupant_estimate_inverts_the_seat_pan_weight():
    from crashseat_env.physics.dynamics import build_model

    p = make_params(occupant=["5F", "50M", "95M", 65.0], equipment_kg=[0.0, 0.0, 0.0, 0.0])
    w = build_model(p).static_load_N[:, 3]
    np.testing.assert_allclose(mpc_mod.occupant_from_weight(w), p.occupant_mass_kg, atol=0.3)


def test_shipped_parameters_come_from_the_command_and_load():
    data = json.loads(mpc_mod.TUNED_FILE.read_text())
    assert data["command"] == "python -m crashseat_env.baselines.tune_mpc" and not data["quick"]
    from crashseat_env.baselines import tune_mpc

    assert data["crashes"]["count"] == tune_mpc.TUNING_CRASHES
    pol = mpc_mod.tuned("mpc")
    for key, value in data["params"].items():
        got = pol.params[key]
        assert (list(got) if isinstance(got, tuple) else got) == value


def test_forecast_of_a_triangle_from_its_first_milliseconds():
    """Ten milliseconds into the paper pulse, the triangle forecast is that pulse to within a few g (whichever
    forecast the tuning chose)."""
    from crashseat_env.physics.pulses import get_pulse, pulse_accel

    from crashseat_env.baselines.base import decode

    pol = mpc_mod.tuned("mpc", forecast="triangle")
    env = CrashSeatVectorEnv(1, occupant="50M", pulse="paper", action_space="newtons")
    obs, _ = env.reset(seed=0)
    for _ in range(11):
        obs, *_ = env.step(pol.act(obs, None)[:, None])
    o = decode(np.asarray(obs, dtype=np.float64))
    pol._update_forecast_data(o, np.zeros(1, dtype=bool))     # what its next decision does first
    fc = pol.forecast(o)[0]
    paper = get_pulse("paper")
    s = pol._clock[0] + np.arange(fc.size) * pol.params["plan_dt_s"]
    true = pulse_accel(s, np.repeat(paper.accel_mps2[None], s.size, 0), np.full(s.size, paper.table_dt_s))
    assert np.abs(fc - true).max() < 5 * 9.81


def test_timing_reports_the_cost_per_decision_per_system():
    res = mpc_mod.timing(batch=(1, 2), decisions=4)
    assert set(res) == {1, 2}
    for r in res.values():
        assert 0 < r["mean_s_per_decision_per_system"] <= r["worst_s_per_decision_per_system"]


@pytest.mark.slow
def test_quick_tuning_writes_a_file_that_loads(tmp_path):
    from crashseat_env.baselines import tune_mpc

    out = tmp_path / "tuned.json"
    assert tune_mpc.main(["--quick", "--out", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["quick"] is True and data["tuned"] == ["margin_m"]
    assert data["score_value"] >= data["mean_iarv_ratio"]
    mpc_mod.tuned("mpc", out)
