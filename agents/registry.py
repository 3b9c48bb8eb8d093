"""The policy registry: turning a name or a model path into a policy.

This module owns what a policy spec on the command line (or in ``train.py``'s final table, the results and
the study) means.  The names of shipped policies (``pretrained``, ``pretrained-robust``) and of the baselines
(:data:`crashseat_env.baselines.POLICY_NAMES`) always mean those, whatever files sit in the working folder;
a spec is a path only when it clearly is one: it contains a path separator or ends in ``.zip``.
"""
from __future__ import annotations

import os

from crashseat_env import baselines

from . import PRETRAINED_MODELS, load_pretrained, load_sb3_policy


def is_path_spec(spec: str) -> bool:
    """Whether a policy spec names a model file rather than a shipped policy or a baseline."""
    seps = {os.sep, "/"} | ({os.altsep} if os.altsep else set())
    return spec.endswith(".zip") or any(s in spec for s in seps)


def resolve_policy(spec: str):
    """A policy from a baseline name, a shipped policy's name, or a path to an SB3 ``.zip`` model."""
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"a policy spec must be a non-empty name or path, got {spec!r}")
    if spec in PRETRAINED_MODELS:
        return load_pretrained(spec)
    if spec in baselines.POLICY_NAMES:
        return baselines.get_policy(spec)
    if is_path_spec(spec):
        return load_sb3_policy(spec)
    return baselines.get_policy(spec)       # raises: unknown name, with the valid ones
