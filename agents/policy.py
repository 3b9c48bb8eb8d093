"""A trained Stable-Baselines3 model as a :class:`crashseat_env.policy.Policy`.

This module owns loading a ``.zip`` model (PPO, SAC, TD3, A2C or DDPG), its
observation-normalisation statistics if they were saved beside it
(``<model>.vecnormalize.pkl`` or ``vecnormalize.pkl`` in the same folder),
its control settings (``<model>.crashseat.json``: ``action_repeat`` and
``observe``, ``history_lags`` and ``action_mapping``, written by ``train.py``), and checking that it was trained for this environment's spaces.
"""
from __future__ import annotations

import json
import pickle
import zipfile
from pathlib import Path

import numpy as np

from crashseat_env.params import MR_MAX_FORCE_N
from crashseat_env.policy import Policy
from crashseat_env.task import OBS_BOUND, OBSERVE_MODES, action_to_force_N, observation_size

ALGORITHMS = ("PPO", "SAC", "TD3", "A2C", "DDPG")
#: How a model's action becomes a force: ``absolute`` (0-15 kN across the action range) or ``relative``
#: (a multiple of each crash's reference force, :class:`crashseat_env.agents.wrappers.RelativeAction`).
ACTION_MAPPINGS = ("absolute", "relative")


def settings_path(model_path) -> Path:
    """The sidecar file with a model's control settings (``action_repeat``, ``observe``, ``history_lags``,
    ``action_mapping``)."""
    model_path = Path(model_path)
    return model_path.with_name(model_path.stem + ".crashseat.json")


def _stats_path(path: Path):
    for cand in (path.with_suffix(".vecnormalize.pkl"), path.parent / "vecnormalize.pkl"):
        if cand.is_file():
            return cand
    return None


class SB3Policy(Policy):
    """Deterministic actions of an SB3 model, mapped to newtons for the evaluation env."""

    uses_scenario = False
    absorber = "mrea"

    def __init__(self, model, obs_rms=None, clip_obs: float = 10.0, epsilon: float = 1e-8, name: str = "sb3",
                 action_repeat: int = 1, observe: str = "basic", history_lags=(), action_mapping: str = "absolute"):
        from .wrappers import ObsHistory, check_history_lags

        self.model = model
        self.observe = observe
        self.action_repeat = int(action_repeat)
        self.history_lags = check_history_lags(list(history_lags))
        self._history = ObsHistory(self.history_lags) if self.history_lags else None
        if action_mapping not in ACTION_MAPPINGS:
            raise ValueError(f"action_mapping must be one of {ACTION_MAPPINGS}, got {action_mapping!r}")
        self.action_mapping = action_mapping
        self._reference = None
        self._held = None
        self.obs_rms = obs_rms
        self.clip_obs, self.epsilon = clip_obs, epsilon
        self.name = name
        low = float(np.asarray(model.action_space.low).ravel()[0])
        high = float(np.asarray(model.action_space.high).ravel()[0])
        self.normalized = (low, high) == (-1.0, 1.0)

    def reset(self, scenario) -> None:
        self._held = None       # the next act() starts the episode: history and reference force too

    def act(self, obs, scenario):
        """The model's deterministic command; with ``action_repeat`` k it is re-decided only on steps
        0, k, 2k, ... of each system's episode (its clock in ``scenario``) and held in between.  With
        ``history_lags`` the model sees each system's observations of those earlier decisions too."""
        obs = np.asarray(obs)
        n = len(obs)
        if self.action_repeat == 1:
            decide = np.ones(n, dtype=bool)
        else:
            step = np.rint(np.asarray(scenario.t_s) / scenario.dt).astype(np.int64)
            decide = np.broadcast_to(step % self.action_repeat == 0, (n,)).copy()
        if self._held is None or self._held.shape != (n,):
            decide[:] = True
            self._held = np.zeros(n)
            if self.action_mapping == "relative":
                from .wrappers import reference_force_N

                self._reference = reference_force_N(obs)
            if self._history is not None:
                self._history.start(obs)
        elif self._history is not None:
            self._history.push(obs, decide)
        if decide.any():    # the model runs only on steps where some system re-decides
            x = obs if self._history is None else self._history.stacked()
            self._held[decide] = self._decide(x)[decide]
        return self._held.copy()

    def _decide(self, obs):
        x = np.asarray(obs, dtype=np.float32)
        if self.obs_rms is not None:
            x = np.clip((x - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon), -self.clip_obs,
                        self.clip_obs).astype(np.float32)
        action, _ = self.model.predict(x, deterministic=True)
        a = np.asarray(action, dtype=np.float64).reshape(len(x), -1)[:, 0]
        if self.action_mapping == "relative":
            from .wrappers import relative_force_N

            return relative_force_N(a, self._reference)
        if self.normalized:
            return action_to_force_N(a)
        return np.clip(a, 0.0, MR_MAX_FORCE_N)


def load_sb3_policy(path, observe: str | None = None, device: str = "cpu") -> SB3Policy:
    """Load ``path`` (.zip) as a policy; clear ``ValueError`` if missing, corrupt or trained for other spaces.

    ``observe`` (basic | full) defaults to the model's sidecar settings, else ``"basic"``.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model file {str(path)!r} does not exist")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"model file {str(path)!r} is not an SB3 .zip archive (corrupt or wrong file)")
    import stable_baselines3 as sb3

    errors = []
    model = None
    for algo in ALGORITHMS:
        try:
            model = getattr(sb3, algo).load(str(path), device=device)
            break
        except Exception as exc:  # noqa: BLE001 - try the next algorithm, report all at the end
            errors.append(f"{algo}: {type(exc).__name__}: {str(exc)[:120]}")
    if model is None:
        raise ValueError(f"could not load {str(path)!r} with any of {', '.join(ALGORITHMS)}: {'; '.join(errors)}")
    settings = _read_settings(path)
    if observe is None:
        observe = settings.get("observe", "basic")
    if observe not in OBSERVE_MODES:
        raise ValueError(f"observe must be one of {OBSERVE_MODES}, got {observe!r}")
    from .wrappers import check_history_lags

    try:
        history_lags = check_history_lags(settings.get("history_lags", []))
    except ValueError as exc:
        raise ValueError(f"model settings {str(settings_path(path))!r}: {exc}") from None
    want = (observation_size(observe) * (1 + len(history_lags)),)
    got = tuple(model.observation_space.shape)
    if got != want:
        raise ValueError(f"model {str(path)!r} was trained for observations of shape {got}; this environment "
                         f"(observe={observe!r}, history_lags={list(history_lags)}) gives {want}")
    if tuple(model.action_space.shape) != (1,):
        raise ValueError(f"model {str(path)!r} has action shape {tuple(model.action_space.shape)}; expected (1,)")
    low = float(np.asarray(model.action_space.low).ravel()[0])
    high = float(np.asarray(model.action_space.high).ravel()[0])
    if (low, high) not in ((-1.0, 1.0), (0.0, MR_MAX_FORCE_N)):
        raise ValueError(f"model {str(path)!r} has action bounds [{low}, {high}]; expected [-1, 1] or [0, 15000]")
    obs_rms, clip = None, OBS_BOUND
    stats = _stats_path(path)
    if stats is not None:
        try:
            with open(stats, "rb") as fh:
                vn = pickle.load(fh)
            obs_rms, clip = vn.obs_rms, float(getattr(vn, "clip_obs", OBS_BOUND))
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"normalisation statistics {str(stats)!r} could not be read: {exc}") from None
        if tuple(np.shape(obs_rms.mean)) != want:
            raise ValueError(f"normalisation statistics {str(stats)!r} have shape {np.shape(obs_rms.mean)}, "
                             f"expected {want}")
    action_repeat = settings.get("action_repeat", 1)
    if isinstance(action_repeat, bool) or not isinstance(action_repeat, int) or action_repeat < 1:
        raise ValueError(f"model settings {str(settings_path(path))!r}: action_repeat must be a positive integer, "
                         f"got {action_repeat!r}")
    mapping = settings.get("action_mapping", "absolute")
    if mapping not in ACTION_MAPPINGS:
        raise ValueError(f"model settings {str(settings_path(path))!r}: action_mapping must be one of "
                         f"{ACTION_MAPPINGS}, got {mapping!r}")
    return SB3Policy(model, obs_rms, clip, name=path.stem, action_repeat=action_repeat, observe=observe,
                     history_lags=history_lags, action_mapping=mapping)


def _read_settings(path: Path) -> dict:
    side = settings_path(path)
    if not side.is_file():
        return {}
    try:
        settings = json.loads(side.read_text())
    except ValueError as exc:
        raise ValueError(f"model settings {str(side)!r} could not be read: {exc}") from None
    if not isinstance(settings, dict):
        raise ValueError(f"model settings {str(side)!r} could not be read: expected a JSON object, got {settings!r}")
    return settings
