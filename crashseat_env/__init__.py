"""crashseat-env: a vectorised crash-seat simulator of ARL-TR-6892 and Gymnasium environment for RL.

``import crashseat_env`` registers ``CrashSeat-v1`` with a single-env
``entry_point`` and a native ``vector_entry_point``::

    env = gymnasium.make("CrashSeat-v1", occupant="95M", pulse="sled")
    envs = gymnasium.make_vec("CrashSeat-v1", num_envs=1024, randomize=True)
    vec = crashseat_env.make_sb3_vec_env(1024, randomize=True)   # for Stable-Baselines3

and ``CrashSeatRide-v1``, the ride-and-crash task (flight vibration on a seat suspension, a crash at an
unknown moment; ``make_sb3_vec_env(256, task="ride-crash")``).
"""
__version__ = "0.2.0"

import importlib.abc as _abc
import importlib.util as _util
import sys as _sys
from pathlib import Path as _Path

#: The repository's top-level folders that install as subpackages of this one (pyproject's package-dir).
_SIBLING_SUBPACKAGES = ("baselines", "agents")


class _CheckoutFinder(_abc.MetaPathFinder):
    """In a source checkout, ``crashseat_env.baselines`` and ``crashseat_env.agents`` are the top-level
    ``baselines/`` and ``agents/`` folders (installed, they are inside this package and this finder is not used)."""

    def __init__(self, root: _Path):
        self.root = root

    def find_spec(self, fullname, path=None, target=None):
        head, _, sub = fullname.partition(".")
        if head != __name__ or sub not in _SIBLING_SUBPACKAGES:
            return None
        folder = self.root / sub
        return _util.spec_from_file_location(fullname, folder / "__init__.py",
                                             submodule_search_locations=[str(folder)])


_here = _Path(__file__).resolve().parent
if not (_here / "baselines").is_dir() and all((_here.parent / s / "__init__.py").is_file()
                                              for s in _SIBLING_SUBPACKAGES):
    _sys.meta_path.insert(0, _CheckoutFinder(_here.parent))

#: The registered id of the crash task; its version changes whenever what an agent sees or is scored on
#: changes (history in :class:`crashseat_env.envs.env.CrashSeatVectorEnv`'s docstring).
ENV_ID = "CrashSeat-v1"

import gymnasium as _gym

#: The env's own truncation at its defaults (max_episode_s = 0.25 s at dt = 1 ms), registered so that
#: ``gym.make(ENV_ID).spec.max_episode_steps`` says it.  With another ``max_episode_s`` or ``dt`` pass
#: ``max_episode_steps=round(max_episode_s / dt)`` to ``gym.make`` as well (its TimeLimit would cut first).
MAX_EPISODE_STEPS = 250

_gym.register(
    id=ENV_ID,
    entry_point="crashseat_env.envs.env:CrashSeatEnv",
    vector_entry_point="crashseat_env.envs.env:CrashSeatVectorEnv",
    max_episode_steps=MAX_EPISODE_STEPS,
)


#: The registered id of the ride-and-crash task: flight on a seat suspension, then maybe a crash
#: (:class:`crashseat_env.envs.ride_env.CrashSeatRideVectorEnv`); its registered length is the default 6 s segment.
RIDE_ENV_ID = "CrashSeatRide-v1"
RIDE_MAX_EPISODE_STEPS = 6000
#: The previous version (3 s segments, records from a fixed 0.5 s), kept registered for the runs made on it.
RIDE_ENV_ID_V0 = "CrashSeatRide-v0"

_gym.register(
    id=RIDE_ENV_ID,
    entry_point="crashseat_env.envs.ride_env:CrashSeatRideEnv",
    vector_entry_point="crashseat_env.envs.ride_env:CrashSeatRideVectorEnv",
    max_episode_steps=RIDE_MAX_EPISODE_STEPS,
)
_gym.register(
    id=RIDE_ENV_ID_V0,
    entry_point="crashseat_env.envs.ride_env:CrashSeatRideEnv",
    vector_entry_point="crashseat_env.envs.ride_env:CrashSeatRideVectorEnv",
    max_episode_steps=3000,
    kwargs={"segment_s": 3.0, "ride_settle_s": 0.5},     # v0's defaults (ride_env's version history)
)


def make_sb3_vec_env(num_envs: int = 1, **kwargs):
    """A Stable-Baselines3 ``VecEnv`` over one native :class:`~crashseat_env.envs.env.CrashSeatVectorEnv`
    (``task="ride-crash"``: over one :class:`~crashseat_env.envs.ride_env.CrashSeatRideVectorEnv`)."""
    from crashseat_env.envs.sb3 import CrashSeatSB3VecEnv

    return CrashSeatSB3VecEnv(num_envs, **kwargs)


#: Names of the package face imported on first use (so that ``import crashseat_env`` stays light): name -> the
#: module (under this package) that defines it.
_LAZY_NAMES = {"EnvConfig": "tasks.config", "CrashSeatVectorEnv": "envs.env", "CrashSeatEnv": "envs.env",
               "CrashSeatRideVectorEnv": "envs.ride_env", "CrashSeatRideEnv": "envs.ride_env",
               "Policy": "evaluation.policy", "make_params": "physics.params"}


def __getattr__(name: str):
    """The face's names of :data:`_LAZY_NAMES`, imported on first use: the environments (``envs/``), their typed
    arguments (``tasks/config.py``), the policy interface (``evaluation/policy.py``) and the parameter builder
    (``physics/params.py``)."""
    if name not in _LAZY_NAMES:
        raise AttributeError(f"module 'crashseat_env' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(f"{__name__}.{_LAZY_NAMES[name]}"), name)


def __dir__():
    return sorted(list(globals()) + list(_LAZY_NAMES))
