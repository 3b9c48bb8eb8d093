"""The control pipeline's transforms in plain NumPy (no SB3): the history of observations a policy sees and the
relative and cubic action mappings.

This module owns :func:`check_history_lags` and :class:`ObsHistory` (each system's observations now and some
decisions ago), the relative mapping's reference force (:func:`reference_force_N`, :func:`relative_force_N`) and
the cubic mapping (:func:`cubic_force_N`, :func:`force_to_cubic_action`).  The SB3 vec-env wrappers of training
(:mod:`crashseat_env.agents.wrappers`) and the evaluation adapter (:class:`crashseat_env.agents.pipeline.SB3Policy`)
both apply them, so training and evaluation agree; the config and the command line read them without loading
SB3 or torch.
"""
from __future__ import annotations

import numpy as np

from crashseat_env.physics.params import MR_MAX_FORCE_N


def check_history_lags(lags) -> tuple[int, ...]:
    """``lags`` as a sorted tuple of distinct positive integers (decisions back); ValueError otherwise."""
    if not isinstance(lags, (list, tuple)) or not all(
            isinstance(k, (int, np.integer)) and not isinstance(k, bool) and 1 <= k <= 1000 for k in lags):
        raise ValueError(f"history_lags must be a list of integers from 1 to 1000 (decisions back), got {lags!r}")
    if len(set(int(k) for k in lags)) != len(lags):
        raise ValueError(f"history_lags must not repeat a lag, got {lags!r}")
    return tuple(sorted(int(k) for k in lags))


class ObsHistory:
    """Each system's observation now and ``lags`` decisions ago, side by side: (N, d * (1 + len(lags))).

    A ring buffer per system.  :meth:`start` fills a system's whole past with
    one observation (the first of an episode: before it the seat was at rest,
    so the past looked the same); :meth:`push` records the next decision's.
    Training (:class:`History`) and evaluation (:class:`crashseat_env.agents.pipeline.SB3Policy`)
    use this one class, so they stack alike.
    """

    def __init__(self, lags):
        self.lags = check_history_lags(lags)
        self.depth = (max(self.lags) if self.lags else 0) + 1
        self._buf = None
        self._pos = None

    def start(self, obs, mask=None) -> None:
        obs = np.asarray(obs)
        if self._buf is None or self._buf.shape[1:] != obs.shape:
            self._buf = np.repeat(obs[None], self.depth, axis=0)
            self._pos = np.zeros(len(obs), dtype=np.int64)
            return
        rows = slice(None) if mask is None else np.asarray(mask, dtype=bool)
        self._buf[:, rows] = obs[rows]

    def push(self, obs, mask=None) -> None:
        rows = np.arange(len(obs)) if mask is None else np.nonzero(mask)[0]
        self._pos[rows] = (self._pos[rows] + 1) % self.depth
        self._buf[self._pos[rows], rows] = np.asarray(obs)[rows]

    def stacked(self, now=None) -> np.ndarray:
        """Now (or ``now`` in place of the latest entry) and the lagged observations, concatenated."""
        rows = np.arange(self._buf.shape[1])
        parts = [self._buf[self._pos, rows] if now is None else now]
        parts += [self._buf[(self._pos - k) % self.depth, rows] for k in self.lags]
        return np.concatenate(parts, axis=-1)


#: Relative action mapping: force = reference * (RELATIVE_CENTER + RELATIVE_SPAN * a) for a in [-1, 1].
RELATIVE_CENTER, RELATIVE_SPAN = 1.5, 1.3
#: Deceleration length of the reference force (m): the stroke plus a typical floor travel during the pulse.
REFERENCE_TRAVEL_M = 0.7


def reference_force_N(obs) -> np.ndarray:
    """A per-system force scale from two basic observations the seat latches at impact (N,):
    ``W * (1 + dv**2 / (2 g L))`` with ``W`` the seat-pan weight, ``dv`` the descent rate and
    ``L`` = :data:`REFERENCE_TRAVEL_M`.  The oracle's forces on the evaluation grids lie between
    about 0.9 and 2.2 times it."""
    from crashseat_env.evaluation.policy import decode
    from crashseat_env.physics.pulses import G

    d = decode(np.asarray(obs)[:, :10])
    dv = d["impact_floor_velocity_mps"]
    return np.maximum(d["seat_pan_weight_N"], 1.0) * (1.0 + dv ** 2 / (2.0 * G * REFERENCE_TRAVEL_M))


def relative_force_N(action, reference_N) -> np.ndarray:
    """The force of a relative action (N,), within [0, 15 kN]."""
    a = np.clip(np.asarray(action, dtype=np.float64).reshape(len(reference_N), -1)[:, 0], -1.0, 1.0)
    return np.clip(reference_N * (RELATIVE_CENTER + RELATIVE_SPAN * a), 0.0, MR_MAX_FORCE_N)


def cubic_force_N(action) -> np.ndarray:
    """The force of a ``cubic`` action: ``15 kN * ((a + 1) / 2) ** 3`` for ``a`` clipped to [-1, 1].

    0 N at -1, ~15 N at -0.8, ~234 N at -0.5, ~1.9 kN at 0 and 15 kN at 1: the same exploration noise in
    the action is a few newtons near 0 N (the ride band of the ride-crash task, 0-100 N) and kilonewtons near
    the top (a crash), where the absolute mapping's is ~1.6 kN everywhere (log std -1.5)."""
    a = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
    return MR_MAX_FORCE_N * ((a + 1.0) * 0.5) ** 3


def force_to_cubic_action(force_N) -> np.ndarray:
    """The inverse of :func:`cubic_force_N` (force clipped to [0, 15 kN])."""
    f = np.clip(np.asarray(force_N, dtype=np.float64), 0.0, MR_MAX_FORCE_N)
    return 2.0 * np.cbrt(f / MR_MAX_FORCE_N) - 1.0
