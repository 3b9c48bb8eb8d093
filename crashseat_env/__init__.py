"""crashseat-env: a vectorised crash-seat simulator of ARL-TR-6892 and Gymnasium environment for RL.

``import crashseat_env`` registers ``CrashSeat-v1`` with a single-env
``entry_point`` and a native ``vector_entry_point``::

    env = gymnasium.make("CrashSeat-v1", occupant="95M", pulse="sled")
    envs = gymnasium.make_vec("CrashSeat-v1", num_envs=1024, randomize=True)
    vec = crashseat_env.make_sb3_vec_env(1024, randomize=True)   # for Stable-Baselines3
"""
__version__ = "0.1.0"

#: The registered id of the crash task; its version changes whenever what an agent sees or is scored on
#: changes (history in :class:`crashseat_env.env.CrashSeatVectorEnv`'s docstring).
ENV_ID = "CrashSeat-v1"

import gymnasium as _gym

_gym.register(
    id=ENV_ID,
    entry_point="crashseat_env.env:CrashSeatEnv",
    vector_entry_point="crashseat_env.env:CrashSeatVectorEnv",
)


def make_sb3_vec_env(num_envs: int = 1, **kwargs):
    """A Stable-Baselines3 ``VecEnv`` over one native :class:`~crashseat_env.env.CrashSeatVectorEnv`."""
    from .sb3 import CrashSeatSB3VecEnv

    return CrashSeatSB3VecEnv(num_envs, **kwargs)
