"""The one episode runner (crashseat_env/evaluation/runner.py): summaries from each system's last step, no second
episode, the hooks see every step, and a policy that does not declare ``uses_scenario`` never sees the parameters."""
from __future__ import annotations

import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

from crashseat_env.envs.env import CrashSeatVectorEnv
from crashseat_env.evaluation.policy import WITHHELD, CallablePolicy, Policy, PolicyError, ScenarioWithheld
from crashseat_env.envs.ride_env import CrashSeatRideVectorEnv
from crashseat_env.evaluation.runner import play

#: 0 N on the severe pulse ends its episode at step 58; 9 kN from then on ends its second episode (another peak)
#: some 85 steps later; 6 kN on the far27 pulse ends at step 149: the first system runs through a whole second
#: episode before the second system's ends.


def forces(k):
    return np.array([0.0 if k < 60 else 9000.0, 6000.0])


def _env(**kw):
    return CrashSeatVectorEnv(2, occupant="50M", pulse=["severe", "far27"], action_space="newtons", max_episode_s=0.25,
                              terminate_on_end_stop_mps=0.1, autoreset_mode=AutoresetMode.NEXT_STEP, **kw)


def _by_hand(seed=0):
    """The same episodes stepped by hand: each system's info at its first end, its step, and the step count."""
    env = _env()
    env.reset(seed=seed)
    first_end, end_step, infos, rewards, ends = {}, {}, [], [], []
    k = 0
    while len(end_step) < 2:
        _, reward, term, trunc, info = env.step(forces(k)[:, None])
        infos.append(info)
        rewards.append(reward)
        ends.append(term | trunc)
        for i in np.nonzero(term | trunc)[0]:
            if int(i) not in end_step:
                end_step[int(i)] = k
                first_end[int(i)] = {f: info[f][i] for f in env.SUMMARY_FIELDS}
        k += 1
    return env, first_end, end_step, infos, rewards, np.array(ends)


def test_summaries_are_each_systems_last_step_and_no_second_episode():
    env, first_end, end_step, infos, rewards, ends = _by_hand()
    assert end_step[0] < end_step[1]                          # the severe crash ends early, on the end-stop
    second = end_step[0] + 1 + int(np.argmax(ends[end_step[0] + 1:, 0]))
    assert ends[end_step[0] + 1:, 0].any() and second < end_step[1]      # ... and ends again before the other
    assert infos[second]["peak_lumbar_N"][0] != first_end[0]["peak_lumbar_N"]
    seen = []
    live_seen = []
    obs, _ = (e := _env()).reset(seed=0)
    calls = []
    schedule = CallablePolicy(lambda o: calls.append(1) or forces(len(calls) - 1), name="schedule")
    played = play(e, schedule, obs, history=("lumbar_N", "reward"),
                  on_command=lambda o, f, v, live: live_seen.append(live.copy()),
                  observer=lambda env, ended: seen.append(ended.copy()))
    assert played.steps == end_step[1] + 1 == len(seen) == len(live_seen)
    for i in (0, 1):
        for f in env.SUMMARY_FIELDS:
            assert played.summary[f][i] == float(first_end[i][f]), (i, f)         # bit for bit
        ret = sum(float(r[i]) for r in rewards[:end_step[i] + 1])
        assert played.returns[i] == pytest.approx(ret, rel=1e-12)
    # system 0 ran into (and through) its second episode while system 1 finished: its summary is the first's
    assert played.summary["peak_lumbar_N"][0] == first_end[0]["peak_lumbar_N"] and played.summary["end_stop_hit"][0]
    hist = played.history["lumbar_N"]
    assert hist.shape == (played.steps, 2)
    assert np.isfinite(hist[:end_step[0] + 1, 0]).all() and np.isnan(hist[end_step[0] + 1:, 0]).all()
    assert np.array_equal(hist[:, 1], [info["lumbar_N"][1] for info in infos])
    assert np.nansum(played.history["reward"], axis=0) == pytest.approx(played.returns, rel=1e-12)
    # the observer sees every step, with the systems ended by then; on_command the ones still live before it
    assert [bool(s[0]) for s in seen] == [k >= end_step[0] for k in range(played.steps)]
    assert seen[-1].all() and live_seen[0].all()
    assert [bool(s[0]) for s in live_seen] == [k <= end_step[0] for k in range(played.steps)]


def test_the_ride_env_runs_too_with_its_own_summary():
    env = CrashSeatRideVectorEnv(2, action_space="newtons", segment_s=1.0, ride_settle_s=0.3, crash_probability=1.0,
                                 autoreset_mode=AutoresetMode.NEXT_STEP)
    obs, _ = env.reset(seed=3)
    played = play(env, CallablePolicy(lambda o: np.zeros(o.shape[0])), obs, clip_to_device=True)
    assert set(played.summary) == set(env.SUMMARY_FIELDS) and played.summary["crash"].all()


class Peek(Policy):
    name = "peek"

    def act(self, obs, scenario):
        return np.full(obs.shape[0], float(scenario.params.pulse_peak_g[0]))


class Blind(Policy):
    """Declares nothing and keeps what it was handed as the parameters."""

    name = "blind"

    def reset(self, scenario):
        self.views = [scenario.params]

    def act(self, obs, scenario):
        self.views.append(scenario.params)
        return np.full(obs.shape[0], 3000.0)


class Declared(Policy):
    name = "declared"
    uses_scenario = True

    def reset(self, scenario):
        self.seen = scenario.params

    def act(self, obs, scenario):
        assert scenario.params is self.seen
        return np.full(obs.shape[0], 1000.0 * float(scenario.params.pulse_peak_g[0]))


def test_a_policy_that_does_not_declare_uses_scenario_is_refused_the_parameters():
    env = _env()
    obs, _ = env.reset(seed=0)
    with pytest.raises(PolicyError, match="withheld") as err:
        play(env, Peek(), obs)
    assert "'peek'" in str(err.value) and "\n" not in str(err.value)
    env = _env()
    obs, _ = env.reset(seed=0)
    pol = Declared()
    play(env, pol, obs)                                         # the declaring one reads a read-only copy
    assert pol.seen is not env.model.params and not pol.seen.pulse_peak_g.flags.writeable
    env = _env()
    obs, _ = env.reset(seed=0)
    pol = Blind()
    play(env, pol, obs)                                         # reset and every call: withheld
    assert pol.views and all(p is WITHHELD for p in pol.views)
    with pytest.raises(ScenarioWithheld):
        pol.views[0].occupant_mass_kg


def test_only_next_step_autoreset():
    env = CrashSeatVectorEnv(1, action_space="newtons", autoreset_mode=AutoresetMode.SAME_STEP)
    obs, _ = env.reset(seed=0)
    with pytest.raises(ValueError, match="next-step autoreset"):
        play(env, CallablePolicy(lambda o: np.zeros(1)), obs)


class RidePeek(Peek):
    """A ride controller that reads the scenario without declaring it."""

    name = "ride-peek"
    observe = "ride"


SHORT_RIDE = {"segment_s": 0.6, "crash_time_range_s": (0.5, 0.55), "ride_settle_s": 0.2}


def _ride_validation(policy):
    from crashseat_env.agents.callbacks import ride_validation
    from crashseat_env.agents.config import TrainConfig

    return ride_validation(policy, TrainConfig.from_flat(task="ride-crash", segment_s=0.6, validation_scenarios=2,
                                                         ride_env={"ride_settle_s": 0.2}))


def _teacher(policy, student=None):
    from crashseat_env.agents.imitation import teacher_demonstrations

    return teacher_demonstrations(policy, SHORT_RIDE, 2, seed=0, gamma=0.99, task="ride-crash", student=student)


@pytest.mark.parametrize("loop", [
    lambda p: __import__("crashseat_env.reports.ride_results", fromlist=["run_ride"]).run_ride(
        p, [{"occupant": "50M", "pulse": "paper"}], crash_probability=1.0, segment_s=0.6, seed=0,
        env_kwargs={"ride_settle_s": 0.2}),
    _ride_validation,
    _teacher,
    lambda p: _teacher(p, student=CallablePolicy(lambda o: np.zeros(o.shape[0]), name="zero")),
], ids=["run_ride", "ride_validation", "teacher", "teacher-beside-a-student"])
def test_every_loop_withholds_the_parameters_from_a_policy_that_does_not_declare_it(loop):
    with pytest.raises(PolicyError, match="'ride-peek' raised ScenarioWithheld"):
        loop(RidePeek())
