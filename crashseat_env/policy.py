"""The one policy interface every controller goes through (baselines, SB3 models, user callables).

This module owns the interface; ``baselines/`` implements controllers with it,
``agents/`` wraps trained models in it, and :mod:`crashseat_env.evaluate`
runs any of them.

A policy maps a batch of observations ``obs`` (N, d) of the native vector env
(``observe="basic"``, see :mod:`crashseat_env.task`) to MREA force commands in
newtons (N,).  Scenario-aware controllers (``uses_scenario = True``: the
constant-ideal force and the oracle) also read the batch's scenario, a
:class:`ScenarioView` of the simulator's per-system parameters and clock;
all others must only use ``obs``.  ``absorber`` says which absorber the policy
drives: ``"mrea"`` (commands matter) or ``"passive"`` (the fixed-load EA).
``observe`` names the observation mode it reads (``"basic"``, or ``"full"``
for a learned policy trained on the body's internal state as well).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .params import SimParams
from .task import BASIC_OBS

_SCALES = {name: scale for name, scale in BASIC_OBS}


@dataclass(frozen=True)
class ScenarioView:
    """What a scenario-aware policy may know: every system's parameters, its time and the control step."""

    params: SimParams
    t_s: np.ndarray
    dt: float


def decode(obs: np.ndarray) -> dict:
    """The basic observation in SI units: stroke_m, stroke_rate_mps, seat_velocity_mps, seat_acceleration_mps2,
    floor_velocity_mps, floor_acceleration_mps2, damper_force_N, time_s, seat_pan_weight_N, impact_floor_velocity_mps."""
    obs = np.asarray(obs, dtype=np.float64)
    names = ("stroke_m", "stroke_rate_mps", "seat_velocity_mps", "seat_acceleration_mps2", "floor_velocity_mps",
             "floor_acceleration_mps2", "damper_force_N", "time_s", "seat_pan_weight_N",
             "impact_floor_velocity_mps")
    return {n: obs[:, j] * BASIC_OBS[j][1] for j, n in enumerate(names)}


class Policy:
    """Base class: override :meth:`act` (and :meth:`reset` if the policy plans per episode)."""

    name = "policy"
    absorber = "mrea"
    uses_scenario = False
    observe = "basic"

    def reset(self, scenario: ScenarioView) -> None:
        """Called once per episode batch, before the first :meth:`act`."""

    def act(self, obs: np.ndarray, scenario: ScenarioView) -> np.ndarray:
        raise NotImplementedError


class CallablePolicy(Policy):
    """Wraps a user function ``f(obs (N, d)) -> force_N (N,)`` (or ``f(obs, scenario)`` with ``uses_scenario``)."""

    def __init__(self, fn, name: str | None = None, uses_scenario: bool = False):
        if not callable(fn):
            raise ValueError(f"policy must be callable, got {fn!r}")
        self.fn = fn
        self.name = name or getattr(fn, "__name__", "callable")
        self.uses_scenario = uses_scenario

    def act(self, obs, scenario):
        out = self.fn(obs, scenario) if self.uses_scenario else self.fn(obs)
        return np.asarray(out, dtype=np.float64).reshape(-1)
