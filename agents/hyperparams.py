"""Per-algorithm hyperparameter defaults for ``train.py``.

Where they come from: the project's own study, ``python -m benchmarks.train_study``.  Its tables and, in
words, what each comparison found (exploration noise, discount, decision hold, history, pulse ranges, model
selection, peak weight, SAC and TD3 against PPO) are in docs/TRAINING_STUDY.md, which the study writes.
Running torch, OpenMP and BLAS on one thread each is several times faster on 2 cores than on two (train.py
sets it).  SAC and TD3 use Stable-Baselines3's defaults with a larger batch and gradient steps matched to the
number of systems.
"""
from __future__ import annotations

ALGORITHMS = ("ppo", "sac", "td3")

DEFAULTS = {
    "ppo": {"n_steps": 128, "n_epochs": 5, "learning_rate": 3e-4, "gamma": 0.999,
            "gae_lambda": 0.98, "clip_range": 0.2, "ent_coef": 0.0, "policy_kwargs": {"log_std_init": -1.5}},
    "sac": {"buffer_size": 300_000, "batch_size": 1024, "learning_rate": 3e-4, "gamma": 0.995,
            "learning_starts": 5_000, "train_freq": 1, "gradient_steps": 4},
    "td3": {"buffer_size": 300_000, "batch_size": 1024, "learning_rate": 3e-4, "gamma": 0.995,
            "learning_starts": 5_000, "train_freq": 1, "gradient_steps": 4},
}


#: PPO's minibatches per epoch when a run sets no ``batch_size``: the batch is this fraction of the rollout
#: (n_steps x systems), 2048 for 64 systems and 8192 for 256, the sizes the study trained with.
PPO_MINIBATCHES = 4


def hyperparams(algo: str) -> dict:
    if algo not in DEFAULTS:
        raise ValueError(f"unknown algorithm {algo!r}; valid: {', '.join(ALGORITHMS)}")
    return dict(DEFAULTS[algo])


def algo_arguments(algo: str, num_envs: int, overrides: dict) -> dict:
    """A run's SB3 arguments: the defaults, then ``overrides`` (its ``algo_kwargs``); PPO's ``batch_size``,
    unless given, is a :data:`PPO_MINIBATCHES`-th of the rollout."""
    kwargs = {**hyperparams(algo), **overrides}
    if algo == "ppo" and "batch_size" not in kwargs:
        kwargs["batch_size"] = max(1, kwargs["n_steps"] * num_envs // PPO_MINIBATCHES)
    return kwargs
