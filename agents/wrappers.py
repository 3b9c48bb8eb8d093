"""Training-side wrappers of the SB3 vector env (``crashseat_env.make_sb3_vec_env``).

This module owns :class:`ActionRepeat`: the agent decides every ``k`` control
steps and its command is held in between (the ``frame_skip`` of MuJoCo and
Atari setups).  It shortens the decision horizon from 250 to 250 / k steps
and makes exploration noise act for k ms instead of 1 ms, which the body's
dynamics would otherwise filter away.  A model trained with it is evaluated
with the same hold (:class:`agents.policy.SB3Policy` reads ``action_repeat``
from the model's sidecar file), so training and evaluation agree.
"""
from __future__ import annotations

import numpy as np
from stable_baselines3.common.vec_env import VecEnvWrapper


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
