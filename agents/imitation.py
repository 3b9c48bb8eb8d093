"""Oracle-guided warm start of a PPO policy: behaviour cloning on the oracle's crashes before RL.

This module owns the demonstrations and the pretraining step that ``train.py``
runs when ``imitation_scenarios`` > 0:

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
"""
from __future__ import annotations

import numpy as np

from crashseat_env.task import force_to_action


def oracle_demonstrations(env_kwargs: dict, n_scenarios: int, seed: int, gamma: float, history_lags=(),
                          progress: bool = True, oracle_settings: dict | None = None,
                          action_mapping: str = "absolute") -> dict:
    """Observations (M, d), normalised actions (M,) and returns to go (M,) of the oracle on
    ``n_scenarios`` scenarios drawn with ``env_kwargs``'s randomisation (sensor noise off);
    ``oracle_settings`` overrides :class:`crashseat_env.baselines.oracle.OracleSettings` fields (tests use a cheap one);
    ``action_mapping`` says how the actions are expressed (see :class:`crashseat_env.agents.wrappers.RelativeAction`)."""
    from gymnasium.vector import AutoresetMode

    from crashseat_env.baselines.oracle import Oracle
    from crashseat_env.env import CrashSeatVectorEnv
    from crashseat_env.policy import ScenarioView

    from .wrappers import RELATIVE_CENTER, RELATIVE_SPAN, ObsHistory, reference_force_N

    kwargs = {k: v for k, v in env_kwargs.items() if k != "sensor_noise_std"}
    env = CrashSeatVectorEnv(n_scenarios, action_space="newtons", autoreset_mode=AutoresetMode.NEXT_STEP, **kwargs)
    obs, _ = env.reset(seed=seed)
    oracle = Oracle(progress=progress, **(oracle_settings or {}))
    params = env.model.params
    oracle.reset(ScenarioView(params, env.time_s, env.dt))
    history = ObsHistory(history_lags) if history_lags else None
    if history is not None:
        history.start(obs)
    reference = reference_force_N(obs)
    alive = np.ones(n_scenarios, dtype=bool)
    xs, acts, rews, alives = [], [], [], []
    while alive.any():
        force = oracle.act(obs, ScenarioView(params, env.time_s, env.dt))
        xs.append(obs if history is None else history.stacked())
        if action_mapping == "relative":
            acts.append(np.clip((force / reference - RELATIVE_CENTER) / RELATIVE_SPAN, -1.0, 1.0))
        else:
            acts.append(np.clip(force_to_action(force), -1.0, 1.0))
        alives.append(alive.copy())
        obs, reward, term, trunc, _ = env.step(force[:, None])
        rews.append(np.where(alive, reward, 0.0))
        alive &= ~(term | trunc)
        if history is not None:
            history.push(obs)
    rews = np.array(rews)
    ret = np.zeros_like(rews)
    acc = np.zeros(n_scenarios)
    for t in range(len(rews) - 1, -1, -1):
        acc = rews[t] + gamma * acc
        ret[t] = acc
    mask = np.array(alives)
    return {"obs": np.array(xs)[mask].astype(np.float32), "actions": np.array(acts)[mask].astype(np.float32),
            "returns": ret[mask].astype(np.float32), "scenarios": n_scenarios,
            "oracle_mean_peak_over_iarv": float(np.mean(
                np.array([r["peak_lumbar_N"] for r in oracle.results]) / params.iarv_N))}


def pretrain(model, obs: np.ndarray, actions: np.ndarray, returns: np.ndarray, epochs: int, seed: int,
             batch_size: int = 4096, learning_rate: float = 1e-3, progress: bool = True) -> dict:
    """Fit ``model.policy``'s mean action to ``actions`` and its value to ``returns`` (inputs already
    normalised as the model sees them); returns the final mean squared errors."""
    import torch
    from tqdm import tqdm

    policy = model.policy
    device = policy.device
    x = torch.as_tensor(obs, device=device)
    a = torch.as_tensor(actions, device=device).reshape(-1, 1)
    v = torch.as_tensor(returns, device=device).reshape(-1, 1)
    opt = torch.optim.Adam(policy.parameters(), lr=learning_rate)
    gen = torch.Generator().manual_seed(seed)
    n = len(x)
    loss_a = loss_v = float("nan")
    for _ in tqdm(range(epochs), desc="imitation", unit="epoch", disable=not progress, mininterval=1.0):
        order = torch.randperm(n, generator=gen)
        for lo in range(0, n, batch_size):
            idx = order[lo:lo + batch_size].to(device)
            mean = policy.get_distribution(x[idx]).distribution.mean
            err_a = torch.mean((mean - a[idx]) ** 2)
            err_v = torch.mean((policy.predict_values(x[idx]) - v[idx]) ** 2)
            opt.zero_grad()
            (err_a + err_v).backward()
            opt.step()
        loss_a, loss_v = err_a.item(), err_v.item()
    return {"action_mse": loss_a, "value_mse": loss_v, "samples": int(n), "epochs": int(epochs)}
