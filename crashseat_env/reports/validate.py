"""Model validation, regenerated from the code: ``crashseat validate`` writes docs/VALIDATION.md.

This module owns the validation figures: static equilibrium, energy balance,
frequency response of eq. 1 and eq. 2 against the seated-human literature
band, the report's passive baseline for every leg variant with the best
constant absorber force, parameter sensitivities, and solver accuracy
against SciPy Radau.  Nothing in docs/VALIDATION.md is typed by hand.  The checks run on the simulator's
default step, the compiled kernel (:data:`crashseat_env.physics.rollout.DEFAULT_BACKEND`); the energy balance and
the Radau comparison take a ``backend`` argument, and the document names the backend that ran.
"""
from __future__ import annotations

import datetime
import platform
import time
from pathlib import Path

import numpy as np

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics import leg as leg_mod
from crashseat_env.physics.params import (ELEMENT_SCALINGS, LEG_NAMES, MR_MAX_FORCE_N, PRESET_NAMES, SimParams,
                                              make_params)
from crashseat_env.physics.pulses import G, from_samples, half_sine, trapezoid
from crashseat_env.physics.reference import solve_reference
from crashseat_env.physics.rollout import DEFAULT_BACKEND, full_stroke_constant_force, rollout, step_function

REPORT_PASSIVE_LBF = {"5F": 1477.0, "50M": 2248.0, "95M": 2342.0}
LBF = 4.4482216152605
STH_BAND_HZ = (4.0, 6.0)          # seated-human STH peak (Boileau & Rakheja 1998; ISO 5982)
STH_MAG_BAND = (1.3, 1.7)


def sth_frequency_in_band(d: dict) -> bool:
    """Whether a :func:`frequency_response` result's STH peak frequency lies in :data:`STH_BAND_HZ`."""
    return STH_BAND_HZ[0] <= d["peak_hz"] <= STH_BAND_HZ[1]


def sth_magnitude_in_band(d: dict) -> bool:
    """Whether its STH peak magnitude lies in :data:`STH_MAG_BAND`."""
    return STH_MAG_BAND[0] <= d["peak_magnitude"] <= STH_MAG_BAND[1]
FREQ_HZ = np.arange(0.5, 100.0 + 1e-9, 0.5)


# ------------------------------------------------------------------ checks --

def static_equilibrium(leg: str = "coupled") -> dict:
    """Run 100 ms with no pulse: max |acceleration| and |stroke| of every preset."""
    still = from_samples([0.0, 0.1], [0.0, 0.0], name="still")
    p = make_params(occupant=list(PRESET_NAMES), pulse=still, leg=leg)
    r = rollout(p, horizon_s=0.1, record=True)
    h = r.history
    return {
        "max_abs_seat_acc_mps2": float(np.abs(h["seat_acc_mps2"]).max()),
        "max_abs_head_acc_mps2": float(np.abs(h["head_acc_mps2"]).max()),
        "max_abs_stroke_m": float(np.abs(h["stroke_m"]).max()),
        "lumbar_static_N": [float(v) for v in h["lumbar_N"][0]],
        "lumbar_expected_N": [float(v) for v in (p.m_head + p.m_thorax + p.m_abdomen) * G],
    }


def energy_balance(params: SimParams, force_N=0.0, dt: float = 1e-5, horizon_s: float = 0.2,
                   backend: str = DEFAULT_BACKEND) -> dict:
    """Work of floor and gravity against kinetic + elastic energy + dissipation, per system.

    Integrated with the trapezoid rule along a trajectory at step ``dt``.  The end-stop's damper
    dissipation and its work on the floor are integrated over the part of each step in which the
    integrator had the stop engaged (``StepOutputs.end_stop_engaged_s``): a step that enters or leaves
    the stop engages it for whole sub-steps only, and a trapezoid across the switch would book half a
    step of the stop's full power (``c_es v^2`` is ~0.1 MW at 5 m/s) that was never dissipated.
    The absorber's dissipation is what the simulator books (``energy_absorbed_J``: yield and viscous
    parts), so the balance checks that book.  Returns the worst closure error relative to it.  ``backend``
    picks the simulator step (:func:`crashseat_env.physics.rollout.step_function`).
    """
    step = step_function(backend)
    model = dyn.build_model(params, dt)
    p = model.params
    m = model.masses
    state = dyn.initial_state(model)
    n_steps = int(round(horizon_s / dt))
    kc = dyn.element_coefficients(p)
    pre = {"cervical": model.static_load_N[:, 0], "thoracic": model.static_load_N[:, 1],
           "lumbar": model.static_load_N[:, 2], "buttocks": model.static_load_N[:, 3], "boot": m[:, dyn.FOOT] * G}
    geo = model.leg_geometry
    cmd = dyn.check_command(force_N, model.n)

    lim, k_es, c_es = p.stroke_limit_m, p.end_stop_k, p.end_stop_c

    def stop_powers(pen, rate, vf, i=slice(None)):
        """The engaged end-stop's damper dissipation and its power drawn from the floor (systems ``i``)."""
        return c_es[i] * rate ** 2, (k_es[i] * pen + c_es[i] * rate) * vf

    def snapshot(s: dyn.SimState):
        """Kinetic, elastic, dissipation power and floor/gravity power, without the EA's dissipation
        (the simulator books it) and the end-stop's damper and floor terms (returned apart, for the stop
        engaged)."""
        x = s.x
        vf = s.floor_vel_mps
        v_abs = vf[:, None] + x[:, dyn.NDOF:2 * dyn.NDOF]
        ke = 0.5 * (m * v_abs ** 2).sum(1)
        elastic = np.zeros(model.n)
        diss_power = np.zeros(model.n)
        floor_force = np.zeros(model.n)
        for name, u, l in dyn.ELEMENTS:
            k, c = kc[name]
            yl = x[:, l] if l >= 0 else 0.0
            vl = x[:, dyn.NDOF + l] if l >= 0 else 0.0
            d, dd = yl - x[:, u], vl - x[:, dyn.NDOF + u]
            elastic += pre[name] * d + 0.5 * k * d * d
            diss_power += c * dd * dd
            if l < 0:
                floor_force += pre[name] + k * d + c * dd
        delta = x[:, dyn.FOOT] - x[:, dyn.PELVIS]
        ddelta = x[:, dyn.NDOF + dyn.FOOT] - x[:, dyn.NDOF + dyn.PELVIS]
        leg = leg_mod.response(geo, delta, ddelta, s.foot_x_m)
        elastic += leg.energy_J
        diss_power += leg.dissipation_W
        stroke, rate = -x[:, dyn.SEAT], -x[:, dyn.VS]
        pen = stroke - lim
        elastic += np.where(pen > 0, 0.5 * k_es * pen ** 2, 0.0)
        floor_force += model.mr_viscous * rate      # its dissipation is the simulator's own book (below)
        stop_diss, stop_floor = stop_powers(pen, rate, vf)
        return (ke, elastic, diss_power, floor_force * vf - G * (m * v_abs).sum(1), vf, stroke, rate,
                stop_diss, stop_floor)

    def stop_terms(prev, cur, engaged):
        """End-stop damper energy and floor work over the engaged part of a step (trapezoid rule)."""
        full = engaged >= dt * (1 - 1e-9)
        diss = np.where(full, 0.5 * dt * (prev[7] + cur[7]), 0.0)
        floor = np.where(full, 0.5 * dt * (prev[8] + cur[8]), 0.0)
        part = (engaged > 0) & ~full
        if part.any():
            # one switch within the step: engaged from its start (leaving) or up to its end (entering);
            # the state at the switch from the cubic Hermite interpolant of the stroke
            i = np.nonzero(part)[0]
            leaving = prev[5][i] > lim[i]                  # the step started beyond the limit
            te = engaged[i]
            tb = np.where(leaving, te, dt - te) / dt
            s0, s1, d0, d1 = prev[5][i], cur[5][i], dt * prev[6][i], dt * cur[6][i]
            t2, t3 = tb * tb, tb * tb * tb
            s_b = (2 * t3 - 3 * t2 + 1) * s0 + (t3 - 2 * t2 + tb) * d0 + (3 * t2 - 2 * t3) * s1 + (t3 - t2) * d1
            r_b = ((6 * t2 - 6 * tb) * s0 + (3 * t2 - 4 * tb + 1) * d0 + (6 * tb - 6 * t2) * s1
                   + (3 * t2 - 2 * tb) * d1) / dt
            vf_b = prev[4][i] + tb * (cur[4][i] - prev[4][i])
            d_b, f_b = stop_powers(s_b - lim[i], r_b, vf_b, i)
            diss[i] = 0.5 * te * (d_b + np.where(leaving, prev[7][i], cur[7][i]))
            floor[i] = 0.5 * te * (f_b + np.where(leaving, prev[8][i], cur[8][i]))
        return diss, floor

    prev = snapshot(state)
    e0 = prev[0] + prev[1]
    work = np.zeros(model.n)
    dissipated = np.zeros(model.n)
    def absorbed(s):
        return s.ea_yield_energy_J + s.ea_viscous_energy_J

    for _ in range(n_steps):
        ea_before = absorbed(state)
        state, out = step(model, state, cmd)
        cur = snapshot(state)
        # the EA: its dissipation is the simulator's book (yield force x stroke, exact; viscous term by the
        # trapezoid rule); the Coulomb part's work on the floor is its impulse (mean force over the step)
        # x mean floor velocity
        coulomb = out.ea_coulomb_mean_N
        stop_diss, stop_floor = stop_terms(prev, cur, out.end_stop_engaged_s)
        work += 0.5 * dt * (prev[3] + cur[3]) + coulomb * 0.5 * dt * (prev[4] + cur[4]) + stop_floor
        dissipated += 0.5 * dt * (prev[2] + cur[2]) + (absorbed(state) - ea_before) + stop_diss
        prev = cur
    e1 = prev[0] + prev[1]
    closure = work - (e1 - e0) - dissipated
    ea_exact = absorbed(state)
    rel = np.abs(closure) / np.maximum(ea_exact, 1e-9)
    labels = [f"{p.occupant_label[i]} +{p.equipment_kg[i]:g} kg {p.absorber_name[i]}"
              + (f" {float(cmd[i]):.0f} N" if model.is_mrea[i] else "") + f" `{p.pulse_name[i]}`" for i in range(model.n)]
    return {"dt_s": dt, "backend": backend, "max_rel_error": float(rel.max()), "closure_J": closure.tolist(),
            "labels": labels,
            "ea_energy_J": ea_exact.tolist(), "floor_gravity_work_J": work.tolist()}


def energy_cases():
    """The energy-balance cases: passive presets on `paper`, 95M passive on `severe` (end-stop), 5F MREA 6 kN on
    `sled` (end-stop), and a 40 kg occupant with 50 kg of equipment on `severe` with the MREA at 0 N (viscous
    term only) and at 15 kN (at the device limit)."""
    p = make_params(occupant=list(PRESET_NAMES) + ["95M", "5F", 40.0, 40.0],
                    pulse=["paper", "paper", "paper", "severe", "sled", "severe", "severe"],
                    absorber=["passive"] * 4 + ["mrea"] * 3, equipment_kg=[0.0] * 5 + [50.0, 50.0])
    return p, [0.0, 0.0, 0.0, 0.0, 6000.0, 0.0, float(p.mr_max_force_N[6])]


def device_limit_check() -> dict:
    """The largest delivered MREA force at a full (and an over-range) command on the fastest strokes of the
    shipped pulses, every preset with and without 20 kg of equipment, against ``mr_max_force_N``."""
    occ = [o for o in PRESET_NAMES for _ in ("paper", "sled", "severe", "far27") for _ in (0.0, 20.0)]
    pul = [pu for _ in PRESET_NAMES for pu in ("paper", "sled", "severe", "far27") for _ in (0.0, 20.0)]
    eqp = [e for _ in PRESET_NAMES for _ in ("paper", "sled", "severe", "far27") for e in (0.0, 20.0)]
    p = make_params(occupant=occ, pulse=pul, equipment_kg=eqp, absorber="mrea")
    out = {"mr_max_force_N": float(p.mr_max_force_N.max()), "cases": p.n}
    for cmd in (out["mr_max_force_N"], 1e6):
        r = rollout(p, force_N=cmd)
        out[f"max_delivered_N_at_{cmd:.0f}"] = float(r.summary.ea_force_max_N.max())
    return out


def frequency_response(occupant: str, leg: str = "coupled", element_scaling: str = "report") -> dict:
    """Seat-to-head transmissibility (eq. 1) and driving-point impedance (eq. 2), seat and floor driven together
    (``element_scaling``: how the body elements follow the occupant's size, params.ELEMENT_SCALINGS)."""
    p = make_params(occupant=occupant, leg=leg, element_scaling=element_scaling)
    model = dyn.build_model(p)
    A, B = dyn.linear_system(p, model.leg_k0, model.leg_c0, model.mr_viscous, contact=False)
    keep = [i for i in range(2 * dyn.NDOF) if i not in (dyn.SEAT, dyn.VS)]
    Ar = A[0][np.ix_(keep, keep)]
    br = B[0][keep, 0]  # response to floor/seat acceleration
    head, pelvis = keep.index(dyn.HEAD), keep.index(dyn.PELVIS)
    w = 2 * np.pi * FREQ_HZ
    eye = np.eye(len(keep))
    X = np.array([np.linalg.solve(1j * wi * eye - Ar, br) for wi in w])  # per unit base acceleration
    # base displacement Z_A = 1: acceleration -w^2; absolute head = 1 + relative
    tr = np.abs(1.0 - w ** 2 * X[:, head])
    k4, c4 = p.k_buttocks[0], p.c_buttocks[0]
    im = np.abs((k4 + 1j * w * c4) * (w ** 2 * X[:, pelvis])) / w
    i_tr, i_im = int(np.argmax(tr)), int(np.argmax(im))
    return {"freq_hz": FREQ_HZ.tolist(), "transmissibility": tr.tolist(), "impedance_Nspm": im.tolist(),
            "peak_hz": float(FREQ_HZ[i_tr]), "peak_magnitude": float(tr[i_tr]),
            "impedance_peak_hz": float(FREQ_HZ[i_im]), "impedance_peak_Nspm": float(im[i_im])}


def constant_force_bound(params: SimParams, iterations: int = 40) -> tuple:
    """Per system, the pure constant force that just uses the whole stroke, and its peak lumbar load:
    (force_N, peak_lumbar_N, stroke_max_m, feasible)."""
    force, s, feasible = full_stroke_constant_force(params, "coulomb", iterations=iterations)
    return force, s.peak_lumbar_N, s.stroke_max_m, feasible


def element_scaling_table() -> list[dict]:
    """Per element scaling (params.ELEMENT_SCALINGS) and preset: the STH peak (frequency, magnitude, and the
    curve), the passive seat's peak lumbar load on the ``paper`` pulse and the constant-force MREA bound's, each
    over the occupant's IARV (the crash task's sensitivity to the choice)."""
    rows = []
    for scaling in ELEMENT_SCALINGS:
        passive = make_params(occupant=list(PRESET_NAMES), element_scaling=scaling)
        base = rollout(passive).summary
        force, peak, _, feasible = constant_force_bound(
            make_params(occupant=list(PRESET_NAMES), absorber="mrea", element_scaling=scaling))
        for i, o in enumerate(PRESET_NAMES):
            d = frequency_response(o, element_scaling=scaling)
            rows.append({"element_scaling": scaling, "occupant": o, "k_lumbar_N_per_m": float(passive.k_lumbar[i]),
                         "c_lumbar_Ns_per_m": float(passive.c_lumbar[i]), "sth_peak_hz": d["peak_hz"],
                         "sth_peak_magnitude": d["peak_magnitude"], "sth": d["transmissibility"],
                         "passive_peak_over_iarv": float(base.peak_lumbar_N[i] / passive.iarv_N[i]),
                         "passive_end_stop_hit": bool(base.end_stop_hit[i]),
                         "constant_force_N": float(force[i]), "constant_peak_over_iarv": float(peak[i] / passive.iarv_N[i]),
                         "constant_feasible": bool(feasible[i])})
    return rows


def leg_variant_table() -> list[dict]:
    """Passive peaks on `paper` and the constant-force bound for every leg variant and preset."""
    occ = [o for _ in LEG_NAMES for o in PRESET_NAMES]
    legs = [lg for lg in LEG_NAMES for _ in PRESET_NAMES]
    p = make_params(occupant=occ, leg=legs, pulse="paper")
    passive = rollout(p).summary
    force, bound, _, feasible = constant_force_bound(p)
    rows = []
    for i in range(p.n):
        rep = REPORT_PASSIVE_LBF[occ[i]] * LBF
        # peak leg force in the passive run
        rows.append({"leg": legs[i], "occupant": occ[i], "peak_lumbar_N": float(passive.peak_lumbar_N[i]),
                     "report_peak_lumbar_N": rep, "rel_error": float(passive.peak_lumbar_N[i] / rep - 1),
                     "passive_end_stop_hit": bool(passive.end_stop_hit[i]),
                     "constant_force_N": float(force[i]), "constant_force_bound_N": float(bound[i]),
                     "constant_force_feasible": bool(feasible[i]), "iarv_N": float(p.iarv_N[i]),
                     "bound_under_iarv": bool(bound[i] < p.iarv_N[i])})
    return rows


def leg_force_peaks() -> dict:
    """Peak leg force of each variant in the passive `paper` run, per preset."""
    out = {}
    for lg in LEG_NAMES:
        p = make_params(occupant=list(PRESET_NAMES), leg=lg)
        r = rollout(p, record=True)
        out[lg] = [float(v) for v in np.abs(r.history["leg_N"]).max(0)]
    return out


# (parameter, values, occupant, pulse): each choice is varied on a case where it acts; the end-stop on 95M
# `severe`, which reaches the stop (50M on `paper` never does), the thigh split on every preset
SENSITIVITY = [
    ("seat_mass_kg", [10.0, 20.0, 30.0], "50M", "paper"),
    ("thigh_angle_rad", [np.radians(-20.0), np.radians(-10.0), np.radians(0.0)], "50M", "paper"),
    ("knee_angle_rad", [np.radians(95.0), np.radians(110.0), np.radians(125.0)], "50M", "paper"),
    ("k_buttocks", [45e3, 90e3, 180e3], "50M", "paper"),
    ("hip_damping", [0.0, 1.0, 10.0], "50M", "paper"),
    ("end_stop_k", [2e6, 5e6, 20e6], "95M", "severe"),
    ("end_stop_c", [2e3, 5e3, 10e3], "95M", "severe"),
    *[("thigh_pelvis_fraction", [0.5, 0.75, 1.0], o, "paper") for o in PRESET_NAMES],
]


def sensitivity_table() -> list[dict]:
    """Passive peak (and seat acceleration, end-stop hit) and the constant-force bound as one documented
    choice varies on its case."""
    from crashseat_env.physics.params import flea_load_for

    rows = []
    for name, values, occupant, pulse in SENSITIVITY:
        p = make_params(occupant=occupant, pulse=pulse, **{name: values})
        passive = rollout(p).summary
        force, bound, _, feasible = constant_force_bound(p)
        for j, v in enumerate(values):
            rows.append({"parameter": name, "value": float(v), "occupant": occupant, "pulse": pulse,
                         "passive_peak_lumbar_N": float(passive.peak_lumbar_N[j]),
                         "passive_stroke_m": float(passive.stroke_max_m[j]),
                         "passive_end_stop_hit": bool(passive.end_stop_hit[j]),
                         "passive_seat_acc_peak_g": float(passive.seat_acc_peak_mps2[j] / G),
                         "flea_load_N": float(p.flea_load_N[j]),
                         "constant_force_N": float(force[j]), "constant_force_bound_N": float(bound[j])})
    # effective weight rule (FLEA sizing fraction)
    for frac in (0.7, 0.8, 0.9):
        load = flea_load_for("50M", occupant_fraction=frac)
        s = rollout(make_params(occupant="50M", flea_load_N=load)).summary
        rows.append({"parameter": "effective_occupant_fraction", "value": frac, "occupant": "50M", "pulse": "paper",
                     "passive_peak_lumbar_N": float(s.peak_lumbar_N[0]), "passive_stroke_m": float(s.stroke_max_m[0]),
                     "passive_end_stop_hit": bool(s.end_stop_hit[0]),
                     "passive_seat_acc_peak_g": float(s.seat_acc_peak_mps2[0] / G),
                     "flea_load_N": load, "constant_force_N": float("nan"), "constant_force_bound_N": float("nan")})
    return rows


def flea_and_stop_table() -> list[dict]:
    """Per preset: the FLEA load, the mass that strokes on it and the deceleration it gives that mass, and the
    end-stop's damping ratio against the bucket alone and against the stroking mass."""
    p = make_params(occupant=list(PRESET_NAMES))
    model = dyn.build_model(p)
    m = model.masses
    stroking = m.sum(1) - m[:, dyn.FOOT]          # everything above the boot: seat, equipment, body less calf + foot
    rows = []
    for i, o in enumerate(PRESET_NAMES):
        k, c = p.end_stop_k[i], p.end_stop_c[i]
        rows.append({"occupant": o, "flea_load_N": float(p.flea_load_N[i]), "stroking_mass_kg": float(stroking[i]),
                     "flea_deceleration_g": float(p.flea_load_N[i] / (stroking[i] * G)),
                     "end_stop_zeta_bucket": float(c / (2 * np.sqrt(k * m[i, dyn.SEAT]))),
                     "end_stop_zeta_stroking": float(c / (2 * np.sqrt(k * stroking[i])))})
    return rows


def leg_over_centre_table() -> dict:
    """On the default evaluation grid, passive and constant-ideal seats: which crashes take the hip below the
    ankle (outside the leg's valid range), and how much the peak lumbar load of those crashes changes when the
    leg is removed altogether (``decoupled``), the limit of any leg that unloads there."""
    occ = [o for o in PRESET_NAMES for _ in ("paper", "sled", "severe", "far27") for _ in (0.0, 20.0)]
    pul = [pu for _ in PRESET_NAMES for pu in ("paper", "sled", "severe", "far27") for _ in (0.0, 20.0)]
    eqp = [e for _ in PRESET_NAMES for _ in ("paper", "sled", "severe", "far27") for e in (0.0, 20.0)]
    out = {}
    for seat in ("passive", "constant-ideal"):
        runs = {}
        for lg in ("coupled", "decoupled"):
            p = make_params(occupant=occ, pulse=pul, equipment_kg=eqp, leg=lg)
            if seat == "constant-ideal":
                force, summary, _ = full_stroke_constant_force(p, "coulomb")
            else:
                summary = rollout(p).summary
            runs[lg] = summary
        over = runs["coupled"].leg_over_centre
        change = runs["decoupled"].peak_lumbar_N / runs["coupled"].peak_lumbar_N - 1
        out[seat] = {"cases": len(occ), "over_centre": int(over.sum()),
                     "max_abs_peak_change": float(np.abs(change[over]).max()) if over.any() else 0.0,
                     "max_abs_peak_change_all": float(np.abs(change).max())}
    return out


def _against_radau(r, i: int, ref) -> dict:
    """System ``i`` of rollout ``r`` against its Radau solution ``ref``: peak lumbar, max stroke, their errors."""
    peak, stroke = float(r.summary.peak_lumbar_N[i]), float(r.summary.stroke_max_m[i])
    return {"peak_lumbar_N": peak, "reference_peak_lumbar_N": ref.peak_lumbar_N,
            "peak_rel_error": peak / ref.peak_lumbar_N - 1, "stroke_max_m": stroke,
            "reference_stroke_max_m": ref.stroke_max_m, "stroke_abs_error_m": stroke - ref.stroke_max_m,
            "end_stop_hit": bool(r.summary.end_stop_hit[i])}


def solver_accuracy(quick: bool = False, backend: str = DEFAULT_BACKEND) -> dict:
    """Peak lumbar and max stroke of the 1 ms integrator (the ``backend``'s step) against Radau (rtol 1e-9)."""
    cases = []
    pulses = ["paper"] if quick else ["paper", "sled", "severe", "far27",
                                     half_sine(peak_g=40.0, duration_s=0.06, name="halfsine40g"),
                                     trapezoid(peak_g=30.0, duration_s=0.07, name="trap30g")]
    absorbers = [("passive", 0.0, {})] if quick else [("passive", 0.0, {}), ("mrea", 6000.0, {}),
                                                      ("mrea", 9000.0, {"mr_lag_s": 0.015}),
                                                      ("mrea", MR_MAX_FORCE_N, {})]   # at the device limit
    occupants = ["50M"] if quick else list(PRESET_NAMES)
    for pulse in pulses:
        for absorber, force, extra in absorbers:
            p = make_params(occupant=occupants, pulse=pulse, absorber=absorber, **extra)
            r = rollout(p, force_N=force, backend=backend)
            for i in range(p.n):
                t0 = time.perf_counter()
                ref = solve_reference(r.model, i, force_cmd_N=force)
                t_ref = time.perf_counter() - t0
                cases.append({"occupant": occupants[i], "pulse": p.pulse_name[i], "absorber": absorber,
                              "force_N": force, "mr_lag_s": float(p.mr_lag_s[i]), **_against_radau(r, i, ref),
                              "radau_s": t_ref})
    return {"cases": cases, "backend": backend,
            "peak_max_rel_error": max(abs(c["peak_rel_error"]) for c in cases),
            "stroke_max_abs_error_m": max(abs(c["stroke_abs_error_m"]) for c in cases)}


#: The suspension's Radau cases: occupant, pulse, absorber, command (N), stiffness (N/m).
SUSPENSION_RADAU_CASES = (("50M", "paper", "passive", 0.0, 16e3), ("50M", "paper", "mrea", 8000.0, 16e3),
                          ("5F", "sled", "mrea", 6000.0, 16e3), ("95M", "severe", "mrea", MR_MAX_FORCE_N, 60e3))


def suspension_check(quick: bool = False) -> dict:
    """The seat suspension for flight (off by default): its sensitivity rows
    (:func:`crashseat_env.physics.ride.suspension_sensitivity`, 50M) and the 1 ms integrator against Radau with it
    on."""
    from crashseat_env.physics import ride

    cases = []
    for occupant, pulse, absorber, force, k in SUSPENSION_RADAU_CASES[:1 if quick else None]:
        p = make_params(occupant=occupant, pulse=pulse, absorber=absorber, suspension_stiffness_N_per_m=k)
        r = rollout(p, force_N=force)
        ref = solve_reference(r.model, 0, force_cmd_N=force)
        cases.append({"occupant": occupant, "pulse": pulse, "absorber": absorber, "force_N": force,
                      "k_N_per_m": k, **_against_radau(r, 0, ref)})
    return {"sensitivity": [] if quick else ride.suspension_sensitivity(), "radau": cases}


# ----------------------------------------------------------------- report --

def run_validation(docs_dir=None, quick: bool = False, progress: bool = True) -> dict:
    """Compute every validation figure and return the JSON dict; write VALIDATION.md and its figures into the
    docs folder (``docs_dir``, else the checkout's for a full run: :func:`crashseat_env.common.io.docs_folder`).
    ``report["document"]`` is the path written, or None when nothing was (render it with :func:`render_markdown`)."""
    from crashseat_env.common.io import atomic_write_text, docs_folder
    from crashseat_env.common.progress import progress_bar

    docs = docs_folder(docs_dir, quick=quick)
    steps = ["equilibrium", "energy", "frequency", "baseline", "legs", "sensitivity", "solver", "device",
             "suspension", "element scaling"]
    bar = progress_bar(desc="validate", total=len(steps), disable=not progress)
    t_start = time.time()
    eq = {lg: static_equilibrium(lg) for lg in LEG_NAMES}
    bar.update()
    p_energy, f_energy = energy_cases()
    energy = energy_balance(p_energy, force_N=f_energy, dt=1e-4 if quick else 1e-5)
    energy_default = energy_balance(p_energy, force_N=f_energy, dt=1e-3)
    bar.update()
    sth = {o: frequency_response(o) for o in PRESET_NAMES}
    bar.update()
    base = rollout(make_params(occupant=list(PRESET_NAMES))).summary
    baseline = [{"occupant": o, "peak_lumbar_N": float(base.peak_lumbar_N[i]),
                 "report_peak_lumbar_N": REPORT_PASSIVE_LBF[o] * LBF,
                 "rel_error": float(base.peak_lumbar_N[i] / (REPORT_PASSIVE_LBF[o] * LBF) - 1),
                 "stroke_max_m": float(base.stroke_max_m[i]), "end_stop_hit": bool(base.end_stop_hit[i])}
                for i, o in enumerate(PRESET_NAMES)]
    bar.update()
    legs = leg_variant_table()
    leg_peaks = leg_force_peaks()
    over_centre = leg_over_centre_table()
    flea_stop = flea_and_stop_table()
    bar.update()
    sens = [] if quick else sensitivity_table()
    bar.update()
    solver = solver_accuracy(quick=quick)
    bar.update()
    device = device_limit_check()
    bar.update()
    suspension = suspension_check(quick=quick)
    bar.update()
    scaling = element_scaling_table()
    bar.update()
    bar.close()

    by_leg = {}
    for r in legs:
        by_leg.setdefault(r["leg"], []).append(
            {k: r[k] for k in ("occupant", "peak_lumbar_N", "report_peak_lumbar_N", "rel_error",
                               "constant_force_N", "constant_force_bound_N", "iarv_N", "bound_under_iarv",
                               "passive_end_stop_hit")})
    report = {
        "generated": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "quick": quick,
        "backend": DEFAULT_BACKEND,
        "static_equilibrium": eq,
        "energy_balance_max_rel_error": energy["max_rel_error"],
        "energy_balance": energy,
        "energy_balance_default_dt": energy_default,
        "sth": {o: {k: v for k, v in d.items() if k in ("peak_hz", "peak_magnitude", "impedance_peak_hz",
                                                       "impedance_peak_Nspm")} for o, d in sth.items()},
        "baseline": baseline,
        "baseline_by_leg": by_leg,
        "leg_force_peak_N": leg_peaks,
        "leg_over_centre": over_centre,
        "flea_and_stop": flea_stop,
        "device_limit": device,
        "sensitivity": sens,
        "solver_peak_lumbar_max_rel_error": solver["peak_max_rel_error"],
        "solver_stroke_max_abs_error_m": solver["stroke_max_abs_error_m"],
        "solver_cases": solver["cases"],
        "suspension": suspension,
        "element_scaling": [{k: v for k, v in row.items() if k != "sth"} for row in scaling],
        "wall_time_s": time.time() - t_start,
    }
    report["document"] = None
    if docs is not None:
        figs = docs / "figures"
        figs.mkdir(exist_ok=True)
        _plots(figs, sth, legs)
        _scaling_plot(figs, scaling)
        atomic_write_text(docs / "VALIDATION.md", render_markdown(report))
        report["document"] = str(docs / "VALIDATION.md")
    return report


def _plots(figs: Path, sth: dict, legs: list) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from crashseat_env.common.io import atomic_savefig

    fig, (a1, a2) = plt.subplots(1, 2, figsize=(11, 4))
    for o, d in sth.items():
        a1.plot(d["freq_hz"], d["transmissibility"], label=o)
        a2.plot(d["freq_hz"], d["impedance_Nspm"], label=o)
    a1.axvspan(*STH_BAND_HZ, color="0.85", label="literature peak band 4-6 Hz")
    a1.set(xscale="log", xlabel="frequency (Hz)", ylabel="|STH transmissibility| (eq. 1)", title="seat-to-head")
    a2.set(xscale="log", xlabel="frequency (Hz)", ylabel="|DPM impedance| (N s/m, eq. 2)", title="driving point")
    for a in (a1, a2):
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=8)
    fig.tight_layout()
    atomic_savefig(fig, figs / "frequency_response.png")
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(10, 4))
    names = list(dict.fromkeys(r["leg"] for r in legs))
    width = 0.8 / (len(names) + 1)
    xs = np.arange(len(PRESET_NAMES))
    rep = [REPORT_PASSIVE_LBF[o] * LBF / 1000 for o in PRESET_NAMES]
    ax.bar(xs - 0.4 + width / 2, rep, width, color="k", label="report (passive)")
    for j, lg in enumerate(names):
        vals = [r["peak_lumbar_N"] / 1000 for r in legs if r["leg"] == lg]
        ax.bar(xs - 0.4 + width * (j + 1.5), vals, width, label=lg)
    iarv = [r["iarv_N"] / 1000 for r in legs if r["leg"] == names[0]]
    for x, v in zip(xs, iarv):
        ax.hlines(v, x - 0.45, x + 0.45, colors="r", linestyles=":")
    ax.set_xticks(xs, PRESET_NAMES)
    ax.set_ylabel("peak lumbar load, passive seat, paper pulse (kN)")
    ax.set_title("leg variants against the report (red dotted: IARV)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    atomic_savefig(fig, figs / "leg_variants.png")
    plt.close(fig)


def _scaling_plot(figs: Path, rows: list) -> None:
    """The STH curves of the three presets under each element scaling, side by side."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from crashseat_env.common.io import atomic_savefig

    fig, axes = plt.subplots(1, len(ELEMENT_SCALINGS), figsize=(12, 3.8), sharey=True)
    for ax, scaling in zip(axes, ELEMENT_SCALINGS):
        for row in rows:
            if row["element_scaling"] == scaling:
                ax.plot(FREQ_HZ, row["sth"], label=f"{row['occupant']} (peak {row['sth_peak_magnitude']:.2f})")
        ax.axvspan(*STH_BAND_HZ, color="0.85")
        ax.axhspan(*STH_MAG_BAND, color="0.92")
        ax.set(xscale="log", xlabel="frequency (Hz)", title=f"element_scaling = {scaling!r}")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=8)
    axes[0].set_ylabel("|STH transmissibility| (eq. 1)")
    fig.tight_layout()
    atomic_savefig(fig, figs / "sth_element_scaling.png")
    plt.close(fig)


def render_markdown(r: dict) -> str:
    """VALIDATION.md from a :func:`run_validation` report."""
    quick = r["quick"]
    L = []
    add = L.append
    add("# Validation of the seat-occupant model")
    add("")
    add(f"Generated by `crashseat validate{' --quick' if quick else ''}` on {r['generated']} "
        f"({platform.python_version()}, numpy {np.__version__}); wall time {r['wall_time_s']:.0f} s. "
        "Do not edit by hand: rerun the command after any change to the physics.")
    add("")
    backend = r.get("backend", "numpy")
    add(f"Simulator step: backend `{backend}` ("
        + ("the compiled kernel, `crashseat_env/physics/kernel.py`, bitwise equal to the NumPy reference "
           "`dynamics.step` in tests/test_kernel.py" if backend == "numba" else "the NumPy reference, `dynamics.step`")
        + "); every check below ran on it.")
    if quick:
        add("")
        add("**Quick run (fewer cases): not the full validation.**")
    add("")
    add("## Static equilibrium (1 g, no pulse, 100 ms)")
    add("")
    add("| leg variant | max abs seat acc (m/s^2) | max abs head acc (m/s^2) | max abs stroke (m) |")
    add("|---|---|---|---|")
    for lg, e in r["static_equilibrium"].items():
        add(f"| {lg} | {e['max_abs_seat_acc_mps2']:.2e} | {e['max_abs_head_acc_mps2']:.2e} | {e['max_abs_stroke_m']:.2e} |")
    add("")
    add("## Energy balance")
    add("")
    eb, ebd = r["energy_balance"], r["energy_balance_default_dt"]
    add("Work of the floor and gravity = kinetic + elastic energy + dissipation (dampers, leg joints, end-stop, "
        "absorber), trapezoid quadrature along the trajectory (the end-stop's damper and floor terms over the time "
        "the integrator had it engaged). The absorber's dissipation is the simulator's own `energy_absorbed_J` "
        "(its yield force's work plus its viscous term's), so the balance checks that book; the error is relative "
        "to it. Cases: 5F/50M/95M passive on `paper`, 95M passive on `severe` (end-stop), 5F MREA 6 kN on `sled` "
        "(end-stop), a 40 kg occupant with 50 kg of equipment on `severe` with the MREA at 0 N (viscous term only) "
        "and at 15 kN (at the device limit).")
    add("")
    add("| case | energy absorbed (J), dt = " + f"{eb['dt_s']:g} s | closure error |")
    add("|---|---|---|")
    for label, ea, cl in zip(eb["labels"], eb["ea_energy_J"], eb["closure_J"]):
        add(f"| {label} | {ea:.0f} | {100 * cl / max(ea, 1e-9):+.2g} % |")
    add("")
    add(f"- at dt = {eb['dt_s']:g} s: worst closure error **{100 * eb['max_rel_error']:.2g} %** of the energy absorbed "
        f"(target 0.1 %: {'met' if eb['max_rel_error'] < 1e-3 else 'MISSED'})")
    add(f"- at the default dt = 1 ms (quadrature of the same bookkeeping at the coarse step): {100 * ebd['max_rel_error']:.3f} %")
    add("")
    add("## Frequency response (eq. 1 and eq. 2), seat locked, seat and floor driven together")
    add("")
    add("![frequency response](figures/frequency_response.png)")
    add("")
    add(f"| occupant | STH peak (Hz) | peak in {STH_BAND_HZ[0]:g}-{STH_BAND_HZ[1]:g} Hz | STH peak magnitude | "
        f"magnitude in {STH_MAG_BAND[0]}-{STH_MAG_BAND[1]} | DPM impedance peak (Hz) | impedance peak (N s/m) |")
    add("|---|---|---|---|---|---|---|")
    for o, d in r["sth"].items():
        add(f"| {o} | {d['peak_hz']:.1f} | {'yes' if sth_frequency_in_band(d) else 'NO'} | {d['peak_magnitude']:.2f} | "
            f"{'yes' if sth_magnitude_in_band(d) else 'NO'} | {d['impedance_peak_hz']:.1f} | {d['impedance_peak_Nspm']:.0f} |")
    add("")
    add(f"Literature: STH peak near {STH_BAND_HZ[0]:g}-{STH_BAND_HZ[1]:g} Hz with magnitude about "
        f"{STH_MAG_BAND[0]}-{STH_MAG_BAND[1]} (Boileau & Rakheja 1998; ISO 5982). Each column is checked on its own "
        "quantity. The model's parameters are the report's Table 1-2 and are not tuned to this band; a peak "
        "magnitude outside it is a property of the report's model as we read it (docs/MODEL.md section 3).")
    add("")
    add("## Occupant size and the body elements (`element_scaling`)")
    add("")
    add("![STH under each element scaling](figures/sth_element_scaling.png)")
    add("")
    add("How Table 2's cervical, thoracic, lumbar and buttock elements follow the occupant's mass "
        "(`make_params(element_scaling=...)`, docs/MODEL.md section 3): `report` (the default) Table 2 for every "
        "size; `mass` stiffness and damping times mass / 50M's; `mertz` geometric similarity (stiffness times "
        "(mass / 50M's)^(1/3), damping ^(2/3)). Shaded: the literature's STH peak band (frequency and magnitude). "
        "The crash columns: `paper` pulse, the passive seat (FLEA sized for 50M) and the constant MR force that "
        "just uses the stroke, peak lumbar load over each occupant's IARV.")
    add("")
    add("| element_scaling | occupant | k lumbar (kN/m) | c lumbar (N s/m) | STH peak (Hz) | STH peak magnitude | "
        "passive peak / IARV | constant force (kN) | its peak / IARV |")
    add("|---|---|---|---|---|---|---|---|---|")
    for e in r["element_scaling"]:
        add(f"| {e['element_scaling']} | {e['occupant']} | {e['k_lumbar_N_per_m'] / 1e3:.1f} | {e['c_lumbar_Ns_per_m']:.0f} | "
            f"{e['sth_peak_hz']:.1f} | {e['sth_peak_magnitude']:.2f} | {e['passive_peak_over_iarv']:.3f}"
            f"{' (HIT)' if e['passive_end_stop_hit'] else ''} | {e['constant_force_N'] / 1e3:.2f} | "
            f"{e['constant_peak_over_iarv']:.3f}{'' if e['constant_feasible'] else ' (no fit)'} |")
    add("")
    add("## The report's passive baseline (`paper` pulse, FLEA sized for 50M), default model")
    add("")
    add("| occupant | peak lumbar (N) | (lbf) | report (lbf) | error | stroke (mm) | end-stop |")
    add("|---|---|---|---|---|---|---|")
    for b in r["baseline"]:
        add(f"| {b['occupant']} | {b['peak_lumbar_N']:.0f} | {b['peak_lumbar_N'] / LBF:.0f} | "
            f"{b['report_peak_lumbar_N'] / LBF:.0f} | {100 * b['rel_error']:+.1f} % | {1000 * b['stroke_max_m']:.0f} | "
            f"{'HIT' if b['end_stop_hit'] else 'no'} |")
    add("")
    add("## Leg variants: passive peaks and the best constant absorber force")
    add("")
    add("`constant force` is the pure constant EA force that just uses the 381 mm stroke (bisection); its peak "
        "lumbar load is the lowest any constant force reaches without an end-stop hit.")
    add("")
    add("![leg variants](figures/leg_variants.png)")
    add("")
    add("| leg | occupant | passive peak (N) | vs report | constant force (N) | its peak lumbar (N) | IARV (N) | under IARV | peak leg force, passive (N) |")
    add("|---|---|---|---|---|---|---|---|---|")
    for lg, rows in r["baseline_by_leg"].items():
        for j, row in enumerate(rows):
            add(f"| {lg} | {row['occupant']} | {row['peak_lumbar_N']:.0f} | {100 * row['rel_error']:+.1f} % | "
                f"{row['constant_force_N']:.0f} | "
                f"{row['constant_force_bound_N']:.0f} | {row['iarv_N']:.0f} | "
                f"{'yes' if row['bound_under_iarv'] else 'NO'} | {r['leg_force_peak_N'][lg][j]:.0f} |")
    add("")
    add("This per-variant comparison is the record of how each leg reading compares with the report's passive "
        "peaks. The earlier target that some variant come within 15 % of all three was withdrawn with the v1 corrections: no "
        "physically defensible leg reaches it, and the model is not tuned to the report's numbers.")
    oc = r["leg_over_centre"]
    add("")
    add("### The leg's valid range: over centre")
    add("")
    add("The two-link leg is valid while the hip stays above the ankle (`delta < h0`, 0.26 / 0.30 / 0.32 m for "
        "5F / 50M / 95M); a longer stroke takes it over centre, which a real crew seat cannot do. The simulator "
        "flags it (`leg_over_centre` in every step's outputs and episode summary). On the default evaluation "
        "grid (24 crashes), the crashes that go over centre, and the change in their peak lumbar load when the leg "
        "carries nothing at all (`decoupled`, the limit of a leg that unloads there, e.g. by lifting the heel):")
    add("")
    add("| seat | crashes over centre | largest peak change of those, leg removed | largest over all 24 |")
    add("|---|---|---|---|")
    for seat, d in oc.items():
        add(f"| {seat} | {d['over_centre']} of {d['cases']} | {100 * d['max_abs_peak_change']:.2f} % | "
            f"{100 * d['max_abs_peak_change_all']:.2f} % |")
    add("")
    add("### The FLEA's load and the end-stop's damping, against the mass that strokes")
    add("")
    add("The FLEA is sized at 14.5 g on the effective weight (seat + 80 % of the 50M occupant); the mass that "
        "actually strokes on it is the seat plus the whole body above the boot, so its deceleration is not 14.5 g. "
        "The end-stop's damping ratio is `c / (2 sqrt(k m))`.")
    add("")
    add("| occupant | FLEA load (N) | stroking mass (kg) | its deceleration at the FLEA load (g) | end-stop damping ratio, bucket alone | against the stroking mass |")
    add("|---|---|---|---|---|---|")
    for f in r["flea_and_stop"]:
        add(f"| {f['occupant']} | {f['flea_load_N']:.0f} | {f['stroking_mass_kg']:.1f} | {f['flea_deceleration_g']:.1f} | "
            f"{f['end_stop_zeta_bucket']:.2f} | {f['end_stop_zeta_stroking']:.2f} |")
    if r["sensitivity"]:
        add("")
        add("## Sensitivity of the documented choices")
        add("")
        add("Each choice on a case where it acts (the end-stop on 95M `severe`, which reaches it; the thigh split on "
            "every preset). Passive seat, FLEA sized for 50M.")
        add("")
        add("| parameter | value | case | FLEA load (N) | passive peak lumbar (N) | passive stroke (mm) | end-stop | seat acc peak (g) | constant force (N) | its peak lumbar (N) |")
        add("|---|---|---|---|---|---|---|---|---|---|")
        for s in r["sensitivity"]:
            v = s["value"]
            vs = f"{np.degrees(v):.0f} deg" if s["parameter"].endswith("_rad") else f"{v:g}"
            cf = "-" if np.isnan(s["constant_force_N"]) else f"{s['constant_force_N']:.0f}"
            cb = "-" if np.isnan(s["constant_force_bound_N"]) else f"{s['constant_force_bound_N']:.0f}"
            add(f"| {s['parameter']} | {vs} | {s['occupant']} `{s['pulse']}` | {s['flea_load_N']:.0f} | "
                f"{s['passive_peak_lumbar_N']:.0f} | {1000 * s['passive_stroke_m']:.0f} | "
                f"{'HIT' if s['passive_end_stop_hit'] else 'no'} | {s['passive_seat_acc_peak_g']:.0f} | {cf} | {cb} |")
    add("")
    dl = r["device_limit"]
    at_limit = dl[f"max_delivered_N_at_{dl['mr_max_force_N']:.0f}"]     # the key is the command's value
    add("## The MREA's force limit")
    add("")
    add(f"The delivered force, yield plus viscous, is held within `mr_max_force_N` = {dl['mr_max_force_N']:.0f} N. "
        f"Largest delivered force over {dl['cases']} crashes (every preset, the four shipped pulses, 0 and 20 kg "
        f"of equipment): {at_limit:.1f} N at a 15 kN command, "
        f"{dl['max_delivered_N_at_1000000']:.1f} N at a 1 MN command "
        f"({'within' if max(at_limit, dl['max_delivered_N_at_1000000']) <= dl['mr_max_force_N'] * (1 + 1e-12) else 'OVER'} the limit).")
    add("")
    add("## Solver accuracy against SciPy Radau (rtol 1e-9), default step 1 ms")
    add("")
    pk, st = r["solver_peak_lumbar_max_rel_error"], r["solver_stroke_max_abs_error_m"]
    add(f"Worst peak lumbar error **{100 * pk:.3f} %** (target 0.5 %: {'met' if pk <= 0.005 else 'MISSED'}); "
        f"worst max-stroke error **{1000 * st:.3f} mm** (target 1 mm: {'met' if st <= 1e-3 else 'MISSED'}); "
        f"{len(r['solver_cases'])} cases.")
    add("")
    add("| occupant | pulse | absorber | lag (s) | peak lumbar (N) | Radau (N) | error | stroke (mm) | Radau (mm) | error (mm) | end-stop | Radau time (s) |")
    add("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for c in r["solver_cases"]:
        add(_radau_row(c, f"{c['mr_lag_s']:g}") + f" {c['radau_s']:.2f} |")
    add("")
    _render_suspension(add, r["suspension"])
    return "\n".join(L)


def _radau_row(c: dict, extra: str) -> str:
    """A case of :func:`_against_radau` as a table row: occupant, pulse, absorber, ``extra``, the figures."""
    ab = c["absorber"] + (f" {c['force_N']:.0f} N" if c["absorber"] == "mrea" else "")
    return (f"| {c['occupant']} | {c['pulse']} | {ab} | {extra} | {c['peak_lumbar_N']:.1f} | "
            f"{c['reference_peak_lumbar_N']:.1f} | {100 * c['peak_rel_error']:+.3f} % | {1000 * c['stroke_max_m']:.2f} | "
            f"{1000 * c['reference_stroke_max_m']:.2f} | {1000 * c['stroke_abs_error_m']:+.3f} | "
            f"{'HIT' if c['end_stop_hit'] else 'no'} |")


def _render_suspension(add, sus: dict) -> None:
    from crashseat_env.physics.ride import format_sensitivity

    add("## Seat suspension for flight (off by default, docs/MODEL.md)")
    add("")
    if sus["sensitivity"]:
        add("Sensitivity to the spring's stiffness, 50M (`ride.suspension_sensitivity`): the ride columns from the "
            "linear model within the ride travel with the MREA at 0 N (|H|: the seat's absolute acceleration over "
            "the floor's at the 17.2 Hz 4/rev tone; SEAT %: W_k weighted, over the 4/8/12-rev tones); the crash "
            "columns on `paper` with the passive absorber at its 50M load (stiffness 0 is the crash-only seat).")
        add("")
        add(format_sensitivity(sus["sensitivity"]))
        add("")
    worst_pk = max(abs(c["peak_rel_error"]) for c in sus["radau"])
    worst_st = max(abs(c["stroke_abs_error_m"]) for c in sus["radau"])
    add(f"The 1 ms integrator against Radau with the spring on: worst peak lumbar error {100 * worst_pk:.3f} % "
        f"(target 0.5 %: {'met' if worst_pk <= 0.005 else 'MISSED'}), worst max-stroke error "
        f"{1000 * worst_st:.3f} mm (target 1 mm: {'met' if worst_st <= 1e-3 else 'MISSED'}).")
    add("")
    add("| occupant | pulse | absorber | k (kN/m) | peak lumbar (N) | Radau (N) | error | stroke (mm) | Radau (mm) "
        "| error (mm) | end-stop |")
    add("|---|---|---|---|---|---|---|---|---|---|---|")
    for c in sus["radau"]:
        add(_radau_row(c, f"{c['k_N_per_m'] / 1e3:g}"))
    add("")
