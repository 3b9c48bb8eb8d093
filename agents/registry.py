"""The policy registry: turning a name or a model path into a policy.

This module owns what a policy spec on the command line (or in ``train.py``'s final table, the results and
the study) means.  The names of shipped policies (``pretrained``, ``pretrained-robust``) and of the baselines
(:data:`crashseat_env.baselines.POLICY_NAMES`) always mean those, whatever files sit in the working folder;
a spec is a path only when it clearly is one: it contains a path separator or ends in ``.zip``.  A user's
own controller is ``file.py:name`` or ``package.module:name`` (:func:`load_user_policy`).
"""
from __future__ import annotations

import os

from crashseat_env import baselines
from crashseat_env.common.checks import did_you_mean

from . import PRETRAINED_MODELS, RIDE_PRETRAINED_MODELS, load_pretrained


def is_path_spec(spec: str) -> bool:
    """Whether a policy spec names a model file rather than a shipped policy or a baseline."""
    seps = {os.sep, "/"} | ({os.altsep} if os.altsep else set())
    return spec.endswith(".zip") or any(s in spec for s in seps)


def resolve_policy(spec: str, **load_kwargs):
    """A policy from a baseline name, a shipped policy's name, a user controller (``file.py:name`` or
    ``package.module:name``) or a path to an SB3 ``.zip`` model; ``load_kwargs`` (``stats``, ``allow_pickle``,
    ``allow_other_env`` of :func:`~crashseat_env.agents.policy.load_sb3_policy`) apply to a model path only."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"a policy spec must be a non-empty name or path, got {spec!r}")
    if spec in PRETRAINED_MODELS or spec in RIDE_PRETRAINED_MODELS:
        return load_pretrained(spec)
    if spec in baselines.POLICY_NAMES:
        return baselines.get_policy(spec)
    if is_user_spec(spec):
        return load_user_policy(spec)
    if is_path_spec(spec):
        from .policy import load_sb3_policy      # Stable-Baselines3 and torch: only for a model file

        return load_sb3_policy(spec, **load_kwargs)
    hint = did_you_mean(spec, [*baselines.POLICY_NAMES, *PRETRAINED_MODELS, *RIDE_PRETRAINED_MODELS])
    raise ValueError(f"unknown policy {spec!r}{hint}; valid: a baseline ({', '.join(baselines.POLICY_NAMES)}), a shipped "
                     f"policy ({', '.join(PRETRAINED_MODELS)}), a path to an SB3 .zip model, or a controller "
                     "file.py:name / package.module:name")


def is_user_spec(spec: str) -> bool:
    """Whether a spec names a user controller: ``something.py:name`` or ``dotted.module:name``."""
    where, sep, attr = spec.rpartition(":")
    return bool(sep) and bool(attr) and attr.isidentifier() and (
        where.endswith(".py") or all(part.isidentifier() for part in where.split(".")))


def load_user_policy(spec: str):
    """The controller ``name`` of a Python file or module, as a policy: a
    :class:`~crashseat_env.evaluation.policy.Policy` subclass (instantiated without arguments) or instance, or a
    function ``f(obs) -> force_N`` of the observation batch (N, d) returning MREA commands in newtons (N,)."""
    import importlib
    import importlib.util
    from pathlib import Path

    from crashseat_env.evaluation.policy import CallablePolicy, Policy

    where, _, attr = spec.rpartition(":")
    if where.endswith(".py"):
        path = Path(where)
        if not path.is_file():
            raise ValueError(f"policy {spec!r}: file {where!r} does not exist")
        mod_spec = importlib.util.spec_from_file_location(f"crashseat_user_{path.stem}", path)
        module = importlib.util.module_from_spec(mod_spec)
        try:
            mod_spec.loader.exec_module(module)
        except Exception as exc:        # the user's file: say which one failed, and how
            raise ValueError(f"policy {spec!r}: importing {where!r} failed: {type(exc).__name__}: {exc}") from None
    else:
        try:
            module = importlib.import_module(where)
        except ImportError as exc:
            raise ValueError(f"policy {spec!r}: cannot import module {where!r}: {exc}") from None
    if not hasattr(module, attr):
        raise ValueError(f"policy {spec!r}: {where!r} has no {attr!r}")
    obj = getattr(module, attr)
    if isinstance(obj, type) and issubclass(obj, Policy):
        obj = obj()
    if isinstance(obj, Policy):
        if obj.name == Policy.name:
            obj.name = spec
        return obj
    if callable(obj):
        return CallablePolicy(obj, name=spec)
    raise ValueError(f"policy {spec!r}: {attr!r} is neither a Policy nor a function of the observations")
