"""Batch rollouts of the simulator: constant or callback force commands, recorded histories.

This module owns the loop that drives the simulator step (:func:`step_function`: the compiled kernel by
default, or the NumPy reference :func:`crashseat_env.physics.dynamics.step`) over a fixed horizon for the CLI, the
validation and the benchmarks, the oracle's lean loop over precomputed commands (:func:`rollout_loads`: four
outputs recorded, compiled steps on the kernel's backend), and the choice of that step (:data:`BACKENDS`,
:data:`DEFAULT_BACKEND`) and of the backend's pieces of a reset (:func:`row_copy`,
:func:`restart_function`).  It is not the Gymnasium environment; it holds no RNG and no reward.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import dynamics as dyn
from crashseat_env.common.checks import finite_number
from .injury import EpisodeSummary, new_summary, update_summary
from .params import SimParams

DEFAULT_HORIZON_S = 0.25
#: The simulator steps a caller may choose (``backend=``): the NumPy reference,
#: :func:`crashseat_env.physics.dynamics.step`,
#: and the compiled kernel, :func:`crashseat_env.physics.kernel.step` (Numba, imported on its first use), equal to it
#: bit for bit (tests/test_kernel.py).  The kernel is the default; ``"numpy"`` is the readable reference.
BACKENDS = ("numpy", "numba")
DEFAULT_BACKEND = "numba"
RECORDED = ("t_s", "lumbar_N", "stroke_m", "stroke_rate_mps", "ea_force_N", "seat_acc_mps2", "floor_acc_mps2",
            "head_acc_mps2", "end_stop_N", "leg_N", "buttocks_N", "boot_N", "seat_vel_mps", "floor_vel_mps")


def _by_backend(backend: str, numpy_value, kernel_name: str):
    """``numpy_value`` for ``"numpy"``, the kernel's attribute ``kernel_name`` for ``"numba"`` (Numba and the kernel
    imported here, on first use)."""
    if backend == "numpy":
        return numpy_value
    if backend == "numba":
        from . import kernel
        return getattr(kernel, kernel_name)
    raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {backend!r}")


def step_function(backend: str = DEFAULT_BACKEND):
    """The simulator step of ``backend`` (one of :data:`BACKENDS`), a function ``(model, state, force) ->
    (state, outputs)``; ``"numba"`` imports Numba and the kernel here, on first use."""
    return _by_backend(backend, dyn.step, "step")


def restart_function(backend: str = DEFAULT_BACKEND):
    """The restart of some systems of ``backend``, ``(model, state, rows) -> (state rows, first outputs)``, the state's
    rows put back at the 1 g equilibrium in place: :func:`crashseat_env.physics.dynamics.restart_rows` (``"numpy"``) or
    its compiled twin :func:`crashseat_env.physics.kernel.restart_rows` (``"numba"``), equal bit for bit."""
    return _by_backend(backend, dyn.restart_rows, "restart_rows")


def row_copy(backend: str = DEFAULT_BACKEND):
    """The row copy of ``backend`` for :func:`crashseat_env.physics.rows.update_systems_from`'s ``copy``: None (its
    NumPy operations) for ``"numpy"``, the compiled one (:data:`crashseat_env.physics.kernel.ROW_COPY`) for ``"numba"``;
    either writes the same values."""
    return _by_backend(backend, None, "ROW_COPY")


def _check_horizon(horizon_s) -> float:
    horizon_s = finite_number("horizon_s", horizon_s)
    if not 0 < horizon_s <= 10.0:
        raise ValueError(f"horizon_s must be in (0, 10] s, got {horizon_s!r}")
    return horizon_s


def horizon_steps(model: dyn.SimModel, horizon_s: float) -> int:
    """The number of steps :func:`rollout` runs for ``horizon_s`` (checked: in (0, 10] s, at least one step)."""
    horizon_s = _check_horizon(horizon_s)
    if horizon_s < model.dt * (1 - 1e-9):
        raise ValueError(f"horizon_s must be at least one control step ({model.dt:g} s), got {horizon_s!r}")
    return int(round(horizon_s / model.dt))


@dataclass(frozen=True)
class RolloutResult:
    model: dyn.SimModel
    summary: EpisodeSummary
    history: dict  # name -> (T, N) array, empty if not recorded
    final_state: dyn.SimState


def rollout(params: SimParams, force_N=None, controller=None, horizon_s: float = DEFAULT_HORIZON_S,
            dt: float = dyn.DEFAULT_DT, record: bool = False, model: dyn.SimModel | None = None,
            backend: str = DEFAULT_BACKEND) -> RolloutResult:
    """Run every system of ``params`` for ``horizon_s`` seconds.

    ``force_N`` is a constant MREA command (scalar or (N,)); ``controller``, if
    given, is called as ``controller(outputs, state) -> force (N,)`` after every
    step (the first command is ``force_N`` or 0).  Passive systems ignore commands.
    ``backend`` picks the step (:func:`step_function`).
    """
    step = step_function(backend)
    horizon_s = _check_horizon(horizon_s)
    model = model or dyn.build_model(params, dt)
    n_steps = horizon_steps(model, horizon_s)
    state = dyn.initial_state(model)
    summary = new_summary(model.n)
    cmd = dyn.check_command(force_N, model.n)
    hist = {k: [] for k in RECORDED} if record else {}
    for _ in range(n_steps):
        state, out = step(model, state, cmd)
        summary = update_summary(summary, out)
        if record:
            for k in RECORDED:
                hist[k].append(getattr(out, k))
        if controller is not None:
            cmd = dyn.check_command(controller(out, state), model.n)
    history = {k: np.array(v) for k, v in hist.items()}
    return RolloutResult(model, summary, history, state)


def rollout_loads(model: dyn.SimModel, commands, backend: str = DEFAULT_BACKEND) -> dict:
    """Run every system of ``model`` for ``T`` steps under precomputed commands ``commands`` (T, N) (row ``k``
    the command of step ``k``), recording only what a schedule optimiser reads: ``{"lumbar": (N, T) per-step
    lumbar maxima (``lumbar_step_max_N``), "peak", "stroke", "hit", "impact"}`` (the episode summary's
    ``peak_lumbar_N``, ``stroke_max_m``, ``end_stop_hit``, ``end_stop_impact_mps``).

    The same numbers, bit for bit, as :func:`rollout` with a controller returning those rows (the summary's
    folds of those four fields, in its order); on the compiled backend each step computes only these outputs
    (:func:`crashseat_env.physics.kernel.step_loads`) and no Python callback runs between steps."""
    cmds = np.asarray(commands)
    if np.iscomplexobj(cmds) or cmds.ndim != 2 or cmds.shape[1] != model.n or cmds.shape[0] < 1:
        raise ValueError(f"commands must be a real array (T, {model.n}) with T >= 1, got shape {cmds.shape} "
                         f"of {cmds.dtype}")
    cmds = np.ascontiguousarray(cmds, dtype=float)
    if not np.isfinite(cmds).all():
        k, i = np.argwhere(~np.isfinite(cmds))[0]
        raise ValueError(f"commands must be finite, got {float(cmds[k, i])!r} (step {int(k)}, system {int(i)})")
    n_steps, n = cmds.shape
    lumbar = np.empty((n_steps, n))
    peak = np.full(n, -np.inf)
    stroke_max, impact_max = np.zeros(n), np.zeros(n)
    hit = np.zeros(n, dtype=bool)
    if backend == "numba":                  # the kernel's loop: its steps fused where the model allows
        from . import kernel
        kernel.rollout_loads(model, cmds, lumbar, peak, stroke_max, hit, impact_max)
        return {"lumbar": lumbar.T, "peak": peak, "stroke": stroke_max, "hit": hit, "impact": impact_max}
    ref = step_function(backend)

    def step(m, st, cmd):
        st, o = ref(m, st, cmd)
        return st, (o.lumbar_step_max_N, o.stroke_m, o.end_stop_N, o.end_stop_impact_mps)
    state = dyn.initial_state(model)
    for k in range(n_steps):
        state, (lum, stroke, f_es, impact) = step(model, state, cmds[k])
        lumbar[k] = lum
        peak = np.where(lum > peak, lum, peak)          # update_summary's folds, in its order
        stroke_max = np.maximum(stroke_max, stroke)
        hit = hit | (impact > 0) | (f_es > 0)
        impact_max = np.maximum(impact_max, impact)
    return {"lumbar": lumbar.T, "peak": peak, "stroke": stroke_max, "hit": hit, "impact": impact_max}


def full_stroke_constant_force(params: SimParams, device: str = "coulomb", iterations: int = 40,
                               lo_N: float = 0.0, hi_N: float = 60e3, horizon_s: float = DEFAULT_HORIZON_S,
                               dt: float = dyn.DEFAULT_DT):
    """Per system, the constant absorber force that just uses the whole stroke ("soft landing").

    Bisection, all systems in one batch.  ``device="coulomb"``: a pure
    constant force (the passive absorber with its load set); ``"mrea"``: a
    constant MREA command (yield force, plus the device's viscous term),
    limited to the MR saturation.  Returns ``(force_N, summary, feasible)``:
    the smallest force found without an end-stop hit (to 60 kN / 2**40),
    its episode summary, and whether it avoids the end-stop at all.
    """
    import dataclasses

    n = params.n
    _check_horizon(horizon_s)
    if device == "coulomb":
        def run(force):
            q = dataclasses.replace(params, flea_load_N=force, absorber_kind=np.zeros(n),
                                    absorber_name=("passive",) * n)
            return rollout(q, horizon_s=horizon_s, dt=dt).summary

        def probe(force):                   # run's hit and stroke (rollout_loads: the same numbers)
            model = dyn.build_model(dataclasses.replace(params, flea_load_N=force, absorber_kind=np.zeros(n),
                                                        absorber_name=("passive",) * n), dt)
            return rollout_loads(model, np.zeros((horizon_steps(model, horizon_s), n)))
    elif device == "mrea":
        hi_N = min(hi_N, float(params.mr_max_force_N.min()))
        q = dataclasses.replace(params, absorber_kind=np.ones(n), absorber_name=("mrea",) * n)
        model = dyn.build_model(q, dt)

        def run(force):
            return rollout(q, force_N=force, horizon_s=horizon_s, model=model).summary

        def probe(force):
            cmd = dyn.check_command(force, n)
            return rollout_loads(model, np.broadcast_to(cmd, (horizon_steps(model, horizon_s), n)))
    else:
        raise ValueError(f"device must be 'coulomb' or 'mrea', got {device!r}")
    lo, hi = np.full(n, lo_N), np.full(n, hi_N)
    for _ in range(iterations):             # the bisection reads only the end-stop hit and the stroke
        mid = 0.5 * (lo + hi)
        r = probe(mid)
        ok = ~r["hit"] & (r["stroke"] <= params.stroke_limit_m)
        hi = np.where(ok, mid, hi)
        lo = np.where(ok, lo, mid)
    s = run(hi)
    return hi, s, ~s.end_stop_hit
