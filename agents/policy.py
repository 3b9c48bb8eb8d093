"""A trained Stable-Baselines3 model file as a :class:`crashseat_env.evaluation.policy.Policy`.

This module owns loading a ``.zip`` model (PPO, SAC or TD3 as train.py makes them, or A2C / DDPG trained
elsewhere) with the unit saved beside it (its pipeline, statistics and manifest:
:mod:`crashseat_env.agents.pipeline`), and checking that it was trained for this environment's spaces.

Loading an SB3 ``.zip`` runs pickle: SB3 stores parts of a model (its spaces, schedules) as pickled Python
objects and unpickles them on load, so a crafted model file can run code.  Load only models you trust, as
Stable-Baselines3 and torch say of their own files.  The normalisation statistics are read from a plain JSON
file and never unpickled, unless asked to (``allow_pickle``) for an old ``vecnormalize.pkl``.
"""
from __future__ import annotations

import zipfile
from pathlib import Path

import numpy as np
import stable_baselines3 as sb3

from crashseat_env.physics.params import MR_MAX_FORCE_N

from .hyperparams import ALGORITHMS
from .pipeline import (ACTION_MAPPINGS, PIPELINE_OBSERVE_MODES, ControlPipeline, SB3Policy, read_unit, settings_path,
                       stats_path)

#: The SB3 classes a model file is tried with, in order: those train.py trains, then two it does not.
LOAD_ORDER = tuple(a.upper() for a in ALGORITHMS) + ("A2C", "DDPG")


def load_sb3_policy(path, observe: str | None = None, device: str = "cpu", stats=None,
                    allow_pickle: bool = False, allow_other_env: bool = False) -> SB3Policy:
    """Load ``path`` (.zip) as a policy; clear ``ValueError`` if missing, corrupt or trained for other spaces.

    **Loading runs pickle.**  An SB3 ``.zip`` holds pickled objects that SB3 unpickles when it loads the
    model, so a crafted file runs code of its author's choosing, and the evaluation then completes normally.
    Load only model files you trust.

    The model's pipeline (observation mode, history, action repeat and mapping, whether it was trained with
    normalised observations) comes from its manifest ``<stem>.crashseat.json``; ``observe`` (basic | stopping
    | full | ride) overrides the mode for a model without one.  Its normalisation statistics are ``stats`` if given,
    else the plain file its manifest names (``<stem>.obs_stats.json``): a model trained with normalisation whose
    statistics are missing is an error naming the file, and a file that does not match the manifest's hash is
    refused.  An old ``vecnormalize.pkl`` is read only with ``allow_pickle=True``, because reading it runs
    pickle too; convert it once instead (:func:`crashseat_env.agents.pipeline.convert_vecnormalize_pickle`).
    A model whose manifest names another task version than :data:`crashseat_env.ENV_ID` is refused unless
    ``allow_other_env=True`` (:func:`crashseat_env.agents.pipeline.check_env_version`).
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"model file {str(path)!r} does not exist")
    if not zipfile.is_zipfile(path):
        raise ValueError(f"model file {str(path)!r} is not an SB3 .zip archive (corrupt or wrong file)")
    pipeline, obs_stats, _ = read_unit(path, stats=stats, allow_pickle=allow_pickle, allow_other_env=allow_other_env)
    errors = []
    model = None
    for algo in LOAD_ORDER:
        try:
            model = getattr(sb3, algo).load(str(path), device=device)
            break
        except Exception as exc:  # noqa: BLE001 - try the next algorithm, report all at the end
            errors.append(f"{algo}: {type(exc).__name__}: {str(exc)[:120]}")
    if model is None:
        raise ValueError(f"could not load {str(path)!r} with any of {', '.join(LOAD_ORDER)}: {'; '.join(errors)}")
    if observe is not None:
        if observe not in PIPELINE_OBSERVE_MODES:
            raise ValueError(f"observe must be one of {PIPELINE_OBSERVE_MODES}, got {observe!r}")
        pipeline.observe = observe
    want = pipeline.obs_shape
    got = tuple(model.observation_space.shape)
    if got != want:
        raise ValueError(f"model {str(path)!r} was trained for observations of shape {got}; this environment "
                         f"(observe={pipeline.observe!r}, history_lags={list(pipeline.history_lags)}) gives {want}")
    if tuple(model.action_space.shape) != (1,):
        raise ValueError(f"model {str(path)!r} has action shape {tuple(model.action_space.shape)}; expected (1,)")
    low = float(np.asarray(model.action_space.low).ravel()[0])
    high = float(np.asarray(model.action_space.high).ravel()[0])
    if (low, high) not in ((-1.0, 1.0), (0.0, MR_MAX_FORCE_N)):
        raise ValueError(f"model {str(path)!r} has action bounds [{low}, {high}]; "
                         f"expected [-1, 1] or [0, {MR_MAX_FORCE_N:g}]")
    if obs_stats is not None and tuple(obs_stats.mean.shape) != want:
        raise ValueError(f"normalisation statistics of {str(path)!r} have shape {tuple(obs_stats.mean.shape)}, "
                         f"expected {want}")
    return pipeline.policy(model, obs_stats, name=path.stem)


__all__ = ["ACTION_MAPPINGS", "LOAD_ORDER", "ControlPipeline", "SB3Policy", "load_sb3_policy", "settings_path",
           "stats_path"]
