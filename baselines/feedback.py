"""Sensor-feedback yardsticks of the crashworthiness field: soft landing, its feedback form, and the VLEA.

Every law here is **causal**: it reads only the basic observation (seat sensors, the seat-pan weight measured
before impact, the floor velocity latched at impact), never the scenario.  Each estimates the stroking mass
from the seat-pan weight, ``m = W / g + seat_mass_kg`` (the seat's own mass is a design constant of the seat,
20 kg by default, docs/MODEL.md section 5), and each has gains tuned by ``python -m
crashseat_env.baselines.tune_feedback`` on crashes drawn from the training ranges, never on the scored grids
(the tuned values live in ``feedback_tuned.json``).

``soft-landing``
    The constant stroking load that brings the seat to rest exactly at the end of the stroke, computed once at
    impact from the sensed weight and sink rate: ``F = k m (g + v0^2 / (2 (S - margin)))``.  It assumes the
    floor stops at once (an impulse), so that the seat enters the stroke at the full sink rate ``v0``; a real
    pulse of finite length uses less stroke, which the tuned gain ``k`` corrects on average.  This is the
    "optimal Bingham number" design of MR drop-shock absorbers (Choi and Wereley's constant-stroking-load
    targeting, e.g. ASME J. Dyn. Syst. Meas. Control 137(1), 2015, with time lag).
``soft-landing-feedback``
    The same target re-solved at every decision from the measured stroke ``s``, stroke rate ``s'`` and floor
    acceleration ``a0`` (a terminal-trajectory law): the stroke's relative deceleration that stops it exactly at
    ``S - margin`` is ``s'^2 / (2 (S - margin - s))``, and a rigid stroking mass needs
    ``F = k m (g + w a0 + s'^2 / (2 (S - margin - s)))`` for it; ``w`` weighs how much of the floor's own
    deceleration the seat follows (1: all of it; 0: none, letting the stroke absorb it).  It corrects for a pulse
    that differs from any assumption.
``vlea``
    A passive variable-load energy absorber, the load of current crew seats' VLEAs, set per occupant from the
    seat-pan weight: a constant ``F = G_L m g`` for the whole crash (Desjardins, "The evolution of energy
    absorption systems for crashworthy helicopter seats", AHS Forum 59, 2003; the 14.5 g limit-load rule of
    ARL-TR-6892 eq. 4 with the load scaled to each occupant).  Here it is the MREA held at a constant command,
    so the device's off-state viscous term (300 N s/m) comes on top, as for every MREA law.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from crashseat_env.physics.params import DEFAULT_SEAT_MASS_KG, MR_MAX_FORCE_N, STROKE_LIMIT_M
from crashseat_env.physics.pulses import G

from .base import Policy, decode

TUNED_FILE = Path(__file__).with_name("feedback_tuned.json")
NAMES = ("soft-landing", "soft-landing-feedback", "vlea")
#: Each law's parameters, their defaults before tuning and their search ranges (tune_feedback.py).
PARAMETERS = {
    "soft-landing": {"gain": (1.0, (0.1, 1.3)), "margin_m": (0.02, (0.0, 0.15))},
    "soft-landing-feedback": {"gain": (1.0, (0.2, 1.6)), "margin_m": (0.03, (0.0, 0.15)),
                              "floor_weight": (0.0, (0.0, 1.0))},
    "vlea": {"load_g": (14.5, (6.0, 24.0))},
}
_MIN_LEFT_M = 1e-3


def stroking_mass_kg(seat_pan_weight_N, seat_mass_kg: float = DEFAULT_SEAT_MASS_KG) -> np.ndarray:
    """The mass that strokes, estimated from the seat-pan weight measured at 1 g and the seat's own mass."""
    return np.asarray(seat_pan_weight_N, dtype=np.float64) / G + seat_mass_kg


class FeedbackLaw(Policy):
    """One of :data:`NAMES` with its parameters; each may be a scalar or one value per system (for tuning)."""

    def __init__(self, law: str, seat_mass_kg: float = DEFAULT_SEAT_MASS_KG, name: str | None = None, **params):
        if law not in PARAMETERS:
            raise ValueError(f"unknown feedback law {law!r}; valid: {', '.join(NAMES)}")
        unknown = sorted(set(params) - set(PARAMETERS[law]))
        if unknown:
            raise ValueError(f"unknown parameter(s) {unknown} for {law}; valid: {', '.join(PARAMETERS[law])}")
        self.law = law
        self.name = name or law
        self.seat_mass_kg = float(seat_mass_kg)
        self.params = {}
        for key, (default, (lo, hi)) in PARAMETERS[law].items():
            v = np.asarray(params.get(key, default), dtype=np.float64)
            if not np.all(np.isfinite(v)) or np.any(v < 0):
                raise ValueError(f"{law} parameter {key} must be finite and >= 0, got {params.get(key)!r}")
            self.params[key] = v
        if np.any(self.params.get("margin_m", 0.0) >= STROKE_LIMIT_M):
            raise ValueError(f"{law} margin_m must be below the {STROKE_LIMIT_M} m stroke")

    def act(self, obs, scenario):
        o = decode(obs)
        m = stroking_mass_kg(o["seat_pan_weight_N"], self.seat_mass_kg)
        p = self.params
        if self.law == "vlea":
            force = p["load_g"] * m * G
        elif self.law == "soft-landing":
            # a function of the two latched sensors only, so the same constant force all through the crash
            sink = np.abs(o["impact_floor_velocity_mps"])
            force = p["gain"] * m * (G + sink ** 2 / (2.0 * (STROKE_LIMIT_M - p["margin_m"])))
        else:
            # the speed the stroke must still absorb if the floor stopped now: the seat's own sink speed (w = 0),
            # or the stroke rate, which ignores the floor speed still to be lost (w = 1), or a blend
            left = np.maximum(STROKE_LIMIT_M - p["margin_m"] - o["stroke_m"], _MIN_LEFT_M)
            sink = np.maximum(-o["seat_velocity_mps"], 0.0)
            rate = np.maximum(o["stroke_rate_mps"], 0.0)
            closing = (1.0 - p["floor_weight"]) * sink + p["floor_weight"] * rate
            force = p["gain"] * m * (G + closing ** 2 / (2.0 * left))
        return np.clip(force, 0.0, MR_MAX_FORCE_N)


def tuned(law: str, path=TUNED_FILE) -> FeedbackLaw:
    """The law with the parameters found by ``python -m crashseat_env.baselines.tune_feedback``."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"tuned feedback-law parameters {str(path)!r} not found; run "
                         "`python -m crashseat_env.baselines.tune_feedback`")
    try:
        data = json.loads(path.read_text())
        return FeedbackLaw(law, **data["laws"][law]["params"])
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"tuned feedback-law file {str(path)!r} is malformed or lacks {law!r}: {exc}") from None
