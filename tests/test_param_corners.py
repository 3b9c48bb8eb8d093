"""The corners of the accepted parameter ranges simulate finitely: passive, a constant MREA command, ``mpc`` and the
oracle, on the heaviest and lightest occupants with no and the most equipment, at the accepted pulse extremes.

These used to raise ``NonFiniteStateError`` around step 75-130 (130 kg + 100 kg or 40 kg + 100 kg at 50 g /
30.48 m/s; 100 g pulses): the seat bottomed, the occupant drove through the cushion, and the held-foot leg went
past over centre to full extension, where its Jacobians diverged.  The leg now saturates short of full extension
(crashseat_env/physics/leg.py, docs/MODEL.md section 4, "Saturation")."""
from __future__ import annotations

import itertools
import warnings

import numpy as np
import pytest

from crashseat_env.physics import dynamics as dyn
from crashseat_env.physics import leg
from crashseat_env.physics.params import (LEG_NAMES, MR_MAX_FORCE_N, OCCUPANT_MASS_RANGE_KG, UPPER_BOUNDS,
                                              make_params)
from crashseat_env.physics.pulses import triangle
from crashseat_env.physics.rollout import rollout

EQUIPMENT_MAX = UPPER_BOUNDS["equipment_kg"]
PEAK_MAX, DV_MAX = UPPER_BOUNDS["pulse_peak_g"], UPPER_BOUNDS["pulse_dv_mps"]
#: The accepted pulse ranges are (0, max]: their low corners are taken at 1 % of the maxima.
CORNERS = list(itertools.product(OCCUPANT_MASS_RANGE_KG, (0.0, EQUIPMENT_MAX), (0.01 * PEAK_MAX, PEAK_MAX),
                                 (0.01 * DV_MAX, DV_MAX)))
#: The cases the report of these failures named, and where each went non-finite before.
REPORTED = [(130.0, 100.0, 50.0, 30.48), (40.0, 100.0, 50.0, 30.48), (130.0, 100.0, 100.0, 25.0),
            (130.0, 0.0, 100.0, 30.48)]


def _params(cases, absorber="passive", leg_name="coupled"):
    return make_params(occupant=[c[0] for c in cases], equipment_kg=[c[1] for c in cases],
                       pulse=[triangle(peak_g=c[2], dv_mps=c[3]) for c in cases], absorber=absorber, leg=leg_name)


def _finite_rollout(params, force, horizon_s):
    with warnings.catch_warnings():
        warnings.simplefilter("error")             # no overflow on the way either
        r = rollout(params, force_N=force, horizon_s=horizon_s)
    s = r.summary
    for name in ("peak_lumbar_N", "stroke_max_m"):
        assert np.all(np.isfinite(getattr(s, name))), name
    assert np.all(np.isfinite(r.final_state.x))
    return r


@pytest.mark.parametrize("absorber, force", [("passive", None), ("mrea", 0.0), ("mrea", MR_MAX_FORCE_N)],
                         ids=["passive", "mrea-0N", "mrea-15kN"])
def test_every_corner_simulates_finitely_for_a_second(absorber, force):
    _finite_rollout(_params(CORNERS, absorber), force, horizon_s=1.0)


@pytest.mark.parametrize("leg_name", LEG_NAMES)
def test_every_corner_simulates_finitely_with_every_leg(leg_name):
    _finite_rollout(_params(CORNERS, "mrea", leg_name), 0.0, horizon_s=0.25)


@pytest.mark.parametrize("case", REPORTED, ids=lambda c: f"{c[0]:g}kg+{c[1]:g}kg-{c[2]:g}g-{c[3]:g}mps")
def test_reported_cases_now_simulate(case):
    r = _finite_rollout(_params([case]), None, horizon_s=0.25)
    assert r.summary.end_stop_hit[0] and r.summary.leg_over_centre[0]     # still flagged as what they are


@pytest.mark.parametrize("occ", ("5F", "50M", "95M"))
def test_leg_saturates_short_of_full_extension(occ):
    """Past the saturation the posture is held: force constant (no stiffness, the dampers still), bounded,
    continuous at the saturation, and the force still the energy's gradient."""
    g = leg.geometry(make_params(occupant=occ))
    hl = float(leg.saturation_height(g, g.horiz_m)[0])
    h0 = float(g.height0_m[0])
    d_sat = h0 + hl                                     # past over centre: the hip hl below the ankle
    d = np.linspace(-0.6, 2.0, 521)
    for vdot in (0.0, 5.0):
        f = leg.leg_force(g, d, np.full_like(d, vdot))
        assert np.all(np.isfinite(f)) and np.max(np.abs(f)) < 1e6
    beyond = d[d > d_sat + 1e-6]
    f_beyond = leg.leg_force(g, beyond, np.full_like(beyond, 5.0))
    np.testing.assert_allclose(f_beyond, f_beyond[0], rtol=0, atol=0)          # held: neither spring nor damper
    f_at = leg.leg_force(g, np.array([d_sat - 1e-9, d_sat + 1e-9]), np.zeros(2))
    np.testing.assert_allclose(f_at[0], f_at[1], rtol=1e-5)
    kin = leg.kinematics(g, np.array([d_sat + 0.5]))
    np.testing.assert_allclose(g.phi0 - kin.theta_knee, leg.KNEE_SATURATION_RAD, rtol=1e-9)
    e = 1e-6
    x = np.array([d_sat + 0.2, d_sat - 0.05])
    de = (leg.leg_energy(g, x + e) - leg.leg_energy(g, x - e)) / (2 * e)
    np.testing.assert_allclose(de, leg.leg_force(g, x, np.zeros(2)), rtol=1e-4)


def test_saturation_leaves_the_ordinary_range_alone():
    """Within the over-centre continuation ordinary crashes reach (the knee re-opens to at most ~160 deg there),
    the kinematics are those of the unsaturated chain."""
    g = leg.geometry(make_params(occupant=["5F", "50M", "95M"]))
    h0, x0 = g.height0_m, g.horiz_m
    h = -np.sqrt(((g.thigh_m + g.shank_m) * 0.99) ** 2 - x0 ** 2)      # knee at ~160 deg, past over centre
    assert np.all(np.abs(h) < leg.saturation_height(g, x0))
    d = h0 - h
    np.testing.assert_array_equal(leg.saturated_height(g, d, x0), h0 - d)      # untouched, bit for bit


def test_mpc_shoots_again_when_a_candidate_goes_non_finite(monkeypatch):
    """A candidate forecast that goes non-finite no longer aborts the decision: the plan is shot again with the
    candidates that bottom the seat retired."""
    from crashseat_env.baselines import get_policy
    from crashseat_env.envs.env import CrashSeatVectorEnv

    pol = get_policy("mpc")
    env = CrashSeatVectorEnv(1, occupant=130.0, pulse="paper", action_space="newtons")
    obs, _ = env.reset(seed=0)
    real_step, calls = dyn.step, {"raised": 0}

    def flaky(m, s, cmd=None):
        if m.dt != env.model.dt and calls["raised"] == 0:     # the first planning step of the first plan
            calls["raised"] += 1
            raise dyn.NonFiniteStateError("forecast went non-finite")
        return real_step(m, s, cmd)

    monkeypatch.setattr(dyn, "step", flaky)
    for _ in range(5):
        a = pol.act(obs, None)
        assert a.shape == (1,) and np.all(np.isfinite(a)) and 0.0 <= a[0] <= MR_MAX_FORCE_N
        obs, *_ = env.step(a[:, None])
    assert calls["raised"] == 1


@pytest.mark.slow
def test_mpc_runs_on_the_heaviest_occupant_without_equipment():
    """Its forecast went non-finite here (step 18 of a plan) where passive simulates: the 0 N candidates bottomed
    the 130 kg occupant's seat in the 5 ms planning model and took its leg past full extension."""
    from crashseat_env.baselines import get_policy
    from crashseat_env.evaluation.evaluate import run_policy

    crash = [{"occupant": 130.0, "equipment_kg": 0.0, "pulse": {"shape": "triangle", "peak_g": 50.0, "dv_mps": DV_MAX}}]
    rec = run_policy(get_policy("mpc"), crash)["records"][0]
    assert np.isfinite(rec["peak_lumbar_N"]) and np.isfinite(rec["stroke_max_m"])


@pytest.mark.slow
@pytest.mark.parametrize("occupant", OCCUPANT_MASS_RANGE_KG, ids=lambda m: f"{m:g}kg")
def test_oracle_solves_the_worst_corner(occupant):
    """The oracle simulates without the end-stop while it optimises, so it strokes farthest of all: it went
    non-finite at 100 g.  Small settings: the point is that it solves, not how well."""
    from crashseat_env.baselines import oracle as O

    p = _params([(occupant, EQUIPMENT_MAX, PEAK_MAX, DV_MAX)], "mrea")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        r = O.solve(p, knots=5, max_rounds=3, restarts=0, ci_iterations=12)
    assert not r["feasible"] and np.isfinite(r["peak_lumbar_N"]) and np.isfinite(r["stroke_max_m"])
    forces = np.asarray(r["schedule"]["forces_N"])
    assert np.all((forces >= 0) & (forces <= MR_MAX_FORCE_N))
