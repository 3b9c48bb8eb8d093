"""Stable-Baselines3 adapter: one native :class:`CrashSeatVectorEnv` of a task
(:data:`crashseat_env.tasks.registry.TASKS`:
``task="crash"``, the default, or ``"ride-crash"``) as an SB3 ``VecEnv``.

This module owns the translation to SB3's conventions: same-step auto-reset
with ``terminal_observation``, ``TimeLimit.truncated``, per-episode
``episode`` statistics (``r``, ``l``, ``t``) so ``ep_rew_mean`` is logged
without a ``VecMonitor``, the env's per-step info keys (``t_s``, ``lumbar_N``,
``stroke_m``, ``ea_force_N`` and the reward terms; of the finished episode's
last step where one ended) in every step's info unless ``step_info=False``, the
injury summary in the last step's info, and ``seed`` / ``get_attr`` /
``set_attr`` / ``env_method``.  It is the envs' one tie to SB3: below it nothing imports SB3 (above it
``agents/``, ``sweep`` and ``bench/environment.py`` do).
"""
from __future__ import annotations

import time

import numpy as np
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from crashseat_env.tasks import registry as tasks
from .env import CrashSeatVectorEnv

#: The per-step info keys passed through to SB3's infos (``step_info=True``), before the task's reward terms.
STEP_INFO_KEYS = ("t_s", "lumbar_N", "stroke_m", "ea_force_N")


class CrashSeatSB3VecEnv(VecEnv):
    """``PPO("MlpPolicy", CrashSeatSB3VecEnv(1024, randomize=True))`` trains on one batched simulator."""

    def __init__(self, num_envs: int = 1, step_info: bool = True, task: str = "crash", **env_kwargs):
        if "autoreset_mode" in env_kwargs:
            raise TypeError("the SB3 adapter always uses same-step auto-reset; do not pass autoreset_mode")
        if not isinstance(step_info, bool):
            raise ValueError(f"step_info must be True or False, got {step_info!r}")
        the_task = tasks.get(task)
        self.step_info = step_info      # False: infos carry only the episode ends (a trainer's fast path)
        self.task = the_task.name
        self.venv = CrashSeatVectorEnv(num_envs, task=the_task, autoreset_mode=AutoresetMode.SAME_STEP,
                                       **env_kwargs)
        self.reward_terms = the_task.reward_terms
        self.step_info_keys = STEP_INFO_KEYS + tuple(self.reward_terms)
        super().__init__(num_envs, self.venv.single_observation_space, self.venv.single_action_space)
        self.render_mode = self.venv.render_mode
        self._actions = None
        self._seed = None
        self._options = {}
        self._ep_return = np.zeros(num_envs)
        self._ep_terms = np.zeros((num_envs, len(self.reward_terms)))
        self._ep_length = np.zeros(num_envs, dtype=np.int64)
        self._t0 = time.time()

    def reset(self):
        obs, _ = self.venv.reset(seed=self._seed, options=self._options)
        self._seed = None
        self._ep_return[:] = 0.0
        self._ep_terms[:] = 0.0
        self._ep_length[:] = 0
        self.reset_infos = [{} for _ in range(self.num_envs)]
        return obs

    def step_async(self, actions) -> None:
        a = np.asarray(actions)
        if a.size != self.num_envs:
            raise ValueError(f"actions must have one value per env ({self.num_envs}), got shape {a.shape}")
        self._actions = a.reshape(self.num_envs, 1)

    def step_wait(self):
        obs, rew, term, trunc, info = self.venv.step(self._actions)
        done = term | trunc
        self._ep_return += rew
        self._ep_length += 1
        final = info.get("final_info", {})
        for k, name in enumerate(self.reward_terms):
            self._ep_terms[:, k] += np.where(done, final[name], info[name]) if final else info[name]
        if self.step_info:
            keys = self.step_info_keys
            cols = [np.where(done, final[k], info[k]).tolist() if final else info[k].tolist() for k in keys]
            infos = [dict(zip(keys, vals)) for vals in zip(*cols)]
        else:
            infos = [{} for _ in range(self.num_envs)]
        if done.any():
            elapsed = round(time.time() - self._t0, 6)
            for i in np.nonzero(done)[0]:
                d = infos[i]
                d["terminal_observation"] = info["final_obs"][i]
                d["TimeLimit.truncated"] = bool(trunc[i] and not term[i])
                d["episode"] = {"r": float(self._ep_return[i]), "l": int(self._ep_length[i]), "t": elapsed}
                d["episode_reward_terms"] = dict(zip(self.reward_terms, self._ep_terms[i].tolist()))
                for key in self.venv.task.summary_fields:
                    if key in final:
                        d[key] = final[key][i].item()
            self._ep_return[done] = 0.0
            self._ep_terms[done] = 0.0
            self._ep_length[done] = 0
        return obs, rew.astype(np.float32), done, infos

    def close(self) -> None:
        self.venv.close()

    def seed(self, seed=None):
        """Seed the next ``reset()``: system i gets ``seed + i``."""
        if seed is not None and (isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0):
            raise ValueError(f"seed must be a non-negative integer or None, got {seed!r}")
        self._seed = seed
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def set_options(self, options=None) -> None:
        """Options for the next ``reset()`` (any scenario key of the env)."""
        from .env import RESET_OPTION_KEYS

        options = dict(options or {})
        unknown = sorted(set(options) - set(RESET_OPTION_KEYS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid: {', '.join(RESET_OPTION_KEYS)}")
        self._options = options

    def _indices(self, indices):
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return list(indices)

    def get_attr(self, attr_name: str, indices=None):
        idx = self._indices(indices)
        if attr_name in ("scenario", "scenarios"):
            scen = self.venv.scenarios
            return [scen[i] for i in idx]
        value = getattr(self.venv, attr_name)
        return [value for _ in idx]

    def set_attr(self, attr_name: str, value, indices=None) -> None:
        if indices is not None and len(self._indices(indices)) != self.num_envs:
            raise ValueError("set_attr acts on the whole batch (one simulator); pass indices=None")
        setattr(self.venv, attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs):
        """Call a method of the batched env once; batch-shaped results are split per env.

        ``reset`` goes through the adapter, so its episode statistics restart too.
        """
        idx = self._indices(indices)
        if method_name == "reset":
            if method_args or method_kwargs:
                raise ValueError("env_method('reset') takes no arguments; use seed() / set_options() first")
            obs = self.reset()
            return [obs[i] for i in idx]
        result = getattr(self.venv, method_name)(*method_args, **method_kwargs)
        if isinstance(result, np.ndarray) and result.shape[:1] == (self.num_envs,):
            return [result[i] for i in idx]
        return [result for _ in idx]

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False for _ in self._indices(indices)]

    def get_images(self):
        if self.venv.render_mode == "rgb_array":
            return list(self.venv.render())         # one frame per system (Gymnasium's vector convention)
        return [None] * self.num_envs
