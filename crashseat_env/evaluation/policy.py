"""The one policy interface every controller goes through (baselines, SB3 models, user callables).

This module owns the interface; ``baselines/`` implements controllers with it,
``agents/`` wraps trained models in it, and :func:`crashseat_env.evaluation.runner.play`
plays any of them (for :mod:`crashseat_env.evaluation.evaluate` and every other loop).

A policy maps a batch of observations ``obs`` (N, d) of the native vector env
(``observe="basic"``, see :mod:`crashseat_env.tasks.task`) to MREA force commands in
newtons (N,).  Every policy is handed a :class:`ScenarioView` beside ``obs``:
the batch's clock (each system's time and the control step).  Only
scenario-aware controllers (``uses_scenario = True``: the constant-ideal
force and the oracle) find the simulator's per-system parameters in it, as a
read-only copy (:func:`policy_view`); for every other policy they are
withheld, and reading them is an error.  A policy that declares
``uses_scenario`` knows what no real controller can, and every table and
JSON marks it non-causal.  :func:`call_policy` is the one checked call of a
policy: any exception it raises, and any output that is not N finite real
forces, becomes one :class:`PolicyError` line naming the policy.  ``absorber`` says which absorber the policy
drives: ``"mrea"`` (commands matter) or ``"passive"`` (the fixed-load EA).
``observe`` names the observation mode it reads (``"basic"``, or ``"full"``
for a learned policy trained on the body's internal state as well).
"""
from __future__ import annotations

import dataclasses
import inspect
from dataclasses import dataclass

import numpy as np

from crashseat_env.physics.params import SimParams
from crashseat_env.tasks.task import BASIC_OBS

_SCALES = {name: scale for name, scale in BASIC_OBS}


class PolicyError(ValueError):
    """A policy failed or returned something that is not N finite real forces (one line, naming the policy)."""


class ScenarioWithheld(AttributeError):
    """A policy read the scenario's parameters without declaring ``uses_scenario = True``."""


class _Withheld:
    """Stands in for the parameters of a policy that did not declare it reads them: any use is an error."""

    __slots__ = ()

    def __getattr__(self, name):
        raise ScenarioWithheld(f"scenario.params.{name} is withheld: only a policy that declares "
                               "uses_scenario = True (and is then scored as non-causal) reads the scenario")

    def __repr__(self) -> str:
        return "<scenario parameters withheld>"


WITHHELD = _Withheld()


@dataclass(frozen=True)
class ScenarioView:
    """What a policy may know beyond its observation: the clock (``t_s`` per system, the control step ``dt``)
    and, for a policy that declares ``uses_scenario``, ``params``: every system's parameters (read-only)."""

    params: SimParams
    t_s: np.ndarray
    dt: float

    @property
    def n(self) -> int:
        """The number of systems in the batch."""
        return int(np.shape(self.t_s)[0])


def readonly_params(params: SimParams) -> SimParams:
    """A copy of ``params`` whose arrays cannot be written (a policy that tries gets numpy's error)."""
    def frozen(v):
        if not isinstance(v, np.ndarray):
            return v
        c = v.copy()
        c.setflags(write=False)
        return c
    return dataclasses.replace(params, **{f.name: frozen(getattr(params, f.name)) for f in dataclasses.fields(params)})


def policy_view(policy, params: SimParams | None, t_s, dt: float) -> ScenarioView:
    """The view handed to ``policy``: a read-only copy of the clock, and ``params`` (pass a
    :func:`readonly_params` copy, made once per episode) only if the policy declares ``uses_scenario``."""
    t = np.array(t_s, dtype=np.float64)
    t.setflags(write=False)
    return ScenarioView(params if getattr(policy, "uses_scenario", False) else WITHHELD, t, float(dt))


def policy_name(policy) -> str:
    return str(getattr(policy, "name", None) or type(policy).__name__)


def _failure(policy, what: str, exc: BaseException) -> PolicyError:
    text = " ".join(str(exc).split()) or "(no message)"
    hint = ""
    if isinstance(exc, TypeError) and "argument" in text:
        hint = " (a controller is f(obs) -> forces, or f(obs, scenario) with uses_scenario = True)"
    return PolicyError(f"policy {policy_name(policy)!r} raised {type(exc).__name__} in {what}: {text[:300]}{hint}")


def _guarded(policy, what: str, method, *args):
    """``method(*args)``; anything it raises but Ctrl-C (SystemExit included) becomes one :class:`PolicyError`."""
    try:
        return method(*args)
    except (KeyboardInterrupt, PolicyError):
        raise
    except BaseException as exc:  # noqa: BLE001 - a user's controller: anything it raises is reported
        raise _failure(policy, what, exc) from None


def call_reset(policy, view: ScenarioView) -> None:
    """``policy.reset(view)``, any failure as one :class:`PolicyError` line."""
    _guarded(policy, "reset", policy.reset, view)


def call_policy(policy, obs: np.ndarray, view: ScenarioView, n: int) -> np.ndarray:
    """``policy.act(obs, view)`` checked: N finite real forces (float64, shape (N,)) or one
    :class:`PolicyError` line naming the policy and what it raised or returned."""
    return check_forces(policy, _guarded(policy, "act", policy.act, obs, view), n)


def check_forces(policy, out, n: int) -> np.ndarray:
    """``out`` as (N,) float64 forces, or a :class:`PolicyError` saying what the policy returned instead."""
    name = policy_name(policy)
    if out is None:
        raise PolicyError(f"policy {name!r} returned None, expected {n} forces in newtons")
    if isinstance(out, (str, bytes)):
        raise PolicyError(f"policy {name!r} returned a {type(out).__name__} ({str(out)[:40]!r}), "
                          f"expected {n} forces in newtons")
    try:
        arr = np.asarray(out)
    except Exception as exc:  # noqa: BLE001 - ragged lists and the like
        raise PolicyError(f"policy {name!r} returned {type(out).__name__} that is no array of numbers: "
                          f"{' '.join(str(exc).split())[:200]}") from None
    if arr.dtype.kind == "c":
        raise PolicyError(f"policy {name!r} returned complex forces (e.g. {arr.reshape(-1)[0]!r}); "
                          "forces are real numbers in newtons")
    if arr.dtype.kind not in "biuf":
        raise PolicyError(f"policy {name!r} returned an array of {arr.dtype} ({type(out).__name__}), "
                          f"expected {n} forces in newtons")
    force = arr.astype(np.float64).reshape(-1) if arr.size == n else arr
    if force.shape != (n,):
        raise PolicyError(f"policy {name!r} returned shape {np.shape(out)}, expected ({n},)")
    if not np.isfinite(force).all():
        raise PolicyError(f"policy {name!r} returned a non-finite force "
                          f"({float(force[np.argmax(~np.isfinite(force))])}) for system {int(np.argmax(~np.isfinite(force)))}")
    return force


def decode(obs: np.ndarray) -> dict:
    """The basic observation in SI units: stroke_m, stroke_rate_mps, seat_velocity_mps, seat_acceleration_mps2,
    floor_velocity_mps, floor_acceleration_mps2, damper_force_N, time_s, seat_pan_weight_N,
    impact_floor_velocity_mps."""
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
        _check_arity(fn, 2 if uses_scenario else 1, self.name)

    def act(self, obs, scenario):
        out = self.fn(obs, scenario) if self.uses_scenario else self.fn(obs)
        return check_forces(self, out, np.shape(obs)[0])


def _check_arity(fn, given: int, name: str) -> None:
    """A function that cannot take ``given`` positional arguments is refused when it is wrapped, not mid-run."""
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return      # builtins and the like: checked when called
    try:
        sig.bind(*range(given))
    except TypeError:
        want = "f(obs, scenario) (uses_scenario = True)" if given == 2 else "f(obs)"
        raise ValueError(f"policy {name!r}: {getattr(fn, '__name__', 'the function')}{sig} cannot be called as "
                         f"{want}; a controller takes the observation batch and returns the forces") from None
