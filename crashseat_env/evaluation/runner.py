"""The one episode runner: a policy played on a native vector env until every system's episode has ended.

This module owns that loop, which every evaluation, measurement and demonstration of the package runs
(:func:`crashseat_env.evaluation.evaluate.run_policy`, :func:`crashseat_env.reports.ride_results.run_ride`, training's
``ride_validation`` in ``agents/callbacks.py``, the oracle's and a teacher's demonstrations in
``agents/imitation.py``; the timing loops of
``score.decision_cost`` and ``baselines/mpc.py`` time single decisions, not episodes, and stay their own): the
policy is reset and called only through the checked calls of :mod:`crashseat_env.evaluation.policy`, so it sees the
scenario's parameters (a read-only copy) only if it declares ``uses_scenario``; each system's episode summary is
taken from the info of its last step, and a system whose episode ended is not read again while the others finish
(the env's next-step autoreset starts its next episode, which no result of the run includes).  What a caller
measures beyond the summary, the return and the per-step history comes through two hooks: ``on_command`` before
each step, ``observer`` after it.

It drives any env with the native vector env's interface (``CrashSeatVectorEnv``, ``CrashSeatRideVectorEnv``)
and imports none: the envs stand below it and never import it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium.vector import AutoresetMode

from .policy import call_policy, call_reset, policy_view, readonly_params


@dataclass(frozen=True)
class Played:
    """What :func:`play` returns.

    ``summary``: field -> (N,) array, each system's value in the info of its episode's last step.
    ``returns``: (N,) each system's episode return (the sum of its rewards).
    ``history``: name -> (T, N) array, the info value (or ``"reward"``) of every step, NaN after a system's
    episode ended (its last step included); empty unless asked for.
    ``steps``: the steps played, T (the longest episode).
    """

    summary: dict
    returns: np.ndarray
    history: dict
    steps: int


def play(env, policy, obs, *, fields=None, history=(), clip_to_device: bool = False, on_command=None,
         observer=None) -> Played:
    """Play ``policy`` on ``env`` from ``obs``, the observation of its reset, until each system's episode ended.

    ``env`` is a native vector env in next-step autoreset mode, just reset.  The policy is reset once with
    :func:`~crashseat_env.evaluation.policy.policy_view` (the parameters of that reset, as a read-only copy, only for a
    policy that declares ``uses_scenario``) and called each step with
    :func:`~crashseat_env.evaluation.policy.call_policy`.
    ``fields`` are the summary's keys (default: the env's ``SUMMARY_FIELDS``); ``history`` the per-step keys to
    record (info keys, or ``"reward"``).  With ``clip_to_device`` each command is clipped to the system's
    device range, [0, ``mr_max_force_N``], before it is stepped (the env clips to its action box anyway).
    ``on_command(obs, force, view, live)``, when given, is called after each policy call and before its step:
    the observation and view the policy was handed, its checked forces (N,) and the systems still in their
    episode.  ``observer(env, ended)``, when given, is called after every step with the env and the systems
    whose episode has ended by then.
    """
    if getattr(env, "autoreset_mode", None) != AutoresetMode.NEXT_STEP:
        raise ValueError(f"play needs an env in next-step autoreset mode, got {getattr(env, 'autoreset_mode', None)!r}")
    n = int(env.num_envs)
    fields = tuple(env.SUMMARY_FIELDS if fields is None else fields)
    history = tuple(history)
    shown = readonly_params(env.model.params) if getattr(policy, "uses_scenario", False) else None
    call_reset(policy, policy_view(policy, shown, env.time_s, env.dt))
    done = np.zeros(n, dtype=bool)
    summary = {k: np.zeros(n) for k in fields}
    returns = np.zeros(n)
    hist = {k: [] for k in history}
    steps = 0
    while not done.all():
        view = policy_view(policy, shown, env.time_s, env.dt)
        force = call_policy(policy, obs, view, n)
        if on_command is not None:
            on_command(obs, force, view, ~done)
        if clip_to_device:
            force = np.clip(force, 0.0, env.model.params.mr_max_force_N)
        obs, reward, term, trunc, info = env.step(force[:, None])
        steps += 1
        returns += np.where(done, 0.0, reward)
        ended = (term | trunc) & ~done
        if ended.any():             # the episode summary is in the info of each system's last step
            for k in fields:
                summary[k] = np.where(ended, info[k], summary[k])
        for k in history:
            hist[k].append(np.where(done, np.nan, reward if k == "reward" else info[k]))
        done |= ended
        if observer is not None:
            observer(env, done.copy())
    return Played(summary, returns, {k: np.array(v) for k, v in hist.items()}, steps)
