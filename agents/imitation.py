"""Warm start of a PPO policy by behaviour cloning before RL: of the oracle, or of a causal teacher.

This module owns the demonstrations and the pretraining step that ``train.py``
runs when ``imitation_scenarios`` > 0.  With no ``imitation_teacher`` it clones the oracle:

1. :func:`oracle_demonstrations` draws scenarios from the training ranges
   (the same randomisation as training), solves the ``oracle`` bound for each
   (cached on disk like every oracle solve) and plays its force schedule in
   the environment, recording each system's observations, the oracle's
   command (as the normalised action) and the discounted return to go.
2. :func:`pretrain` fits the policy's mean action to the oracle's command and
   its value function to the return, by mini-batch Adam on mean squared error.

The oracle plans open loop with the whole pulse known; the policy only sees
its observations, so cloning gives a starting point, not the bound, and PPO
then trains from it as usual.

With an ``imitation_teacher`` (a causal controller reading the task's own observation, e.g.
``ride-crash-switched+pretrained`` for the ride-and-crash task) :func:`teacher_demonstrations` records the
teacher's commands instead, in DAgger rounds (Ross, Gordon & Bagnell, AISTATS 2011): round 0 lets the
teacher fly; each later round lets the policy cloned so far fly, the teacher labelling every state the
policy visits, and the policy is refitted on all rounds' data.  A command at a bound of the device (0 N or
15 kN) is cloned as an action :data:`BOUND_MARGIN` beyond the action's bound, since every action past it gives
the same force: so the fitted mean keeps 0 N where the teacher holds 0 N, instead of a few tens of newtons
that already stiffen the ride.  Samples are weighted so that the teacher's two phases (its crash mode, as its
``detected_s`` tells, and the rest) weigh the same in the fit; a crash is a few percent of a flight segment.
"""
from __future__ import annotations

import numpy as np

from crashseat_env.physics.params import MR_MAX_FORCE_N
from crashseat_env.tasks.task import force_to_action

#: How far beyond the action's bound a teacher's 0 N or 15 kN command is cloned (see the module docstring).
BOUND_MARGIN = 0.25
#: train.py's ``flight_stride`` for a teacher's demonstrations: every 4th step outside its crash mode is kept.
FLIGHT_STRIDE = 4


def oracle_demonstrations(env_kwargs: dict, n_scenarios: int, seed: int, gamma: float, history_lags=(),
                          progress: bool = True, oracle_settings: dict | None = None,
                          action_mapping: str = "absolute") -> dict:
    """Observations (M, d), normalised actions (M,) and returns to go (M,) of the oracle on
    ``n_scenarios`` scenarios drawn with ``env_kwargs``'s randomisation (sensor noise off);
    ``oracle_settings`` overrides :class:`crashseat_env.baselines.oracle.OracleSettings` fields (tests use a cheap one);
    ``action_mapping`` says how the actions are expressed (see
    :class:`crashseat_env.agents.wrappers.RelativeAction`)."""
    from gymnasium.vector import AutoresetMode

    from crashseat_env.baselines.oracle import Oracle
    from crashseat_env.envs.env import CrashSeatVectorEnv
    from crashseat_env.evaluation.runner import play
    from .wrappers import RELATIVE_CENTER, RELATIVE_SPAN, ObsHistory, reference_force_N

    kwargs = {k: v for k, v in env_kwargs.items() if k != "sensor_noise_std"}
    env = CrashSeatVectorEnv(n_scenarios, action_space="newtons", autoreset_mode=AutoresetMode.NEXT_STEP, **kwargs)
    obs, _ = env.reset(seed=seed)
    # the oracle's own tqdm bar only on a terminal (crashseat_env.common.progress)
    oracle = Oracle(progress=progress, **(oracle_settings or {}))
    params = env.model.params
    history = ObsHistory(history_lags) if history_lags else None
    reference = reference_force_N(obs)
    xs, acts, alives = [], [], []

    def record(obs, force, view, alive):
        """Each step's observation as the policy will see it (stacked with its history), the oracle's command
        as the action, and the systems still in their episode."""
        if history is not None and xs:
            history.push(obs)
        elif history is not None:
            history.start(obs)
        xs.append(obs if history is None else history.stacked())
        if action_mapping == "relative":
            acts.append(np.clip((force / reference - RELATIVE_CENTER) / RELATIVE_SPAN, -1.0, 1.0))
        else:
            acts.append(np.clip(force_to_action(force), -1.0, 1.0))
        alives.append(alive)

    played = play(env, oracle, obs, fields=(), history=("reward",), on_command=record)
    rews = np.where(np.array(alives), played.history["reward"], 0.0)
    ret = returns_to_go(rews, gamma)
    mask = np.array(alives)
    return {"obs": np.array(xs)[mask].astype(np.float32), "actions": np.array(acts)[mask].astype(np.float32),
            "returns": ret[mask].astype(np.float32), "scenarios": n_scenarios,
            "oracle_mean_peak_over_iarv": float(np.mean(
                np.array([r["peak_lumbar_N"] for r in oracle.results]) / params.iarv_N))}


def returns_to_go(rewards, gamma: float) -> np.ndarray:
    """The discounted return from each step on, (T, N), of per-step rewards (T, N) (0 after an episode ends)."""
    rewards = np.asarray(rewards, dtype=np.float64)
    ret = np.zeros_like(rewards)
    acc = np.zeros(rewards.shape[1:])
    for t in range(len(rewards) - 1, -1, -1):
        acc = rewards[t] + gamma * acc
        ret[t] = acc
    return ret


def command_to_action(force_N, action_mapping: str = "absolute") -> np.ndarray:
    """A teacher's command as the action to clone under ``action_mapping`` (absolute | cubic): its inverse
    mapping inside the device's range, and :data:`BOUND_MARGIN` beyond the action's bound at 0 N and 15 kN."""
    from .pipeline import force_to_cubic_action

    if action_mapping not in ("absolute", "cubic"):
        raise ValueError(f"a teacher's commands are cloned as absolute or cubic actions, got action_mapping "
                         f"{action_mapping!r}")
    force = np.asarray(force_N, dtype=np.float64)
    inside = force_to_cubic_action(force) if action_mapping == "cubic" else np.clip(force_to_action(force), -1, 1)
    return np.where(force <= 0.0, -1.0 - BOUND_MARGIN, np.where(force >= MR_MAX_FORCE_N, 1.0 + BOUND_MARGIN, inside))


def teacher_demonstrations(teacher, env_kwargs: dict, n_systems: int, seed: int, gamma: float, *,
                           task: str = "crash", history_lags=(), action_mapping: str = "absolute", student=None,
                           flight_stride: int = 1) -> dict:
    """One episode of each of ``n_systems`` systems drawn with ``env_kwargs`` (the training env's arguments,
    its noise included: the teacher sees what the policy will), flown by ``student`` (a policy; None: by the
    teacher) and labelled by ``teacher``'s command at every step.  Returns observations (M, d) stacked with
    ``history_lags`` as the policy sees them before normalisation, the teacher's actions (M,)
    (:func:`command_to_action`), the returns to go (M,) of the flown episodes, the teacher's phase (M,) (True
    in its crash mode) and summary figures.  A teacher with a ``played(force_N, alive)`` method (a stateful
    planner, e.g. ``mpc-ce``) is told after each of its calls the commands actually played (the student's when
    it flies) and the systems still in their labelled episode, so that it plans from the flown past and plans
    no episode after an autoreset.  ``flight_stride`` k keeps every k-th step outside the teacher's crash mode
    (all of its crash mode): flight is long and alike.  ``obs_mean`` / ``obs_var`` / ``obs_count`` are the
    statistics of every step's observation, before that thinning, as the normalisation of training will see them
    (set from the thinned samples, the crash's share would be k times too large, and the running statistics would
    then drift away from the clone's inputs as soon as PPO starts)."""
    from gymnasium.vector import AutoresetMode

    from crashseat_env.envs.env import CrashSeatVectorEnv
    from crashseat_env.evaluation.policy import call_policy, call_reset, policy_view, readonly_params
    from crashseat_env.evaluation.runner import play

    from .wrappers import ObsHistory

    if isinstance(flight_stride, bool) or not isinstance(flight_stride, (int, np.integer)) or flight_stride < 1:
        raise ValueError(f"flight_stride must be a positive integer, got {flight_stride!r}")
    env = CrashSeatVectorEnv(n_systems, task=task, action_space="newtons", autoreset_mode=AutoresetMode.NEXT_STEP, **env_kwargs)
    obs, _ = env.reset(seed=seed)
    # the teacher, when a student flies, is called beside it as play calls the flown policy: checked, and shown
    # the parameters only if it declares uses_scenario
    shown = readonly_params(env.model.params) if getattr(teacher, "uses_scenario", False) else None
    if student is not None:
        call_reset(teacher, policy_view(teacher, shown, env.time_s, env.dt))
    history = ObsHistory(history_lags) if history_lags else None
    xs, acts, alives, phases = [], [], [], []
    obs_sum = obs_sq = 0.0
    tell = getattr(teacher, "played", None)

    def label(obs, flown, view, alive):
        """The teacher's command for the state the flown policy sees (its own when it flies), its phase, the
        observation as the policy will see it, and the running statistics of the systems still in flight."""
        nonlocal obs_sum, obs_sq
        taught = flown if student is None else call_policy(
            teacher, obs, policy_view(teacher, shown, view.t_s, view.dt), n_systems)
        if tell is not None:        # what was played, and who is still in the labelled episode (see above)
            tell(np.clip(flown, 0.0, env.model.params.mr_max_force_N), alive)
        detected = getattr(teacher, "detected_s", None)
        phase = (np.ones(n_systems, dtype=bool) if detected is None or np.shape(detected) != (n_systems,)
                 else ~np.isnan(detected))
        if history is not None and xs:
            history.push(obs)
        elif history is not None:
            history.start(obs)
        xs.append(obs if history is None else history.stacked())
        seen = xs[-1][alive].astype(np.float64)
        obs_sum = obs_sum + seen.sum(axis=0)
        obs_sq = obs_sq + (seen ** 2).sum(axis=0)
        acts.append(command_to_action(taught, action_mapping))
        alives.append(alive)
        phases.append(phase)

    played = play(env, teacher if student is None else student, obs, fields=(), history=("reward",),
                  clip_to_device=True, on_command=label)
    rews = np.where(np.array(alives), played.history["reward"], 0.0)
    ep_return = played.returns
    ret = returns_to_go(rews, gamma)
    phases = np.array(phases)
    step = np.arange(len(rews))[:, None]
    keep = np.array(alives) & (phases | (step % int(flight_stride) == 0))
    count = float(np.array(alives).sum())
    mean = obs_sum / count
    return {"obs": np.array(xs)[keep].astype(np.float32), "actions": np.array(acts)[keep].astype(np.float32),
            "returns": ret[keep].astype(np.float32), "phase": phases[keep], "systems": int(n_systems),
            "mean_return": float(ep_return.mean()),
            "obs_mean": mean, "obs_var": np.maximum(obs_sq / count - mean ** 2, 0.0), "obs_count": count}


def phase_weights(phase: np.ndarray) -> np.ndarray:
    """Sample weights (mean 1) under which both phases of ``phase`` weigh the same (all 1 if one is empty)."""
    phase = np.asarray(phase, dtype=bool)
    n_on = int(phase.sum())
    n_off = len(phase) - n_on
    if n_on == 0 or n_off == 0:
        return np.ones(len(phase), dtype=np.float32)
    return np.where(phase, 0.5 * len(phase) / n_on, 0.5 * len(phase) / n_off).astype(np.float32)


def pretrain(model, obs: np.ndarray, actions: np.ndarray, returns: np.ndarray, epochs: int, seed: int,
             batch_size: int = 4096, learning_rate: float = 1e-3, progress: bool = True,
             weights: np.ndarray | None = None) -> dict:
    """Fit ``model.policy``'s mean action to ``actions`` and its value to ``returns`` (inputs already
    normalised as the model sees them); ``weights`` weigh each sample's action error (None: equally).
    Returns the final mean squared errors."""
    import torch

    from crashseat_env.common.progress import progress_bar

    policy = model.policy
    device = policy.device
    x = torch.as_tensor(obs, device=device)
    a = torch.as_tensor(actions, device=device).reshape(-1, 1)
    v = torch.as_tensor(returns, device=device).reshape(-1, 1)
    w = torch.as_tensor(np.ones(len(a)) if weights is None else weights, dtype=torch.float32,
                        device=device).reshape(-1, 1)
    opt = torch.optim.Adam(policy.parameters(), lr=learning_rate)
    gen = torch.Generator().manual_seed(seed)
    n = len(x)
    loss_a = loss_v = float("nan")
    for _ in progress_bar(range(epochs), "imitation", unit="epoch", disable=not progress, mininterval=1.0):
        order = torch.randperm(n, generator=gen)
        for lo in range(0, n, batch_size):
            idx = order[lo:lo + batch_size].to(device)
            mean = policy.get_distribution(x[idx]).distribution.mean
            err_a = torch.mean(w[idx] * (mean - a[idx]) ** 2)
            err_v = torch.mean((policy.predict_values(x[idx]) - v[idx]) ** 2)
            opt.zero_grad()
            (err_a + err_v).backward()
            opt.step()
        loss_a, loss_v = err_a.item(), err_v.item()
    return {"action_mse": loss_a, "value_mse": loss_v, "samples": int(n), "epochs": int(epochs)}
