"""A differentiable torch twin of the crash task's control step, for training a policy by backpropagation
through time (agents/twin_train.py).

This module owns the twin: :class:`TwinBatch` (a batch of crashes' propagators and constants, made once with
the simulator's own ``dynamics.build_model`` and turned into float64 tensors), :func:`twin_step` (one control
step of every system of the batch) and :func:`initial` / :func:`observation` (the basic observation,
``crashseat_env.tasks.task.BASIC_OBS``).  It re-implements, in torch and batched, what
``crashseat_env.physics.dynamics.step``
does off the end-stop, for the crash task's MREA (no off-state yield, no suspension, the foot held with exact
kinematics: the default leg; the MR lag is modelled; sensor noise is the caller's, added to the observations it
hands the policy):

* the linear part: the model's own exact free propagator over ``dt`` (``SimModel.prop``: state, floor
  acceleration with its first-order hold, the constant seat force, the leg's held remainder and its ramp);
* the absorber: the command clipped to ``0 .. mr_max_force_N`` (with ``mr_lag_s`` > 0, the yield force following
  it with that first-order lag, averaged exactly over the step, as ``dynamics._capacity``); the Coulomb force that would
  stop the stroke at the end of the step, clipped to that capacity and to the device limit (``dynamics.limit_law``, the
  MR viscous
  term's), added through its propagator column; sticking (the clipped force equal to the one that stops the
  stroke) sets the stroke rate to exactly 0 and keeps a stuck seat's stroke, as the simulator does;
* the leg: a torch port of ``leg.held_force`` (the exact two-link chain, foot held, saturation), so the
  gradient flows through it (``leg_grad=False`` computes it without gradient instead);
* the end-stop: **not modelled**.  A step whose stroke passes the limit is where the simulator re-runs the step
  in sub-steps with the stop's spring; the twin carries on as if the stroke were unlimited, and the training
  loss keeps the policy off the stop with a penalty on the stroke beyond the limit minus a margin.  The twin
  reports the stroke so that the caller can tell (``TwinBatch.stroke_limit``).

Agreement with the real (compiled) simulator, tests/test_twin.py: the same crashes and command sequence give
the same lumbar load, stroke and observations to about 1e-9 relative off the end-stop.  ``crashseat_env``
itself never imports torch: only agents/ does.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import torch

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics import leg as leg_mod
from crashseat_env.physics.params import HIP_EXT_LINEAR, HIP_FLEX, KNEE_EXT, KNEE_FLEX, MR_MAX_FORCE_N, SimParams
from crashseat_env.physics.pulses import pulse_accel
from crashseat_env.tasks.task import BASIC_OBS, OBS_BOUND

_OBS_SCALE = torch.tensor([s for _, s in BASIC_OBS], dtype=torch.float64)
PELVIS, ABDOMEN, FOOT, SEAT, VS = dyn.PELVIS, dyn.ABDOMEN, dyn.FOOT, dyn.SEAT, dyn.VS
NDOF = dyn.NDOF


@dataclass
class TwinBatch:
    """A batch of B crashes for the twin: per-system tensors (B,) or (B, ...), float64, and the floor motion
    over ``steps`` control steps (``a0``, ``floor_v``, ``t``: (steps + 1, B), at the steps' ends, index 0 the
    start), computed with the simulator's arithmetic (``pulse_accel``, the trapezoid floor velocity)."""

    n: int
    dt: float
    steps: int
    P: torch.Tensor            # (B, NX, NCOL) free propagator over dt
    column: torch.Tensor       # (B, NX) its seat-force column
    bvs: torch.Tensor          # (B,) the stroke rate's response to the seat force
    w: torch.Tensor            # (B,) constant seat force: minus the static weight on the absorber
    absorber_static: torch.Tensor
    c0: torch.Tensor           # MR viscous term (N s/m)
    fmax: torch.Tensor
    leg_k0: torch.Tensor
    leg_c0: torch.Tensor
    leg: dict                  # the leg geometry's per-system constants
    k_lumbar: torch.Tensor
    c_lumbar: torch.Tensor
    static_lumbar: torch.Tensor
    k_buttocks: torch.Tensor
    c_buttocks: torch.Tensor
    m_seat: torch.Tensor
    weight: torch.Tensor       # seat-pan weight at 1 g (observation 8)
    impact_v: torch.Tensor     # floor velocity at impact (observation 9)
    stroke_limit: torch.Tensor
    lag_decay: torch.Tensor    # (B,) the MR yield force's first-order lag over a step: exp(-dt / lag), 0 without
    lag_avg_gap: torch.Tensor  # (B,) its exact average over the step: lag / dt (1 - decay), 0 without
    a0: torch.Tensor           # (steps + 1, B) floor acceleration
    floor_v: torch.Tensor      # (steps + 1, B) floor velocity
    t: torch.Tensor            # (steps + 1, B) time

    @classmethod
    def from_params(cls, params: SimParams, steps: int, dt: float = dyn.DEFAULT_DT) -> "TwinBatch":
        """The twin of ``params`` (MREA systems, one crash each) over ``steps`` control steps of ``dt``."""
        if not isinstance(steps, (int, np.integer)) or isinstance(steps, bool) or steps < 1:
            raise ValueError(f"steps must be a positive integer, got {steps!r}")
        p = params
        bad = [(name, i) for name, ok in (
            ("absorber (the twin drives an MREA)", p.absorber_kind > 0.5),
            ("mr_offstate_yield_N (0)", p.mr_offstate_yield_N == 0),
            ("suspension_stiffness_N_per_m (0)", p.suspension_stiffness_N_per_m == 0),
            ("leg_exact (1: exact kinematics)", p.leg_exact > 0.5), ("leg_sliding (0: foot held)", p.leg_sliding < 0.5))
            for i in np.nonzero(~np.asarray(ok))[0][:1]]
        if bad:
            name, i = bad[0]
            raise ValueError(f"the twin models the crash task's MREA with the default leg only: system {i} has an unsupported {name}")
        model = dyn.build_model(p, dt)
        f64 = lambda a: torch.as_tensor(np.ascontiguousarray(a, dtype=np.float64))   # noqa: E731
        P = f64(model.prop)
        g = model.leg_geometry
        leg = {name: f64(getattr(g, name)) for name in ("height0_m", "alpha0", "phi0", "scale", "c_hip", "c_knee",
                                                          "horiz_m")}
        leg.update({name: f64(getattr(g, "_" + name)) for name in ("rsat_sq", "sum_sq", "diff_sq", "inv_2ll",
                                                                    "inv_2lt", "ll")})
        # the floor motion at the steps' ends, as dynamics.step computes it (t accumulated by + dt)
        ts = [np.zeros(p.n)]
        for _ in range(steps):
            ts.append(ts[-1] + dt)
        t = np.stack(ts)
        a = np.stack([pulse_accel(tk, p.pulse_table, p.pulse_table_dt_s, model.pulse_flat, model.pulse_row_offset)
                      for tk in t])
        lag = p.mr_lag_s
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):   # dynamics._capacity's arithmetic
            decay = np.where(lag > 0, np.exp(-dt / np.where(lag > 0, lag, 1.0)), 0.0)
            avg_gap = np.where(lag > 0, lag / dt * (1.0 - decay), 0.0)
        v = [-p.pulse_dv_mps.copy()]
        for k in range(steps):
            v.append(v[-1] + 0.5 * dt * (a[k] + a[k + 1]))
        return cls(
            n=p.n, dt=float(dt), steps=int(steps), P=P, column=P[:, :, dyn.COL_FSEAT].clone(),
            bvs=P[:, VS, dyn.COL_FSEAT].clone(), w=f64(-model.absorber_static_N),
            absorber_static=f64(model.absorber_static_N), c0=f64(model.mr_viscous),
            fmax=f64(np.where(model.is_mrea, p.mr_max_force_N, np.inf)), leg_k0=f64(model.leg_k0),
            leg_c0=f64(model.leg_c0), leg=leg, k_lumbar=f64(p.k_lumbar), c_lumbar=f64(p.c_lumbar),
            static_lumbar=f64(model.static_load_N[:, 2]), k_buttocks=f64(p.k_buttocks), c_buttocks=f64(p.c_buttocks),
            m_seat=f64(model.masses[:, SEAT]), weight=f64(model.static_load_N[:, 3]), impact_v=f64(-p.pulse_dv_mps),
            stroke_limit=f64(p.stroke_limit_m), lag_decay=f64(decay), lag_avg_gap=f64(avg_gap), a0=f64(a), floor_v=f64(np.stack(v)), t=f64(t))

    def select(self, idx) -> "TwinBatch":
        """The systems ``idx`` of the batch (a new batch; the floor motion's time axis is kept)."""
        idx = torch.as_tensor(np.asarray(idx, dtype=np.int64))
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name in ("a0", "floor_v", "t"):
                v = v[:, idx]
            elif f.name == "leg":
                v = {k: a[idx] for k, a in v.items()}
            elif isinstance(v, torch.Tensor):
                v = v[idx]
            out[f.name] = v
        out["n"] = int(idx.numel())
        return TwinBatch(**out)

    def with_lag(self, lag_s) -> "TwinBatch":
        """The batch with MR lags ``lag_s`` (B,) in seconds (>= 0) instead of its own (a new batch)."""
        lag = np.asarray(lag_s, dtype=np.float64)
        if lag.shape != (self.n,) or not np.all(np.isfinite(lag) & (lag >= 0)):
            raise ValueError(f"lag_s must be {self.n} finite non-negative seconds, got {lag_s!r}")
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            decay = np.where(lag > 0, np.exp(-self.dt / np.where(lag > 0, lag, 1.0)), 0.0)
            avg_gap = np.where(lag > 0, lag / self.dt * (1.0 - decay), 0.0)
        return dataclasses.replace(self, lag_decay=torch.as_tensor(decay), lag_avg_gap=torch.as_tensor(avg_gap))


@dataclass
class TwinState:
    """The twin's state of every system: x (B, NX), the leg force and its remainder at the previous step, the
    MR yield force (it follows the command with the first-order lag ``mr_lag_s``; the command itself without)."""

    x: torch.Tensor
    leg_force: torch.Tensor
    leg_res_prev: torch.Tensor
    mr_force: torch.Tensor


def held_force(leg: dict, delta, delta_dot, foot_x):
    """``crashseat_env.physics.leg.held_force`` in torch (the same kinematics, laws and saturation)."""
    d = foot_x
    r2 = d * d
    hl = torch.sqrt(torch.clamp(leg["rsat_sq"] - r2, min=0.0))
    h_free = leg["height0_m"] - delta
    h = torch.maximum(torch.minimum(h_free, hl), -hl)
    delta_dot = delta_dot * (h == h_free).to(delta_dot.dtype)
    r2 = r2 + h * h
    r = torch.sqrt(r2)
    cphi = torch.clamp((leg["sum_sq"] - r2) * leg["inv_2ll"], min=leg_mod._COS_KNEE_MAX, max=leg_mod._COS_KNEE_MIN)
    phi = torch.arccos(cphi)
    cpsi = torch.clamp((leg["diff_sq"] + r2) * leg["inv_2lt"] / r, min=-1 + leg_mod._EPS, max=1 - leg_mod._EPS)
    theta_hip = leg["alpha0"] - (torch.atan2(h, d) - torch.arccos(cpsi))
    theta_knee = leg["phi0"] - phi
    spsi = torch.sqrt(1.0 - cpsi * cpsi)
    q = (1.0 - leg["diff_sq"] / r2) * leg["inv_2lt"] / spsi * h / r
    j_hip = d / r2 + q
    j_knee = h / (torch.sqrt(1.0 - cphi * cphi) * leg["ll"])
    a, b = HIP_FLEX
    tau_h = a * torch.expm1(b * torch.clamp(theta_hip, min=0.0)) + HIP_EXT_LINEAR * torch.clamp(theta_hip, max=0.0)
    af, bf = KNEE_FLEX
    ae, be = KNEE_EXT
    arg = bf * torch.clamp(theta_knee, min=0.0) + be * torch.clamp(-theta_knee, min=0.0)
    tau_k = torch.expm1(arg) * torch.where(theta_knee >= 0, af, -ae)
    force = j_hip * (tau_h + leg["c_hip"] * j_hip * delta_dot) + j_knee * (tau_k + leg["c_knee"] * j_knee * delta_dot)
    return force * leg["scale"]


def initial(batch: TwinBatch) -> tuple[TwinState, torch.Tensor]:
    """The 1 g equilibrium and the observation at the episode's start (B, 10), as the env's reset gives them."""
    z = torch.zeros(batch.n, dtype=torch.float64)
    state = TwinState(torch.zeros(batch.n, dyn.NX, dtype=torch.float64), z.clone(), z.clone(), z.clone())
    return state, observation(batch, 0, state.x, batch.absorber_static)


def observation(batch: TwinBatch, k: int, x: torch.Tensor, f_coulomb: torch.Tensor) -> torch.Tensor:
    """The basic observation (B, 10) at the end of step ``k`` (0: the start) of state ``x`` and the Coulomb force
    ``f_coulomb`` acting then: ``crashseat_env.tasks.task.observe`` of ``dynamics._outputs``, off the end-stop."""
    stroke = -x[:, SEAT]
    rate = -x[:, VS]
    f_butt = batch.k_buttocks * (x[:, SEAT] - x[:, PELVIS]) + batch.c_buttocks * (x[:, VS] - x[:, NDOF + PELVIS])
    ea = f_coulomb + batch.c0 * rate
    seat_acc = (-f_butt + ea - batch.absorber_static) / batch.m_seat
    fv = batch.floor_v[k]
    cols = torch.stack([stroke, rate, fv + x[:, VS], seat_acc, fv, batch.a0[k], ea, batch.t[k], batch.weight,
                        batch.impact_v], dim=1)
    return torch.clamp(cols / _OBS_SCALE, -OBS_BOUND, OBS_BOUND)


def lumbar(batch: TwinBatch, x: torch.Tensor) -> torch.Tensor:
    """The lumbar load (B,), N, compression positive (``StepOutputs.lumbar_N``)."""
    return batch.static_lumbar + batch.k_lumbar * (x[:, PELVIS] - x[:, ABDOMEN]) \
        + batch.c_lumbar * (x[:, NDOF + PELVIS] - x[:, NDOF + ABDOMEN])


def twin_step(batch: TwinBatch, state: TwinState, k: int, force_cmd: torch.Tensor, leg_grad: bool = True):
    """Step ``k`` -> ``k + 1`` of every system under MREA commands ``force_cmd`` (B,) in newtons: the new
    state, the Coulomb force at the end of the step and the observation there (B, 10).  Off the end-stop this
    is ``dynamics.step`` (see the module docstring); beyond the stroke limit it carries on without the stop."""
    x = state.x
    delta = (x[:, FOOT] - x[:, PELVIS]) * batch.leg_k0 + (x[:, NDOF + FOOT] - x[:, NDOF + PELVIS]) * batch.leg_c0
    fleg_res = state.leg_force - delta
    a0, a1 = batch.a0[k], batch.a0[k + 1]
    z = torch.cat([x, torch.stack([a0, batch.w, fleg_res, a1 - a0, fleg_res - state.leg_res_prev], dim=1)], dim=1)
    xn = torch.einsum("bij,bj->bi", batch.P, z)
    cmd = torch.minimum(torch.clamp(force_cmd, min=0.0), batch.fmax)
    if bool((batch.lag_decay > 0).any()):               # the MR lag (dynamics._capacity): exact average over the step
        gap = state.mr_force - cmd
        cap = cmd + gap * batch.lag_avg_gap
        mr_new = cmd + gap * batch.lag_decay
    else:
        cap = mr_new = cmd
    f_req = xn[:, VS] / -batch.bvs                      # the Coulomb force that would stop the stroke
    f = torch.minimum(torch.maximum(f_req, -cap), cap)
    # the device limit (dynamics.limit_law): delivered force within +-fmax at the step's end and start
    kk = batch.c0 * batch.bvs
    kf = kk * f_req
    denom = 1.0 - kk
    v0 = x[:, VS]
    hi = torch.minimum((batch.fmax - kf) / denom, batch.fmax + batch.c0 * v0)
    lo = torch.maximum((-batch.fmax - kf) / denom, -batch.fmax + batch.c0 * v0)
    f = torch.minimum(torch.maximum(f, lo), hi)
    xn = xn + batch.column * f[:, None]
    stuck = f == f_req
    if bool(stuck.any()):                               # sticking: stroke rate exactly 0, a stuck seat stays put
        keep = stuck & (v0 == 0.0)
        vs = torch.where(stuck, torch.zeros_like(f), xn[:, VS])
        seat = torch.where(keep, x[:, SEAT], xn[:, SEAT])
        xn = torch.cat([xn[:, :SEAT], seat[:, None], xn[:, SEAT + 1:VS], vs[:, None], xn[:, VS + 1:]], dim=1)
    dl, dv = xn[:, FOOT] - xn[:, PELVIS], xn[:, NDOF + FOOT] - xn[:, NDOF + PELVIS]
    if leg_grad:
        leg_force = held_force(batch.leg, dl, dv, batch.leg["horiz_m"])
    else:
        with torch.no_grad():
            leg_force = held_force(batch.leg, dl, dv, batch.leg["horiz_m"])
    new = TwinState(xn, leg_force, fleg_res, mr_new)
    return new, f, observation(batch, k + 1, xn, f)


def action_to_force(action: torch.Tensor, leak: float = 0.0) -> torch.Tensor:
    """The normalised action as newtons, ``(clip(a, -1, 1) + 1) * 7500`` (``task.action_to_force_N``); with
    ``leak`` > 0 the clip passes that fraction of the gradient outside [-1, 1] (its value is unchanged)."""
    clipped = torch.clamp(action, -1.0, 1.0)
    if leak:
        clipped = clipped + leak * (action - action.detach())
    return (clipped + 1.0) * (0.5 * MR_MAX_FORCE_N)
