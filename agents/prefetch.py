"""The policy-independent evaluations of a train.py run, solved in a worker process while the policy trains.

This module owns :class:`Prefetch`.  Two parts of a run's evaluations do not depend on the policy being
trained: the oracle bound of the scenarios that select its best model (a fresh oracle cache takes about 50 s
on one core for the 48 validation crashes: docs/BENCHMARKS.md) and the final table's rows of the baselines and the oracle (about a
minute more, the MPC's included).  With ``background_workers`` 1, train.py submits both before its env is
built and they run in one spawned worker process, BLAS and OpenMP limited to one thread there, on the core
that the training (one thread) leaves free.  The results are those of the same calls in the main process:
the calls are deterministic and the oracle's disk cache is keyed by scenario (tests/test_prefetch.py).

With 0 workers (or a budget below :data:`MIN_BACKGROUND_TIMESTEPS`) nothing is started and each job runs in
the main process when its result is first asked for.  A worker that dies is replaced by that fallback, with
a note; an exception raised by a job is raised again where its result is asked for.  The worker's own output
(the oracle's progress bars) goes to ``background.log`` in the run directory, not to the terminal.
"""
from __future__ import annotations

import concurrent.futures as cf
import multiprocessing
import sys
from contextlib import redirect_stderr, redirect_stdout
from pathlib import Path

import numpy as np

from crashseat_env.evaluation import evaluate as ev

from .registry import resolve_policy

#: Runs with fewer timesteps to go start no worker: its start-up (a few seconds of imports) would outlast the
#: training it overlaps.
MIN_BACKGROUND_TIMESTEPS = 100_000
#: A worker's thread limits (threadpoolctl), held for the worker's life.
_LIMITS = None


def oracle_peaks(grid: list[dict], env_kwargs: dict | None = None) -> np.ndarray:
    """The oracle's peak lumbar load (N) on every scenario of ``grid``: the selection bound."""
    records = ev.run_policy(resolve_policy("oracle"), grid, env_kwargs=env_kwargs)["records"]
    return np.array([r["peak_lumbar_N"] for r in records])


def policy_results(name: str, grid: list[dict]) -> dict:
    """``evaluate.run_policy`` of the registered controller ``name`` on ``grid``, with time series."""
    return ev.run_policy(resolve_policy(name), grid, record=True)


def _limit_threads() -> None:
    from threadpoolctl import threadpool_limits

    global _LIMITS
    _LIMITS = threadpool_limits(1)


def _run_logged(log: str | None, fn, args):
    if log is None:
        return fn(*args)
    with open(log, "a") as fh, redirect_stdout(fh), redirect_stderr(fh):
        return fn(*args)


class Prefetch:
    """Named jobs ``fn(*args)`` (module-level functions) computed in ``workers`` processes (0: in this process,
    when first asked for).  ``log``: a file the workers' output is appended to."""

    def __init__(self, workers: int = 0, log: str | Path | None = None):
        if isinstance(workers, bool) or not isinstance(workers, int) or workers < 0:
            raise ValueError(f"background_workers must be a non-negative integer, got {workers!r}")
        self.log = None if log is None else str(log)
        self._pool = None
        if workers:
            self._pool = cf.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                                initializer=_limit_threads)
        self._jobs: dict = {}               # key -> (fn, args, future or None)
        self._done: dict = {}

    @property
    def background(self) -> bool:
        """Whether jobs run in worker processes."""
        return self._pool is not None

    def submit(self, key, fn, *args) -> None:
        """Start job ``key`` (again, if it was submitted before)."""
        self._done.pop(key, None)
        future = None if self._pool is None else self._pool.submit(_run_logged, self.log, fn, args)
        self._jobs[key] = (fn, args, future)

    def submitted(self, key) -> bool:
        return key in self._jobs

    def ready(self, key) -> bool:
        """Whether asking for job ``key`` returns without waiting for a worker (an in-process job computes
        then)."""
        future = self._jobs[key][2]
        return future is None or future.done()

    def result(self, key):
        """Job ``key``'s result, waiting for its worker if need be."""
        if key in self._done:
            return self._done[key]
        fn, args, future = self._jobs[key]
        if future is None:
            value = fn(*args)
        else:
            try:
                value = future.result()
            except cf.process.BrokenProcessPool:
                print(f"note: the background worker stopped; computing {key!r} here", file=sys.stderr)
                value = fn(*args)
        self._done[key] = value
        return value

    def close(self) -> None:
        """Stop the workers (jobs not started are cancelled; one running is left to end on its own)."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
