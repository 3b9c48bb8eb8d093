"""``EnvConfig``: every argument of the crash-seat environments, typed, defaulted and validated in one place.

This module owns the environments' configuration: the scenario (occupant,
equipment, seat, pulse, absorber, leg, MR lag, randomisation) and the task
settings (step, episode length, action and observation modes, sensor noise
and delay, reward weights, termination, rendering) and the simulator's backend.  A config is frozen and
checked when it is made, so a bad value fails with its name before any
simulator is built; :meth:`EnvConfig.replace` gives a changed copy.  The
environments (:mod:`crashseat_env.envs.env`) take one, or the same names as
keyword arguments, which ``gym.make`` passes.  The per-system scenario values
(a list of one value per system) are checked against the number of systems
when the env is built.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

from . import task
from crashseat_env.common.checks import finite_number
from crashseat_env.physics.params import DEFAULT_SEAT_MASS_KG
from crashseat_env.physics.rollout import BACKENDS, DEFAULT_BACKEND
from .scenarios import RANDOMIZE_SAMPLINGS, check_randomize

ACTION_SPACES = ("normalized", "newtons")
RENDER_MODES = ("rgb_array", "human")
DEFAULT_MAX_EPISODE_S = 0.25
MAX_EPISODE_S_LIMIT = 10.0
#: The keys of :data:`EnvConfig` that describe a system's scenario (each a scalar or one value per system).
SCENARIO_FIELDS = ("occupant", "equipment_kg", "seat_mass_kg", "pulse", "absorber", "leg", "mr_lag_s")


def _whole(name: str, value, low: int, high: int | None = None) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low \
            or (high is not None and value > high):
        what = f"an integer in [{low}, {high}]" if high is not None else "a positive integer"
        raise ValueError(f"{name} must be {what}, got {value!r}")
    return int(value)


@dataclass(frozen=True)
class EnvConfig:
    """The arguments of :class:`~crashseat_env.envs.env.CrashSeatVectorEnv` and
    :class:`~crashseat_env.envs.env.CrashSeatEnv` (their docstring says what each does).

    >>> cfg = EnvConfig(occupant="95M", randomize=True)
    >>> cfg.replace(sensor_noise_std=0.01).sensor_noise_std
    0.01
    """

    # scenario: each a scalar or one value per system
    occupant: Any = "50M"
    equipment_kg: Any = 0.0
    seat_mass_kg: Any = DEFAULT_SEAT_MASS_KG
    pulse: Any = "paper"
    absorber: Any = "mrea"
    leg: Any = "coupled"
    mr_lag_s: Any = 0.0
    # randomisation of later episodes
    randomize: Any = None
    randomize_sampling: str = "uniform"
    randomize_resolution: Any = None
    # task
    dt: float = 1e-3
    max_episode_s: float | None = None
    max_episode_steps: int | None = None
    action_space: str = "normalized"
    observe: str = "basic"
    sensor_noise_std: float = 0.0
    sensor_delay_steps: int = 0
    reward_weights: Any = None
    terminate_on_end_stop_mps: float | None = None
    render_mode: str | None = None
    render_speed: float = 1.0
    # the simulator step: "numba" (the compiled kernel, the default) or "numpy" (the reference; bit for bit the same)
    backend: str = DEFAULT_BACKEND
    #: the observation modes and the reward weights' type of the task (the ride task's config changes them)
    OBSERVE_MODES: ClassVar[tuple] = task.OBSERVE_MODES
    WEIGHTS: ClassVar[type] = task.RewardWeights
    #: the checked randomisation ranges and reward weights (derived, not arguments)
    randomize_ranges: dict = field(init=False, repr=False, compare=False)
    weights: task.RewardWeights = field(init=False, repr=False, compare=False)

    def __post_init__(self):
        if self.action_space not in ACTION_SPACES:
            raise ValueError(f"action_space must be one of {ACTION_SPACES}, got {self.action_space!r}")
        if self.observe not in self.OBSERVE_MODES:
            raise ValueError(f"observe must be one of {self.OBSERVE_MODES}, got {self.observe!r}")
        if self.render_mode is not None and self.render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {list(RENDER_MODES)} or None, got {self.render_mode!r}")
        rs = self.render_speed
        if isinstance(rs, bool) or not isinstance(rs, (int, float, np.integer, np.floating)) \
                or not (np.isfinite(rs) and 0 < rs <= 100):
            raise ValueError(f"render_speed must be a number in (0, 100] (1 = real time), got {rs!r}")
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        dt = finite_number("dt", self.dt, strictly_positive=True)
        if self.max_episode_steps is not None:
            _whole("max_episode_steps", self.max_episode_steps, 1)     # a positive integer
        length = self.episode_s
        finite_number("max_episode_s", length, strictly_positive=True)
        if length > MAX_EPISODE_S_LIMIT:
            raise ValueError(f"max_episode_s must be at most {MAX_EPISODE_S_LIMIT:g} s, got {length!r}")
        if length < dt:
            raise ValueError(f"max_episode_s must be at least one control step (dt = {dt:g} s), "
                             f"got {length!r}")
        finite_number("sensor_noise_std", self.sensor_noise_std, non_negative=True)
        _whole("sensor_delay_steps", self.sensor_delay_steps, 0, 1000)
        if self.terminate_on_end_stop_mps is not None:
            finite_number("terminate_on_end_stop_mps", self.terminate_on_end_stop_mps, strictly_positive=True)
        if self.randomize_sampling not in RANDOMIZE_SAMPLINGS:
            raise ValueError(f"randomize_sampling must be one of {RANDOMIZE_SAMPLINGS}, "
                             f"got {self.randomize_sampling!r}")
        object.__setattr__(self, "randomize_ranges", check_randomize(self.randomize))
        object.__setattr__(self, "weights", self.WEIGHTS.from_dict(self.reward_weights))

    # ------------------------------------------------------------------ derived --
    @property
    def episode_s(self) -> float:
        """The episode length (s): ``max_episode_s``, else ``max_episode_steps`` x ``dt``, else 0.25 s.
        An explicit ``max_episode_s`` wins, as ``gym.make_vec`` passes the registered steps every time."""
        if self.max_episode_s is not None:
            return self.max_episode_s
        if self.max_episode_steps is not None:
            return int(self.max_episode_steps) * float(self.dt)
        return DEFAULT_MAX_EPISODE_S

    @property
    def scenario(self) -> dict:
        """The scenario fields (each a scalar or one value per system)."""
        return {k: getattr(self, k) for k in SCENARIO_FIELDS}

    # ----------------------------------------------------------------- building --
    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The argument names, in order."""
        return tuple(f.name for f in dataclasses.fields(cls) if f.init)

    @classmethod
    def from_kwargs(cls, base: EnvConfig | None = None, **kwargs) -> EnvConfig:
        """``base`` (default: the defaults) with ``kwargs`` changed; an unknown name is a ``TypeError`` that
        lists the valid ones."""
        unknown = sorted(set(kwargs) - set(cls.names()))
        if unknown:
            raise TypeError(f"unknown argument(s) {unknown}; valid: {', '.join(cls.names())}")
        if base is None:
            return cls(**kwargs)
        if not isinstance(base, cls):
            article = "an" if cls.__name__[0] in "AEIOU" else "a"
            raise TypeError(f"config must be {article} {cls.__name__}, got {type(base).__name__}")
        return dataclasses.replace(base, **kwargs) if kwargs else base

    def replace(self, **changes) -> EnvConfig:
        """A copy with ``changes`` (validated)."""
        return type(self).from_kwargs(self, **changes)

    def to_kwargs(self) -> dict:
        """The arguments as a dict (what ``gym.make(..., **kwargs)`` takes)."""
        return {name: getattr(self, name) for name in self.names()}
