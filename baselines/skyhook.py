"""The report's semi-active skyhook law (ARL-TR-6892 eq. 3, Table 3) and its readings.

Eq. 3 as printed::

    Fd = G2 x'(x' - x0')            if d_seat >= d_L
    Fd = (G1 + G2) x'(x' - x0')     if d_seat <  d_L

with x' the seat's absolute velocity, x0' the floor's, G1 and G2 in
"kN/(m/s)" (Table 3) and d_L = 335 mm; the command is saturated at 15 kN.
Two things cannot be read as printed, so each is an option:

``form`` (the units do not work: G x'(x'-x0') is kN m/s, not kN)
    * ``"printed"`` (default): the product evaluated in SI with G in N/(m/s),
      i.e. the equation's numbers taken literally; with crash velocities
      (x' ~ -12 m/s, x'-x0' ~ -5 m/s) it saturates at 15 kN on impact, as an
      independent check found.  Default because it is what the report wrote.
    * ``"switched"``: the classical on-off skyhook that the product's sign
      suggests: ``F = G |x'|`` while ``x'(x'-x0') > 0`` (the damper can oppose
      the seat's absolute motion), else 0.  Dimensionally consistent.

``d_seat`` (what the distance is, and so where the high gain acts)
    * ``"stroke"`` (default): d_seat is the stroke, exactly as the inequality
      is printed; then the high gain (G1 + G2) acts *before* 335 mm and the low
      gain G2 near the end, the opposite of the text.  Default because the
      baseline is the report's law as printed, where it can be read.
    * ``"text"``: the high gain acts once the stroke exceeds d_L, as section 5
      says ("switched on whenever the relative displacement exceeds a pre-set
      displacement threshold d_L"): the stated intent (end-stop protection).
    * ``"remaining"``: d_seat is the stroke remaining (381 mm - stroke); the
      high gain acts once less than 335 mm remain, i.e. after 46 mm of stroke.

Gains for an occupant between the presets are interpolated linearly in the
seat-pan weight the controller measures before impact (observation 8),
held at the end presets outside them.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from crashseat_env.physics.params import MR_MAX_FORCE_N, PRESET_NAMES, SKYHOOK_TABLE3, STROKE_LIMIT_M, make_params
from crashseat_env.physics.dynamics import build_model

from .base import Policy, decode

FORMS = ("printed", "switched")
D_SEAT_READINGS = ("text", "stroke", "remaining")
TUNED_GAINS_FILE = Path(__file__).with_name("skyhook_tuned.json")


def preset_seat_pan_weights_N() -> np.ndarray:
    """Seat-pan weight (N) each preset shows the controller at 1 g, in PRESET_NAMES order."""
    model = build_model(make_params(occupant=list(PRESET_NAMES)))
    return model.static_load_N[:, 3].copy()


class Skyhook(Policy):
    """Eq. 3 with per-preset gains ``{"5F": {"G1", "G2", "d_L"}, ...}`` (G in N/(m/s), d_L in m)."""

    def __init__(self, gains=None, form: str = "printed", d_seat: str = "stroke", name: str = "skyhook-paper"):
        if form not in FORMS:
            raise ValueError(f"skyhook form must be one of {FORMS}, got {form!r}")
        if d_seat not in D_SEAT_READINGS:
            raise ValueError(f"skyhook d_seat reading must be one of {D_SEAT_READINGS}, got {d_seat!r}")
        gains = SKYHOOK_TABLE3 if gains is None else gains
        missing = [p for p in PRESET_NAMES if p not in gains]
        if missing:
            raise ValueError(f"skyhook gains missing for presets {missing}")
        self.gains = {p: {k: float(gains[p][k]) for k in ("G1", "G2", "d_L")} for p in PRESET_NAMES}
        for p, g in self.gains.items():
            for k in ("G1", "G2"):
                if not np.isfinite(g[k]) or g[k] < 0:
                    raise ValueError(f"skyhook gain {k} for {p} must be finite and >= 0, got {g[k]!r}")
            if not np.isfinite(g["d_L"]) or not 0 < g["d_L"] <= STROKE_LIMIT_M:
                raise ValueError(f"skyhook d_L for {p} must be in (0, {STROKE_LIMIT_M}] m, got {g['d_L']!r}")
        self.form, self.d_seat, self.name = form, d_seat, name
        self._w = preset_seat_pan_weights_N()

    def _interp(self, weight_N, key):
        return np.interp(weight_N, self._w, [self.gains[p][key] for p in PRESET_NAMES])

    def act(self, obs, scenario):
        o = decode(obs)
        v, v0, stroke = o["seat_velocity_mps"], o["floor_velocity_mps"], o["stroke_m"]
        w = o["seat_pan_weight_N"]
        g1, g2, d_l = self._interp(w, "G1"), self._interp(w, "G2"), self._interp(w, "d_L")
        if self.d_seat == "text":
            high = stroke >= d_l
        elif self.d_seat == "stroke":
            high = stroke < d_l
        else:
            high = (STROKE_LIMIT_M - stroke) < d_l
        gain = np.where(high, g1 + g2, g2)
        product = v * (v - v0)
        if self.form == "printed":
            force = gain * product
        else:
            force = np.where(product > 0, gain * np.abs(v), 0.0)
        return np.clip(force, 0.0, MR_MAX_FORCE_N)


def skyhook_paper(form: str = "printed", d_seat: str = "stroke") -> Skyhook:
    name = "skyhook-paper" if (form, d_seat) == ("printed", "stroke") else f"skyhook-paper-{d_seat}-{form}"
    return Skyhook(SKYHOOK_TABLE3, form=form, d_seat=d_seat, name=name)


def skyhook_tuned(path=TUNED_GAINS_FILE) -> Skyhook:
    """The law with the gains found by ``python -m crashseat_env.baselines.tune_skyhook`` (stored in
    skyhook_tuned.json)."""
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"tuned skyhook gains {str(path)!r} not found; run `python -m crashseat_env.baselines.tune_skyhook`")
    try:
        data = json.loads(path.read_text())
        return Skyhook(data["gains"], form=data.get("form", "printed"), d_seat=data.get("d_seat", "stroke"),
                       name="skyhook-tuned")
    except (ValueError, KeyError, TypeError) as exc:
        raise ValueError(f"tuned skyhook gains file {str(path)!r} is malformed: {exc}") from None
