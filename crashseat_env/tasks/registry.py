"""The tasks as values: a :class:`Task` says everything one environment needs to run a task, and :data:`TASKS`
holds the two there are.

This module owns the registry of tasks and the observation stage.  A task is a frozen value, passed to the
environment as an argument (``CrashSeatVectorEnv(n, task=RIDE_CRASH)``), as gymnax and dm_control pass theirs:
its config type, its Gymnasium id, how an episode is prepared, what an agent sees (names and scales of the
observation), the reward with its terms and default weights, the termination and the episode summary.  The
functions are those of :mod:`crashseat_env.tasks.task` (the crash task) and :mod:`crashseat_env.tasks.ride_task` (the
ride-and-crash task); the environment (:mod:`crashseat_env.envs.env`) calls them and knows no task by name.

:data:`TASKS` maps a task's name to its value, and is the one place that tells the tasks apart by name
(:func:`get`); everything else reads the value.  It knows nothing of Gymnasium.

Every function of a task takes the task's per-system state first (what :attr:`Task.new_state` makes; the env
owns it) and returns what changed:

==============  ====================================================================================
``new_state``   ``(cfg, model) -> state`` for the model's systems
``prepare``     ``(state, cfg, model, sampler, idx, seeds, episodes, options)``: draw the next episode of
                systems ``idx`` (``sampler``: the env's :class:`~crashseat_env.tasks.scenarios.ScenarioSampler`)
                and put it into ``model``
``reset_rows``  ``(state, cfg, model, idx)``: put systems ``idx`` of ``state`` at an episode's start, in place
``observe``     ``(model, sim_state, outputs, mode) -> (n, d)``: the noise-free observation
``reward``      ``(state, weights, cfg, model, outputs) -> (reward, terms, state)``
``terminate``   ``(state, cfg, model, outputs, end_stop_limit_mps) -> (terminated, state)``
``summary``     ``(state, cfg, model, injury_summary) -> {key: (n,)}``: the episode summary so far
==============  ====================================================================================
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from . import ride_task, task
from .config import EnvConfig
from .ride_task import RideConfig


@dataclass(frozen=True)
class Task:
    """One task of the crash seat: everything the environment needs to run it (the module docstring lists the
    functions' signatures)."""

    name: str                       #: the key of :data:`TASKS` (and of a training config's ``task``)
    env_id: str                     #: the Gymnasium id registered for it (``crashseat_env/__init__.py``)
    config_type: type               #: its :class:`~crashseat_env.tasks.config.EnvConfig` (sub)class
    reward_terms: tuple             #: the reward terms of every step's info, in order
    summary_fields: tuple           #: the summary keys of an episode's last step
    #: True: an episode is one crash from the moment of impact, so the crash grids, the oracle bound and the
    #: score apply to it; False: a flight segment in which a crash may come (measured by ride_results)
    starts_at_impact: bool
    observation: Callable[[str], tuple]     #: observe mode -> ((name, scale), ...)
    observe: Callable
    model_params: Callable[[Any], dict]     #: cfg -> further make_params arguments shared by every system
    new_state: Callable
    prepare: Callable
    reset_rows: Callable
    reward: Callable
    terminate: Callable
    summary: Callable
    #: earlier registered ids whose controllers load on this one: the same observation, action and physics (their
    #: episodes or scoring differ: the env's version history says how)
    compatible_env_ids: tuple = ()

    @property
    def weights_type(self) -> type:
        """The type of its reward weights (their defaults are the task's)."""
        return self.config_type.WEIGHTS

    @property
    def default_weights(self):
        """Its default reward weights: the env's and a training run's unless a config says otherwise."""
        return self.weights_type()

    @property
    def observe_modes(self) -> tuple:
        return self.config_type.OBSERVE_MODES

    @property
    def default_observe(self) -> str:
        """The observe mode of its default config."""
        return {f.name: f for f in dataclasses.fields(self.config_type)}["observe"].default

    def observation_names(self, mode: str | None = None) -> tuple[str, ...]:
        return tuple(name for name, _ in self.observation(self.default_observe if mode is None else mode))

    def observation_size(self, mode: str | None = None) -> int:
        return len(self.observation_names(mode))

    def make_config(self, config=None, **kwargs):
        """Its config: ``config`` (default: the defaults) with ``kwargs`` changed, validated."""
        others = {t.config_type for t in TASKS.values()} - {self.config_type}
        if isinstance(config, EnvConfig) and (type(config) in others or not isinstance(config, self.config_type)):
            raise TypeError(f"config must be a {self.config_type.__name__} for task {self.name!r}, "
                            f"got {type(config).__name__}")
        return self.config_type.from_kwargs(config, **kwargs)       # refuses what is no config at all

    def __repr__(self) -> str:
        return f"Task({self.name!r})"

    def __reduce__(self):
        return get, (self.name,)            # a task pickles as its name: the registry's value on loading


class ObservationStage:
    """What an agent sees, as one stage: the task's noise-free observation (its names and scales), then the
    sensor noise (``sensor_noise_std``, counter-based: :func:`crashseat_env.tasks.task.add_sensor_noise`) and the
    delay line (``sensor_delay_steps``) of ``n`` systems.  The env owns one and calls it every step and reset."""

    def __init__(self, of: Task, cfg, n: int):
        self.mode = cfg.observe
        self.spec = of.observation(self.mode)
        self.names = tuple(name for name, _ in self.spec)
        self.size = len(self.spec)
        self.noise_std = float(cfg.sensor_noise_std)
        self.delay_steps = int(cfg.sensor_delay_steps)
        self.n = int(n)
        self._observe = of.observe
        #: the delay line, (delay_steps + 1, n, d), made at the first observation (None without a delay)
        self.buffer = None

    def _sensed(self, model, state, out, seeds, episodes, steps) -> np.ndarray:
        obs = self._observe(model, state, out, self.mode)
        if self.noise_std > 0:
            obs = task.add_sensor_noise(model, obs, self.noise_std, seeds, episodes, steps, self.mode)
        return obs

    def __call__(self, model, state, out, seeds, episodes, steps, fresh, only_fresh: bool = False) -> np.ndarray:
        """The observation (n, d) float32 of every system.  ``fresh`` systems (re)started their episode; with
        ``only_fresh`` the others' delay history is left untouched (their rows are then meaningless)."""
        obs = self._sensed(model, state, out, seeds, episodes, steps)
        if self.delay_steps:
            k = self.delay_steps + 1
            if self.buffer is None:
                self.buffer = np.repeat(obs[None], k, axis=0)
            # systems that (re)started fill their history with the first observation
            self.buffer[:, fresh] = obs[fresh][None]
            if not only_fresh:
                slot = steps % k
                self.buffer[slot, np.arange(self.n)] = obs
            obs = self.buffer[(steps - self.delay_steps) % k, np.arange(self.n)]
        return np.asarray(obs, dtype=np.float32, order="C")

    @property
    def started(self) -> bool:
        """Whether the delay line holds a history (always true without a delay)."""
        return not self.delay_steps or self.buffer is not None

    def rows(self, model, state, out, idx, seeds, episodes, steps) -> np.ndarray:
        """The first observation (len(idx), d) of systems ``idx`` (``model``, ``state`` and ``out`` their rows,
        ``seeds``, ``episodes``, ``steps`` theirs), which have just been reset: bitwise their rows of
        ``self(..., fresh=mask, only_fresh=True)``.  Needs :attr:`started`."""
        obs = self._sensed(model, state, out, seeds, episodes, steps)
        if self.delay_steps:
            k = self.delay_steps + 1
            self.buffer[:, idx] = obs[None]
            obs = self.buffer[(steps - self.delay_steps) % k, idx]
        return np.asarray(obs, dtype=np.float32, order="C")


# ------------------------------------------------------------------------------------------ the crash task
def _crash_observation(mode: str) -> tuple:
    """The crash task's observation of ``mode``: ((name, scale), ...)."""
    return task.BASIC_OBS + {"full": task.FULL_EXTRA_OBS, "stopping": task.STOPPING_OBS}.get(mode, ())


def _no_model_params(cfg) -> dict:
    return {}


def _ride_observation(mode: str) -> tuple:
    return ride_task.RIDE_OBS


def _crash_new_state(cfg, model) -> task.TaskState:
    return task.new_task_state(model)


def _crash_reset_rows(ts, cfg, model, idx) -> None:
    task.reset_task_rows(ts, model, idx)


def _crash_reward(ts, weights, cfg, model, out):
    return task.reward(weights, model, ts, out)


def _crash_terminate(ts, cfg, model, out, end_stop_limit_mps):
    return task.termination(model, ts, out, end_stop_limit_mps)


def _crash_summary(ts, cfg, model, summary) -> dict:
    return task.summary_arrays(summary, model)


#: The crash task (``CrashSeat-v1``): the seat strokes on its absorber from the moment of impact.
CRASH = Task(
    name="crash", env_id="CrashSeat-v1", config_type=EnvConfig, reward_terms=task.REWARD_TERMS,
    summary_fields=task.SUMMARY_FIELDS, starts_at_impact=True, observation=_crash_observation, observe=task.observe,
    model_params=_no_model_params, new_state=_crash_new_state, prepare=task.prepare_episode,
    reset_rows=_crash_reset_rows, reward=_crash_reward, terminate=_crash_terminate, summary=_crash_summary)

#: The ride-and-crash task (``CrashSeatRide-v1``): flight on the seat suspension, then maybe a crash.  v0 (3 s
#: segments, records from a fixed 0.5 s) had the same observation, action and physics, so its controllers load.
RIDE_CRASH = Task(
    name="ride-crash", env_id="CrashSeatRide-v1", compatible_env_ids=("CrashSeatRide-v0",), config_type=RideConfig,
    reward_terms=task.REWARD_TERMS + ride_task.RIDE_REWARD_TERMS,
    summary_fields=task.SUMMARY_FIELDS + ride_task.RIDE_SUMMARY_FIELDS, starts_at_impact=False,
    observation=_ride_observation,
    observe=ride_task.observe_ride, model_params=RideConfig.model_params, new_state=ride_task.new_state,
    prepare=ride_task.prepare_episode, reset_rows=ride_task.reset_rows, reward=ride_task.reward,
    terminate=ride_task.terminate, summary=ride_task.summary)

#: Every task by name: the one place that tells tasks apart by their name.
TASKS = {t.name: t for t in (CRASH, RIDE_CRASH)}
#: Every task's observation modes, in order.
OBSERVE_MODES = tuple(mode for t in TASKS.values() for mode in t.observe_modes)


def get(name) -> Task:
    """The task named ``name`` (a :class:`Task` is returned as it is); a ``ValueError`` lists the names."""
    if isinstance(name, Task):
        return name
    if isinstance(name, str) and name in TASKS:
        return TASKS[name]
    raise ValueError(f"task must be one of {list(TASKS)} (or a Task), got {name!r}")


def for_observe(mode: str) -> Task:
    """The task whose observation mode ``mode`` is (a ``ValueError`` lists every task's modes)."""
    for t in TASKS.values():
        if mode in t.observe_modes:
            return t
    raise ValueError(f"observe must be one of {list(OBSERVE_MODES)}, got {mode!r}")


def for_config(config) -> Task:
    """The task whose config type ``config`` is (the crash task for None or anything else, whose
    :meth:`Task.make_config` then says what is wrong with it)."""
    for t in TASKS.values():
        if type(config) is t.config_type:
            return t
    return CRASH
