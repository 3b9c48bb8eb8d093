"""Reference solution of the same equations with SciPy's Radau, for validating the integrator.

This module owns the slow, event-driven reference: one system at a time, the
absorber's stick/slip and the end-stop contact as explicit modes switched at
located events, the leg force exact, the pulse's knots as segment breaks.  It
runs constant force commands only (passive, or MREA at a fixed command).  While
sliding, the MREA's delivered force (yield plus viscous) is held within
``mr_max_force_N``, as in the simulator.  The flight suspension is its spring force, preload plus
stiffness x stroke within the ride travel and held beyond it, exact, with the end of the ride travel a located
event (a segment break) like the end-stop's.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.integrate import solve_ivp

from . import dynamics as dyn
from . import leg as leg_mod
from .pulses import pulse_accel

STICK, SLIP_DOWN, SLIP_UP = 0, 1, -1


@dataclass
class ReferenceResult:
    t_s: np.ndarray
    lumbar_N: np.ndarray
    stroke_m: np.ndarray
    peak_lumbar_N: float
    stroke_max_m: float
    nfev: int


def solve_reference(model: dyn.SimModel, i: int, force_cmd_N: float = 0.0, t_end: float = 0.25,
                    rtol: float = 1e-9, atol: float = 1e-12, sample_dt: float = 1e-5) -> ReferenceResult:
    """Solve system ``i`` of ``model`` to ``t_end`` with Radau and return densely sampled outputs."""
    sys_model = _single(model, i)
    p = sys_model.params
    A, B = dyn.linear_system(p, sys_model.leg_k0, sys_model.leg_c0, sys_model.mr_viscous, contact=False)
    A, B = A[0], B[0]
    geo = sys_model.leg_geometry
    k0, c0 = sys_model.leg_k0[0], sys_model.leg_c0[0]
    w_abs = sys_model.absorber_static_N[0]
    limit, k_es, c_es = p.stroke_limit_m[0], p.end_stop_k[0], p.end_stop_c[0]
    is_mrea = bool(sys_model.is_mrea[0])
    cmd = float(np.clip(force_cmd_N, 0.0, p.mr_max_force_N[0]))
    if is_mrea:                         # the off-state yield force floors the command (dynamics.offstate_command)
        cmd = max(cmd, float(p.mr_offstate_yield_N[0]))
    lag = float(p.mr_lag_s[0]) if is_mrea else 0.0
    # the device limit: the delivered force, yield plus viscous, within +-fmax (dynamics.device_limit)
    c_visc = float(sys_model.mr_viscous[0])
    fmax = float(p.mr_max_force_N[0]) if is_mrea else np.inf
    table, tdt = p.pulse_table, p.pulse_table_dt_s
    # the flight suspension: the spring's force on the seat, exact (dynamics.suspension_force_N)
    has_susp = bool(p.suspension_stiffness_N_per_m[0] > 0)
    _, preload, held = (float(v[0]) for v in dyn.suspension_forces(sys_model))
    k_susp, travel = float(p.suspension_stiffness_N_per_m[0]), float(p.suspension_travel_m[0])
    foot_x, lag_i = dyn.NX, dyn.NX + 1  # extra states: foot position, lagged MR yield force

    def parts(t, y, contact=False):
        x = y[:dyn.NX]
        a0 = pulse_accel(np.array([t]), table, tdt)[0]
        delta = x[dyn.FOOT] - x[dyn.PELVIS]
        ddelta = x[dyn.NDOF + dyn.FOOT] - x[dyn.NDOF + dyn.PELVIS]
        leg = leg_mod.response(geo, np.array([delta]), np.array([ddelta]), np.array([y[foot_x]]))
        fleg = leg.force_N[0] - (k0 * delta + c0 * ddelta)
        pen = -x[dyn.SEAT] - limit
        f_es = k_es * pen - c_es * x[dyn.VS] if contact else 0.0
        if has_susp:
            stroke = -x[dyn.SEAT]
            f_es += preload + k_susp * stroke if stroke <= travel else held
        cap = (y[lag_i] if lag > 0 else cmd) if is_mrea else p.flea_load_N[0]
        base = A @ x + B[:, 0] * a0 + B[:, 1] * (f_es - w_abs) + B[:, 2] * fleg
        return base, cap, leg.foot_rate_mps[0]

    def rhs_factory(mode, contact):
        def rhs(t, y):
            base, cap, xdot = parts(t, y, contact)
            if mode == STICK:
                f = -base[dyn.VS] / B[dyn.VS, 1]
            else:
                rate = -y[dyn.VS]
                f = mode * min(cap, fmax - c_visc * mode * rate)
            dx = base + B[:, 1] * f
            if mode == STICK:
                dx[dyn.SEAT] = 0.0
                dx[dyn.VS] = 0.0
            out = np.zeros_like(y)
            out[:dyn.NX] = dx
            out[foot_x] = xdot
            if lag > 0:
                out[lag_i] = (cmd - y[lag_i]) / lag
            return out
        return rhs

    def stick_force(t, y, contact=False):
        base, cap, _ = parts(t, y, contact)
        return -base[dyn.VS] / B[dyn.VS, 1], cap

    def ev_stop(t, y):
        return y[dyn.VS]
    ev_stop.terminal = True

    def ev_break_stick(t, y):
        f, cap = stick_force(t, y, in_contact)
        return abs(f) - cap
    ev_break_stick.terminal = True
    ev_break_stick.direction = 1

    def ev_contact(t, y):
        return -y[dyn.SEAT] - limit
    ev_contact.terminal = True

    def ev_travel(t, y):                    # the end of the suspension's ride travel
        return -y[dyn.SEAT] - travel
    ev_travel.terminal = True

    knots = np.arange(table.shape[1]) * tdt[0]
    breaks = sorted(set([0.0, t_end] + [float(k) for k in knots if 0 < k < t_end]))
    y = np.zeros(dyn.NX + 2)
    y[foot_x] = geo.horiz_m[0]
    mode = STICK
    f0, cap0 = stick_force(0.0, y)
    if abs(f0) > cap0:
        mode = SLIP_DOWN if f0 > 0 else SLIP_UP
    in_contact = False
    beyond_travel = False
    t = 0.0
    ts, ys = [], []
    nfev = 0
    bi = 1
    while t < t_end - 1e-15 and bi < len(breaks):
        t_stop = breaks[bi]
        ev_contact.direction = -1 if in_contact else 1
        # SLIP_DOWN has v_s < 0 rising to 0; SLIP_UP falls to 0
        ev_stop.direction = 1 if mode == SLIP_DOWN else -1
        events = [ev_contact, ev_break_stick if mode == STICK else ev_stop]
        if has_susp:
            ev_travel.direction = -1 if beyond_travel else 1
            events.append(ev_travel)
        sol = solve_ivp(rhs_factory(mode, in_contact), (t, t_stop), y, method="Radau", rtol=rtol, atol=atol,
                        events=events, dense_output=True)
        nfev += sol.nfev
        if not sol.success:
            raise RuntimeError(f"reference solver failed: {sol.message}")
        t_new = float(sol.t[-1])
        grid = np.arange(t, t_new, sample_dt)
        if grid.size:
            ts.append(grid)
            ys.append(sol.sol(grid).T)
        y = sol.y[:, -1].copy()
        if sol.t_events[0].size:
            in_contact = not in_contact
        elif has_susp and sol.t_events[2].size:
            beyond_travel = not beyond_travel
        elif sol.t_events[1].size:
            if mode == STICK:
                f, cap = stick_force(t_new, y, in_contact)
                mode = SLIP_DOWN if f > 0 else SLIP_UP
            else:
                y[dyn.VS] = 0.0
                f, cap = stick_force(t_new, y, in_contact)
                mode = STICK if abs(f) <= cap else (SLIP_DOWN if f > 0 else SLIP_UP)
        if t_new >= t_stop - 1e-15:
            bi += 1
        t = t_new
    ts.append(np.array([t]))
    ys.append(y[None, :])
    T = np.concatenate(ts)
    Y = np.concatenate(ys)
    X = Y[:, :dyn.NX]
    lumbar = sys_model.static_load_N[0, 2] + p.k_lumbar[0] * (X[:, dyn.PELVIS] - X[:, dyn.ABDOMEN]) + \
        p.c_lumbar[0] * (X[:, dyn.NDOF + dyn.PELVIS] - X[:, dyn.NDOF + dyn.ABDOMEN])
    stroke = -X[:, dyn.SEAT]
    return ReferenceResult(T, lumbar, stroke, float(lumbar.max()), float(stroke.max()), nfev)


def _single(model: dyn.SimModel, i: int) -> dyn.SimModel:
    p = model.params.select([i])
    return dyn.build_model(p, model.dt)
