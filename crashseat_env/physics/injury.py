"""Injury and performance metrics: lumbar load against IARV, DRI, end-stop events, energy.

This module owns the per-episode summary of a batch: running maxima and
flags updated from each step's :class:`~crashseat_env.physics.dynamics.StepOutputs`
by the pure function :func:`update_summary`, and their conversion to the JSON
field names other modules rely on (``peak_lumbar_N``, ``iarv_N``,
``stroke_max_m``, ``end_stop_hit``, ``dri_seat``, ``dri_pelvis`` ...).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .dynamics import DRI_OMEGA, StepOutputs
from .params import FAA_27_562_LUMBAR_LIMIT_N, SimParams
from .pulses import G

LBF = 4.4482216152605  # N per lbf


@dataclass(frozen=True)
class EpisodeSummary:
    """Running per-system episode metrics, each (N,).

    Peaks are taken over the control steps' ends and, in steps that the integrator re-runs in
    sub-steps (those entering or leaving the end-stop), over the sub-steps' ends too; elsewhere they
    are sampled at the control step ``dt`` (records carry it as ``peak_sample_dt_s``).
    """

    peak_lumbar_N: np.ndarray
    peak_lumbar_time_s: np.ndarray
    stroke_max_m: np.ndarray
    end_stop_hit: np.ndarray
    end_stop_impact_mps: np.ndarray
    end_stop_force_max_N: np.ndarray
    dri_deflection_max_m: np.ndarray
    dri_pelvis_deflection_max_m: np.ndarray
    energy_absorbed_J: np.ndarray
    energy_yield_J: np.ndarray
    energy_viscous_J: np.ndarray
    seat_acc_peak_mps2: np.ndarray
    head_acc_peak_mps2: np.ndarray
    ea_force_max_N: np.ndarray
    leg_over_centre: np.ndarray

    @property
    def dri_seat(self) -> np.ndarray:
        """Dynamic Response Index driven by the seat pan's acceleration (MIL-S-9479): omega^2 max deflection / g."""
        return DRI_OMEGA ** 2 * self.dri_deflection_max_m / G

    @property
    def dri_pelvis(self) -> np.ndarray:
        """Dynamic Response Index driven by the pelvis acceleration (STANAG 4569 / AEP-55)."""
        return DRI_OMEGA ** 2 * self.dri_pelvis_deflection_max_m / G


def new_summary(n: int) -> EpisodeSummary:
    z = np.zeros(n)
    return EpisodeSummary(np.full(n, -np.inf), z.copy(), z.copy(), np.zeros(n, dtype=bool), z.copy(), z.copy(),
                          z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(), z.copy(),
                          np.zeros(n, dtype=bool))


def update_summary(s: EpisodeSummary, o: StepOutputs) -> EpisodeSummary:
    """Fold one step's outputs into the running summary (pure)."""
    lumbar = o.lumbar_step_max_N
    newer = lumbar > s.peak_lumbar_N
    return EpisodeSummary(
        peak_lumbar_N=np.where(newer, lumbar, s.peak_lumbar_N),
        peak_lumbar_time_s=np.where(newer, o.t_s, s.peak_lumbar_time_s),
        stroke_max_m=np.maximum(s.stroke_max_m, o.stroke_m),
        end_stop_hit=s.end_stop_hit | (o.end_stop_impact_mps > 0) | (o.end_stop_N > 0),
        end_stop_impact_mps=np.maximum(s.end_stop_impact_mps, o.end_stop_impact_mps),
        end_stop_force_max_N=np.maximum(s.end_stop_force_max_N, o.end_stop_N),
        dri_deflection_max_m=np.maximum(s.dri_deflection_max_m, o.dri_step_max_m),
        dri_pelvis_deflection_max_m=np.maximum(s.dri_pelvis_deflection_max_m, o.dri_pelvis_step_max_m),
        energy_absorbed_J=o.ea_energy_J.copy(),
        energy_yield_J=o.ea_yield_energy_J.copy(),
        energy_viscous_J=o.ea_viscous_energy_J.copy(),
        seat_acc_peak_mps2=np.maximum(s.seat_acc_peak_mps2, o.seat_acc_abs_step_max_mps2),
        head_acc_peak_mps2=np.maximum(s.head_acc_peak_mps2, o.head_acc_abs_step_max_mps2),
        ea_force_max_N=np.maximum(s.ea_force_max_N, np.abs(o.ea_force_N)),
        leg_over_centre=s.leg_over_centre | o.leg_over_centre,
    )


def reset_summary(s: EpisodeSummary, mask: np.ndarray) -> EpisodeSummary:
    """Clear the systems in ``mask`` (for auto-reset); pure: ``s`` is left as it is."""
    out = replace(s, **{f: getattr(s, f).copy() for f in s.__dataclass_fields__})
    reset_summary_rows(out, np.nonzero(mask)[0])
    return out


#: The value of every summary field at the start of an episode (as :func:`new_summary` makes it).
_SUMMARY_START = {"peak_lumbar_N": -np.inf, "end_stop_hit": False, "leg_over_centre": False}


def reset_summary_rows(s: EpisodeSummary, idx: np.ndarray) -> None:
    """Clear systems ``idx`` of ``s`` **in place** (their rows become :func:`new_summary`'s; the others are not
    touched).  For a summary whose arrays the caller owns (the env's: :func:`update_summary` makes new ones)."""
    idx = np.asarray(idx, dtype=np.intp)
    if idx.size == 0:
        return
    for f in s.__dataclass_fields__:
        getattr(s, f)[idx] = _SUMMARY_START.get(f, 0.0)


def faa_lumbar_limit_N(params: SimParams, i: int):
    """14 CFR 27.562(c)(7)'s 1500 lbf lumbar limit for system ``i`` if it is the 50th-percentile occupant
    (the rule's 170 lb ATD), else None."""
    return FAA_27_562_LUMBAR_LIMIT_N if params.occupant_label[i] == "50M" else None


def summary_records(s: EpisodeSummary, params: SimParams, dt: float | None = None) -> list[dict]:
    """One JSON-ready dict per system; ``dt`` (s), if given, is recorded as the peaks' sampling step."""
    out = []
    dri_seat, dri_pelvis = s.dri_seat, s.dri_pelvis
    for i in range(params.n):
        rec = params.scenario(i)
        peak = float(s.peak_lumbar_N[i])
        iarv = float(params.iarv_N[i])
        faa = faa_lumbar_limit_N(params, i)
        rec.update({
            "peak_lumbar_N": peak,
            "peak_lumbar_lbf": peak / LBF,
            "peak_lumbar_time_s": float(s.peak_lumbar_time_s[i]),
            "iarv_N": iarv,
            "lumbar_iarv_ratio": peak / iarv,
            "faa_lumbar_limit_N": faa,
            "lumbar_faa_ratio": None if faa is None else peak / faa,
            "stroke_max_m": float(s.stroke_max_m[i]),
            "end_stop_hit": bool(s.end_stop_hit[i]),
            "end_stop_impact_mps": float(s.end_stop_impact_mps[i]),
            "end_stop_force_max_N": float(s.end_stop_force_max_N[i]),
            "dri_seat": float(dri_seat[i]),
            "dri_pelvis": float(dri_pelvis[i]),
            "energy_absorbed_J": float(s.energy_absorbed_J[i]),
            "energy_yield_J": float(s.energy_yield_J[i]),
            "energy_viscous_J": float(s.energy_viscous_J[i]),
            "ea_force_max_N": float(s.ea_force_max_N[i]),
            "seat_acc_peak_g": float(s.seat_acc_peak_mps2[i] / G),
            "head_acc_peak_g": float(s.head_acc_peak_mps2[i] / G),
            "leg_over_centre": bool(s.leg_over_centre[i]),
        })
        if dt is not None:
            rec["peak_sample_dt_s"] = float(dt)
        out.append(rec)
    return out
