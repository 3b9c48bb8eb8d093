"""Counter-based random numbers for batches: a draw is a pure function of (seed, episode, stream, counter).

This module owns the environment's randomness.  Each system i of a batch has
its own integer seed; a draw is the SplitMix64 hash of the seed, the system's
episode number, a stream id (what the number is for) and a counter (which one
of them), so a system's numbers never depend on the batch size, on the other
systems or on the order of calls, and a batch of draws is a few vectorised
integer operations with no Python loop over systems.
"""
from __future__ import annotations

import numpy as np

_M1 = np.uint64(0xBF58476D1CE4E5B9)
_M2 = np.uint64(0x94D049BB133111EB)
_GOLDEN = np.uint64(0x9E3779B97F4A7C15)

#: Stream ids (what the draws are for).
STREAM_SCENARIO = 1
STREAM_NOISE = 2
STREAM_VIBRATION = 19   # flight vibration of the ride task (ride.py)
STREAM_FLIGHT = 20      # whether and when the ride task's crash comes (ride_task.py)


def _mix(z: np.ndarray) -> np.ndarray:
    z = (z ^ (z >> np.uint64(30))) * _M1
    z = (z ^ (z >> np.uint64(27))) * _M2
    return z ^ (z >> np.uint64(31))


def bits(seed, episode, stream: int, counter) -> np.ndarray:
    """64 random bits per element (arrays broadcast)."""
    with np.errstate(over="ignore"):
        s = np.asarray(seed, dtype=np.uint64)
        z = _mix(s * _GOLDEN + np.uint64(stream))
        z = _mix(z + np.asarray(episode, dtype=np.uint64) * _GOLDEN)
        z = _mix(z + np.asarray(counter, dtype=np.uint64) * _GOLDEN + np.uint64(1))
    return z


def uniform(seed, episode, stream: int, counter) -> np.ndarray:
    """Uniform draws in [0, 1) (53 bits)."""
    return (bits(seed, episode, stream, counter) >> np.uint64(11)).astype(np.float64) * (1.0 / 9007199254740992.0)


def normal(seed, episode, stream: int, counter) -> np.ndarray:
    """Standard normal draws (Box-Muller on two uniform streams)."""
    c = np.asarray(counter, dtype=np.uint64) * np.uint64(2)
    u1 = uniform(seed, episode, stream, c)
    u2 = uniform(seed, episode, stream, c + np.uint64(1))
    return np.sqrt(-2.0 * np.log1p(-u1)) * np.cos(2.0 * np.pi * u2)


def seed_from_entropy() -> int:
    """A fresh 63-bit seed from the operating system (used when no seed is given)."""
    return int(np.random.SeedSequence().entropy % (2 ** 63))


def system_keys(seed: int, n: int) -> np.ndarray:
    """The 64-bit keys of ``n`` systems reset with ``seed``: system i takes ``seed + i`` (as Gymnasium's
    ``SyncVectorEnv`` seeds its sub-environments), used as it is below 2**64 and otherwise folded to 64 bits
    by NumPy's ``SeedSequence``, so that every seed Gymnasium accepts works and none wraps onto another."""
    seed = int(seed)
    if seed + n <= 2 ** 64:
        return np.uint64(seed) + np.arange(n, dtype=np.uint64)
    return np.array([v if v < 2 ** 64 else int(np.random.SeedSequence(v).generate_state(1, np.uint64)[0])
                     for v in range(seed, seed + n)], dtype=np.uint64)

