"""The warm start of a fresh train.py model (``imitation_scenarios`` > 0): the oracle cloned, or a causal
teacher in DAgger rounds.

This module owns the warm start's order of work and its summary (imitation.json): which teacher a run may
clone (:func:`teacher`, checked before the run folder is made), the observation statistics set from the
first demonstrations (so the model sees them normalised as in training) and the fits.  The demonstrations and
the fit themselves are agents/imitation.py's.  It sits above ``crashseat_env.reports.ride_results``, whose resolver
names a ride-crash teacher.
"""
from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
from stable_baselines3.common.vec_env import VecNormalize

from crashseat_env.common.io import atomic_write_text

from . import imitation
from .config import TrainConfig
from .pipeline import ObsStats
from .registry import resolve_policy


def warm_start(model, venv, c: TrainConfig, run: Path) -> dict:
    """Clone the oracle, or ``imitation_teacher`` in ``imitation_rounds`` DAgger rounds, into the fresh model
    (agents/imitation.py); sets the observation statistics from the first round's demonstrations so the model
    sees them normalised as in training.  Summary in imitation.json."""
    if c.imitation.imitation_teacher:
        return clone_teacher(model, venv, c, run)
    t0 = time.time()
    demos = imitation.oracle_demonstrations(c.env_kwargs(), c.imitation.imitation_scenarios,
                                            seed=c.run.seed + 1_000_003, gamma=float(model.gamma),
                                            history_lags=c.model.history_lags, action_mapping=c.model.action_mapping)
    x = demos["obs"]
    stats = set_obs_stats(venv, x.mean(axis=0), x.var(axis=0), len(x))
    x = x if stats is None else stats.normalize(x)
    fit = imitation.pretrain(model, x, demos["actions"], demos["returns"], c.imitation.imitation_epochs,
                             seed=c.run.seed)
    summary = {**fit, "scenarios": demos["scenarios"],
               "oracle_mean_peak_over_iarv": demos["oracle_mean_peak_over_iarv"], "wall_s": time.time() - t0}
    atomic_write_text(run / "imitation.json", json.dumps(summary, indent=2) + "\n")
    print(f"imitation: {fit['samples']} oracle steps from {demos['scenarios']} scenarios, action MSE "
          f"{fit['action_mse']:.4f}, {summary['wall_s']:.0f} s")
    return summary


def set_obs_stats(venv, mean, var, count: float) -> ObsStats | None:
    """Set a ``VecNormalize``'s statistics (the warm start's demonstrations') and return them (None without one)."""
    if not isinstance(venv, VecNormalize):
        return None
    stats = ObsStats(np.array(mean, dtype=np.float64), np.array(var, dtype=np.float64), float(count),
                     float(venv.clip_obs), float(venv.epsilon))
    stats.apply(venv)
    return stats


def teacher(c: TrainConfig):
    """The run's imitation teacher as a policy: causal, reading the observation the run's policy reads."""
    spec = c.imitation.imitation_teacher
    if not c.task_spec.starts_at_impact:
        from crashseat_env.reports.ride_results import resolve
        found = resolve(spec)
    else:
        found = resolve_policy(spec)
    if getattr(found, "uses_scenario", False):
        raise ValueError(f"config imitation_teacher {spec!r} reads the scenario (not causal); DAgger labels the "
                         "clone's own states, which only a causal controller can (the oracle: imitation_teacher \"\")")
    if getattr(found, "observe", "basic") != c.model.observe:
        raise ValueError(f"config imitation_teacher {spec!r} reads the {getattr(found, 'observe', 'basic')!r} "
                         f"observation; this run's policy reads {c.model.observe!r}")
    if getattr(found, "absorber", "mrea") != "mrea":
        raise ValueError(f"config imitation_teacher {spec!r} drives a {found.absorber!r} absorber, not the MREA")
    return found


def clone_teacher(model, venv, c: TrainConfig, run: Path) -> dict:
    """DAgger: round 0 the teacher flies, each later round the clone so far, the teacher labelling; the model is
    refitted on every round's data (agents/imitation.py)."""
    t0 = time.time()
    labeller = teacher(c)
    data, rounds, stats = [], [], None
    for r in range(c.imitation.imitation_rounds):
        student = None if r == 0 else c.pipeline.policy(model, stats, name="clone")
        demos = imitation.teacher_demonstrations(
            labeller, c.env_kwargs(), c.imitation.imitation_scenarios, seed=c.run.seed + 1_000_003 + r,
            gamma=float(model.gamma), task=c.env.task, history_lags=c.model.history_lags,
            action_mapping=c.model.action_mapping, student=student, flight_stride=imitation.FLIGHT_STRIDE)
        if r == 0:      # the statistics of every step the teacher flew, not of the thinned samples
            stats = set_obs_stats(venv, demos["obs_mean"], demos["obs_var"], demos["obs_count"])
        data.append(demos)
        joined = {k: np.concatenate([d[k] for d in data]) for k in ("obs", "actions", "returns", "phase")}
        x = joined["obs"] if stats is None else stats.normalize(joined["obs"])
        fit = imitation.pretrain(model, x, joined["actions"], joined["returns"], c.imitation.imitation_epochs,
                                 seed=c.run.seed + r, weights=imitation.phase_weights(joined["phase"]))
        rounds.append({**fit, "round": r, "flown_by": "teacher" if r == 0 else "clone",
                       "mean_return": demos["mean_return"], "teacher_phase_share": float(demos["phase"].mean()),
                       "wall_s": time.time() - t0})
        print(f"imitation round {r} ({rounds[-1]['flown_by']} flew, mean return {demos['mean_return']:.3f}): "
              f"{fit['samples']} samples, action MSE {fit['action_mse']:.4f}, {time.time() - t0:.0f} s")
    summary = {"teacher": c.imitation.imitation_teacher, "scenarios_per_round": c.imitation.imitation_scenarios,
               "rounds": rounds, "wall_s": time.time() - t0}
    atomic_write_text(run / "imitation.json", json.dumps(summary, indent=2) + "\n")
    return summary
