"""crashseat-env agents: Stable-Baselines3 glue and the training script (``train``: what ``python train.py`` and
``crashseat train`` run).

The package owns the run config's schema (``config``), the control pipeline every model is trained and
evaluated through and the saved unit of model, statistics and manifest (``pipeline``), model loading as a
policy (``policy``), the training wrappers (``wrappers``) over the NumPy transforms they share with
evaluation (``transforms``), train.py's flags (``arguments``), hyperparameters, model selection (``selection``, its ``Selector``),
the training callbacks (``callbacks``), the cloning demonstrations and warm start (``imitation``,
``warmstart``), resuming (``resume``), the final table and export (``final``), the policy registry, the shipped
models (``pretrained/``), and a run folder's safety: kill-safe checkpoints (``checkpoints``) and one run per
folder (``runlock``).  ``python -m crashseat_env.agents convert-pickle``
converts a model's old ``vecnormalize.pkl`` into the plain statistics file, and ``... seal`` adds the settings
digest to an older manifest (``__main__``).
"""
from __future__ import annotations

from pathlib import Path

# SB3Policy and load_sb3_policy (agents/policy.py) import Stable-Baselines3 and torch: they load on first use
# (module __getattr__ below), so that the registry, the baselines and the command line start without them.

PRETRAINED_DIR = Path(__file__).with_name("pretrained")
#: Shipped crash controllers by name: ``pretrained`` (nominal training; v3, agents/pretrained/twin-edge/) and
#: ``pretrained-robust`` (trained with sensor noise and MR lag; v2, twin-robust/) are the current versions,
#: trained by backpropagation through the torch twin (agents/twin_train.py; v3 with the edge pools); each earlier
#: version stays loadable under its version's name: ``pretrained-v2`` (twin/), and ``pretrained-v1`` and
#: ``pretrained-robust-v1``, the PPO models of agents/configs/pretrained.toml and robust.toml
#: (agents/pretrained/README.md).
PRETRAINED_MODELS = {"pretrained": PRETRAINED_DIR / "twin-edge" / "model.zip",
                     "pretrained-robust": PRETRAINED_DIR / "twin-robust" / "model.zip",
                     "pretrained-v2": PRETRAINED_DIR / "twin" / "model.zip",
                     "pretrained-v1": PRETRAINED_DIR / "model.zip",
                     "pretrained-robust-v1": PRETRAINED_DIR / "robust" / "model.zip"}
#: The version each plain name means now (its earlier versions are ``<name>-v<k>``), crash and ride controllers.
PRETRAINED_VERSIONS = {"pretrained": 3, "pretrained-robust": 2, "pretrained-ride": 4}
PRETRAINED = PRETRAINED_MODELS["pretrained"]
#: Shipped controllers of the ride-and-crash task (CrashSeatRide-v1): ``pretrained-ride`` (v4, version 3's recipe
#: with the spring-compensated teacher; agents/configs/ride-crash-compensated.toml), ``pretrained-ride-v3`` (trained
#: on v1's settled 6 s segments and the ``helicopter`` vibration preset: cloned from
#: ``ride-crash-switched-co+pretrained`` before the switched controllers subtracted the seat spring, then PPO;
#: agents/configs/ride-crash-settled.toml), ``pretrained-ride-v2`` (the same preset on v0's 3 s
#: segments; agents/configs/ride-crash-helicopter.toml) and ``pretrained-ride-v1`` (the ``tones`` preset, cloned
#: from ``ride-crash-switched+pretrained``; agents/configs/ride-crash.toml).  They read the ride observation, so
#: ``crashseat ride`` measures them, not ``crashseat evaluate`` (agents/pretrained/README.md).
RIDE_PRETRAINED_MODELS = {"pretrained-ride": PRETRAINED_DIR / "ride-compensated" / "model.zip",
                          "pretrained-ride-v3": PRETRAINED_DIR / "ride-settled" / "model.zip",
                          "pretrained-ride-v2": PRETRAINED_DIR / "ride-helicopter" / "model.zip",
                          "pretrained-ride-v1": PRETRAINED_DIR / "ride" / "model.zip"}


def evaluation_condition(config: dict) -> dict | None:
    """The env condition train.py's periodic grid evaluations ran under for a run ``config``: None (no noise,
    no lag) or ``{"sensor_noise_std", "mr_lag_s"}`` with the run's noise and the middle of its lag range.

    A config without ``eval_condition`` (saved before the key existed) was evaluated without either.
    """
    noise = float(config.get("sensor_noise_std", 0.0))
    low, high = (float(x) for x in config.get("mr_lag_s", (0.0, 0.0)))
    lag = 0.5 * (low + high)
    if config.get("eval_condition", "nominal") == "nominal" or (noise == 0 and lag == 0):
        return None
    return {"sensor_noise_std": noise, "mr_lag_s": lag}


def load_pretrained(name: str = "pretrained") -> SB3Policy:
    """A shipped controller (agents/pretrained/..., produced by train.py; see its README)."""
    shipped = {**PRETRAINED_MODELS, **RIDE_PRETRAINED_MODELS}
    if name not in shipped:
        raise ValueError(f"unknown pretrained policy {name!r}; valid: {', '.join(shipped)}")
    path = shipped[name]
    if not path.is_file():
        raise ValueError(f"the pretrained policy {str(path)!r} is not installed")
    from .policy import load_sb3_policy

    policy = load_sb3_policy(path)
    policy.name = name
    return policy


def __getattr__(name: str):
    """``SB3Policy`` and ``load_sb3_policy``, imported (with Stable-Baselines3 and torch) on first use."""
    if name in ("SB3Policy", "load_sb3_policy"):
        from . import policy

        return getattr(policy, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = ["SB3Policy", "load_sb3_policy", "load_pretrained", "evaluation_condition", "PRETRAINED", "PRETRAINED_VERSIONS",
           "PRETRAINED_MODELS", "RIDE_PRETRAINED_MODELS"]
