"""Shared set-up for the crashseat-env physics tests.

The package is imported from the repository root (``python3 -m pytest`` run
there puts it on ``sys.path``; the insert below makes plain ``pytest`` work too).
"""
from __future__ import annotations

import os
import sys
from pathlib import Path

# Under pytest-xdist every worker is a process of its own on a 2-core machine: one torch (OpenMP) and BLAS thread
# each, set before numpy or torch loads, so that two workers do not run four threads on two cores.  An explicit
# setting wins.
if os.environ.get("PYTEST_XDIST_WORKER"):
    for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(_var, "1")

import pytest

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from crashseat_env.physics import dynamics as dyn  # noqa: E402


@pytest.fixture(autouse=True, scope="session")
def _private_oracle_cache(tmp_path_factory):
    """Keep the suite's oracle cache out of the user's home cache."""
    import os

    old = os.environ.get("CRASHSEAT_CACHE_DIR")
    os.environ["CRASHSEAT_CACHE_DIR"] = str(tmp_path_factory.mktemp("oracle-cache"))
    yield
    if old is None:
        os.environ.pop("CRASHSEAT_CACHE_DIR", None)
    else:
        os.environ["CRASHSEAT_CACHE_DIR"] = old


def run_steps(params, force_cmd=None, n_steps=250, dt=dyn.DEFAULT_DT):
    """Step a batch ``n_steps`` times with a constant command; return (model, outputs list, states list)."""
    model = dyn.build_model(params, dt)
    state = dyn.initial_state(model)
    outs, states = [], []
    for _ in range(n_steps):
        state, out = dyn.step(model, state, force_cmd)
        outs.append(out)
        states.append(state)
    return model, outs, states


@pytest.fixture
def stepper():
    return run_steps
