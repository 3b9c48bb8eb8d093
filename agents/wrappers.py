"""Training-side wrappers of the SB3 vector env (``crashseat_env.make_sb3_vec_env``).

This module owns :class:`ActionRepeat`: the agent decides every ``k`` control
steps and its command is held in between (the ``frame_skip`` of MuJoCo and
Atari setups).  It shortens the decision horizon from 250 to 250 / k steps
and makes exploration noise act for k ms instead of 1 ms, which the body's
dynamics would otherwise filter away.  A model trained with it is evaluated
with the same hold (both are built by :class:`crashseat_env.agents.pipeline.ControlPipeline`, which is
saved with the model), so training and evaluation agree.
"""
from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper

from .transforms import (RELATIVE_CENTER, RELATIVE_SPAN, REFERENCE_TRAVEL_M, ObsHistory,  # noqa: F401 - re-exported
                         check_history_lags, cubic_force_N, force_to_cubic_action, reference_force_N, relative_force_N)


class ActionRepeat(VecEnvWrapper):
    """Apply each action for ``k`` consecutive steps of ``venv``; rewards are summed.

    A system whose episode ends at sub-step j < k reports that step's reward
    sum, ``done`` and its terminal info; the vector env has already reset it,
    and its new episode runs the remaining k - 1 - j sub-steps on the held
    command before the agent first sees it (an approximation at the first
    few milliseconds of that episode only, where the pulse has barely begun;
    those sub-steps' rewards are not counted).
    """

    def __init__(self, venv, k: int):
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise ValueError(f"action_repeat must be a positive integer, got {k!r}")
        super().__init__(venv)
        self.k = int(k)
        self._actions = None

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions) -> None:
        self._actions = actions

    def step_wait(self):
        n = self.num_envs
        reward = np.zeros(n, dtype=np.float32)
        done = np.zeros(n, dtype=bool)
        infos = [{} for _ in range(n)]
        obs = None
        for _ in range(self.k):
            self.venv.step_async(self._actions)
            obs_j, rew_j, done_j, infos_j = self.venv.step_wait()
            live = ~done
            reward += np.where(live, rew_j, 0.0).astype(np.float32)
            for i in np.nonzero(live & done_j)[0]:
                infos[i] = infos_j[i]
            done |= done_j
            obs = obs_j
        return obs, reward, done, infos


class History(VecEnvWrapper):
    """Observations extended with the observations ``lags`` decisions ago (see :class:`ObsHistory`).

    A memoryless policy on the basic observation cannot see the body's
    internal motion; the recent past of the seat's measurements carries some of it.
    """

    def __init__(self, venv, lags):
        self.history = ObsHistory(lags)
        space = venv.observation_space
        reps = 1 + len(self.history.lags)
        from gymnasium import spaces

        super().__init__(venv, observation_space=spaces.Box(np.tile(space.low, reps), np.tile(space.high, reps),
                                                            dtype=space.dtype))

    def reset(self):
        obs = self.venv.reset()
        self.history.start(obs)
        return self.history.stacked()

    def step_wait(self):
        obs, reward, done, infos = self.venv.step_wait()
        self.history.push(obs)
        ended = [i for i in np.nonzero(done)[0] if infos[i].get("terminal_observation") is not None]
        if ended:
            last = obs.copy()
            for i in ended:
                last[i] = infos[i]["terminal_observation"]
            final = self.history.stacked(last)
            for i in ended:
                infos[i]["terminal_observation"] = final[i]
        if done.any():
            self.history.start(obs, done)
        return self.history.stacked(), reward, done, infos


class RelativeAction(VecEnvWrapper):
    """The agent's action in [-1, 1] scales each crash's reference force (:func:`reference_force_N`,
    latched at the episode's first observation) instead of spanning 0-15 kN.

    The same exploration noise is then the same fraction of the force for a 5th-percentile female in
    a mild crash as for a 95th-percentile male in a severe one.  Wraps the bare SB3 vec env (normalised
    actions); :class:`crashseat_env.agents.pipeline.SB3Policy` applies the same mapping on evaluation.
    """

    def __init__(self, venv):
        super().__init__(venv)
        self._reference = None
        self._actions = None

    def reset(self):
        obs = self.venv.reset()
        self._reference = reference_force_N(obs)
        return obs

    def step_async(self, actions) -> None:
        from crashseat_env.tasks.task import force_to_action

        force = relative_force_N(actions, self._reference)
        self.venv.step_async(force_to_action(force).astype(np.float32)[:, None])

    def step_wait(self):
        obs, reward, done, infos = self.venv.step_wait()
        if done.any():
            self._reference = np.where(done, reference_force_N(obs), self._reference)
        return obs, reward, done, infos


class CubicAction(VecEnvWrapper):
    """The agent's action in [-1, 1] as the force :func:`cubic_force_N` (fine resolution near 0 N) instead of
    spanning 0-15 kN linearly.  Wraps the bare SB3 vec env (normalised actions) of either task;
    :class:`SB3Policy` applies the same mapping on evaluation."""

    def reset(self):
        return self.venv.reset()

    def step_async(self, actions) -> None:
        from crashseat_env.tasks.task import force_to_action

        force = cubic_force_N(np.asarray(actions).reshape(self.num_envs, -1)[:, 0])
        self.venv.step_async(force_to_action(force).astype(np.float32)[:, None])

    def step_wait(self):
        return self.venv.step_wait()
