"""The seated two-link leg: exact kinematics, Jacobians, force, energy and the leg variants."""
from __future__ import annotations

import numpy as np
import pytest

from crashseat_env.physics import leg
from crashseat_env.physics import params as P

DELTAS = np.linspace(-0.05, 0.35, 161)
FD_STEP = 1e-6
# the joint laws switch from extension to flexion at the 1 g posture (a kink in the stiffness), where a
# central difference of the energy is not second-order accurate: energy-gradient checks skip it
SMOOTH = np.abs(DELTAS) > 10 * FD_STEP


def geometry_for(occupant="50M", leg_name="coupled"):
    return leg.geometry(P.make_params(occupant=occupant, leg=leg_name))


def exact_angles(g, delta):
    """(theta_hip, theta_knee, J_hip, J_knee) of the exact kinematics with the foot at its 1 g place.

    ``leg._exact_angles(g, delta)`` in the original module; ``leg._exact(g, delta, foot_x)`` once the
    foot's horizontal position became a coordinate.
    """
    if hasattr(leg, "_exact_angles"):
        return leg._exact_angles(g, delta)
    k = leg._exact(g, delta, np.broadcast_to(g.horiz_m, np.shape(delta)))
    return k.theta_hip, k.theta_knee, k.j_hip, k.j_knee


def held_coupled_variants():
    """Leg variants with joint torsion and the foot held on the floor."""
    out = []
    for name in P.LEG_NAMES:
        p = P.make_params(leg=name)
        if p.leg_coupled[0] > 0 and getattr(p, "leg_sliding", np.zeros(1))[0] < 0.5:
            out.append(name)
    return out


def is_sliding(name):
    return getattr(P.make_params(leg=name), "leg_sliding", np.zeros(1))[0] > 0.5


HELD = held_coupled_variants()


def test_default_leg_variants_present():
    for name in ("coupled", "coupled-table2-damping", "small-angle", "small-angle-table2-damping", "decoupled"):
        assert name in P.LEG_NAMES
    assert P.DEFAULT_LEG == "coupled"


@pytest.mark.parametrize("occ", P.PRESET_NAMES)
def test_geometry_of_1g_posture(occ):
    g = geometry_for(occ)
    lt = P.LEG_GEOMETRY[occ]["thigh_length_m"]
    ls = P.LEG_GEOMETRY[occ]["shank_length_m"]
    a0, phi0 = P.DEFAULT_THIGH_ANGLE_RAD, P.DEFAULT_KNEE_ANGLE_RAD
    beta0 = phi0 - np.pi / 2 - a0
    assert g.horiz_m[0] == pytest.approx(lt * np.cos(a0) + ls * np.sin(beta0), rel=1e-12)
    assert g.height0_m[0] == pytest.approx(lt * np.sin(a0) + ls * np.cos(beta0), rel=1e-12)
    th_h, th_k, _, _ = exact_angles(g, np.zeros(1))
    assert abs(th_h[0]) < 1e-12 and abs(th_k[0]) < 1e-7


@pytest.mark.parametrize("occ", P.PRESET_NAMES)
def test_exact_jacobians_match_finite_differences(occ):
    g = geometry_for(occ)
    th_h, th_k, j_h, j_k = exact_angles(g, DELTAS)
    hp, kp, _, _ = exact_angles(g, DELTAS + FD_STEP)
    hm, km, _, _ = exact_angles(g, DELTAS - FD_STEP)
    fd_h = (hp - hm) / (2 * FD_STEP)
    fd_k = (kp - km) / (2 * FD_STEP)
    np.testing.assert_allclose(j_h, fd_h, rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(j_k, fd_k, rtol=1e-5, atol=1e-8)
    # both joints flex as the leg is compressed from the 1 g posture
    comp, ext = DELTAS > 1e-9, DELTAS < -1e-9
    assert np.all(th_h[comp] > 0) and np.all(th_k[comp] > 0)
    assert np.all(th_h[ext] < 0) and np.all(th_k[ext] < 0)


@pytest.mark.parametrize("occ", P.PRESET_NAMES)
def test_exact_foot_jacobians_match_finite_differences(occ):
    g = geometry_for(occ)
    x0 = np.full_like(DELTAS, g.horiz_m[0])
    k = leg._exact(g, DELTAS, x0)
    kp = leg._exact(g, DELTAS, x0 + FD_STEP)
    km = leg._exact(g, DELTAS, x0 - FD_STEP)
    np.testing.assert_allclose(k.k_hip, (kp.theta_hip - km.theta_hip) / (2 * FD_STEP), rtol=1e-5, atol=1e-8)
    np.testing.assert_allclose(k.k_knee, (kp.theta_knee - km.theta_knee) / (2 * FD_STEP), rtol=1e-5, atol=1e-8)


@pytest.mark.parametrize("occ", P.PRESET_NAMES)
@pytest.mark.parametrize("variant", HELD)
def test_leg_force_is_energy_gradient(occ, variant):
    g = geometry_for(occ, variant)
    zero = np.zeros_like(DELTAS)
    f = leg.leg_force(g, DELTAS, zero)
    de = (leg.leg_energy(g, DELTAS + FD_STEP) - leg.leg_energy(g, DELTAS - FD_STEP)) / (2 * FD_STEP)
    np.testing.assert_allclose(f[SMOOTH], de[SMOOTH], rtol=1e-6, atol=1e-5)
    assert np.max(np.abs(f)) > 50.0   # the comparison is not between zeros


@pytest.mark.parametrize("occ", P.PRESET_NAMES)
@pytest.mark.parametrize("variant", HELD)
def test_leg_damping_term(occ, variant):
    g = geometry_for(occ, variant)
    v = np.full_like(DELTAS, 0.8)
    _, _, j_h, j_k = exact_angles(g, DELTAS)
    if P.make_params(leg=variant).leg_exact[0] < 0.5:
        j_h, j_k = np.full_like(DELTAS, g.j_hip0[0]), np.full_like(DELTAS, g.j_knee0[0])
    expected = g.scale * (g.c_hip * j_h ** 2 + g.c_knee * j_k ** 2) * v
    got = leg.leg_force(g, DELTAS, v) - leg.leg_force(g, DELTAS, np.zeros_like(DELTAS))
    np.testing.assert_allclose(got, expected, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("occ", P.PRESET_NAMES)
@pytest.mark.parametrize("variant", HELD)
def test_leg_force_zero_at_1g(occ, variant):
    g = geometry_for(occ, variant)
    assert abs(leg.leg_force(g, np.zeros(1), np.zeros(1))[0]) < 1e-9
    assert abs(leg.leg_energy(g, np.zeros(1))[0]) < 1e-12


@pytest.mark.parametrize("occ", P.PRESET_NAMES)
@pytest.mark.parametrize("variant", HELD)
def test_leg_pushes_back_when_compressed_over_the_stroke(occ, variant):
    """Compression pushes the pelvis up (force > 0) while the hip is above the ankle (delta < h0);
    extension (delta < 0) pulls back (force < 0).  Past h0 the held-foot chain goes over centre
    (the knee re-opens), which docs/MODEL.md documents; there the force must stay small."""
    g = geometry_for(occ, variant)
    h0 = float(g.height0_m[0])
    d = np.linspace(1e-4, min(h0, P.STROKE_LIMIT_M) - 1e-3, 400)
    f = leg.leg_force(g, d, np.zeros_like(d))
    bad = d[f <= 0]
    assert bad.size == 0, f"leg force <= 0 for delta >= {bad[0]:.4f} m (h0 = {h0:.4f} m)"
    over = np.linspace(h0, P.STROKE_LIMIT_M + 0.05, 50)
    if g.exact[0] > 0.5 and h0 < P.STROKE_LIMIT_M + 0.05:
        f_over = leg.leg_force(g, over, np.zeros_like(over))
        assert np.all(np.abs(f_over) < 0.05 * np.abs(f).max() + 200.0)
    d_ext = np.linspace(-0.05, -1e-4, 50)
    assert np.all(leg.leg_force(g, d_ext, np.zeros_like(d_ext)) < 0)


@pytest.mark.parametrize("occ", P.PRESET_NAMES)
def test_small_angle_uses_constant_jacobians(occ):
    g = geometry_for(occ, "small-angle")
    ge = geometry_for(occ, "coupled")
    assert g.j_hip0[0] == pytest.approx(ge.j_hip0[0], rel=1e-12)
    assert g.j_knee0[0] == pytest.approx(ge.j_knee0[0], rel=1e-12)
    _, _, j_h_exact, j_k_exact = exact_angles(ge, np.zeros(1))
    assert g.j_hip0[0] == pytest.approx(j_h_exact[0], rel=1e-12)
    # force is sum_j J0_j tau_j(J0_j delta)
    f = leg.leg_force(g, DELTAS, np.zeros_like(DELTAS))
    th_h, th_k = g.j_hip0 * DELTAS, g.j_knee0 * DELTAS
    expected = g.scale * (g.j_hip0 * leg.hip_torque(th_h) + g.j_knee0 * leg.knee_torque(th_k))
    np.testing.assert_allclose(f, expected, rtol=1e-12, atol=1e-9)
    # and the exact and small-angle legs differ away from the 1 g posture
    fe = leg.leg_force(ge, DELTAS, np.zeros_like(DELTAS))
    assert abs(fe[-1] - f[-1]) > 100.0


@pytest.mark.parametrize("occ", P.PRESET_NAMES)
def test_decoupled_leg_carries_nothing(occ):
    g = geometry_for(occ, "decoupled")
    for v in (0.0, 1.5, -2.0):
        np.testing.assert_array_equal(leg.leg_force(g, DELTAS, np.full_like(DELTAS, v)), 0.0)
    np.testing.assert_array_equal(leg.leg_energy(g, DELTAS), 0.0)
    k, c = leg.leg_linearisation(g)
    assert k[0] == 0.0 and c[0] == 0.0


@pytest.mark.parametrize("occ", P.PRESET_NAMES)
def test_linearisation_is_slope_at_1g(occ):
    g = geometry_for(occ, "coupled")
    k, c = leg.leg_linearisation(g)
    d = 1e-7
    slope = leg.leg_force(g, np.full(1, d), np.zeros(1))[0] / d
    assert slope == pytest.approx(k[0], rel=1e-5)
    damp = leg.leg_force(g, np.zeros(1), np.ones(1))[0]
    assert damp == pytest.approx(c[0], rel=1e-9)
    # k = 2 * (53.2 * 0.98 * J_hip0^2 + 95.0 * 4.32 * J_knee0^2)
    assert k[0] == pytest.approx(2 * (53.2 * 0.98 * g.j_hip0[0] ** 2 + 95.0 * 4.32 * g.j_knee0[0] ** 2), rel=1e-12)


def test_table2_joint_laws():
    th = np.array([-0.2, 0.0, 0.1, 0.3])
    np.testing.assert_allclose(leg.hip_torque(th), [68.8 * -0.2, 0.0, 53.2 * np.expm1(0.098),
                                                    53.2 * np.expm1(0.294)], rtol=1e-12)
    np.testing.assert_allclose(leg.knee_torque(th), [-90.5 * np.expm1(0.4), 0.0, 95.0 * np.expm1(0.432),
                                                     95.0 * np.expm1(1.296)], rtol=1e-12)
    # energies are the integrals of the torques (away from the kink at 0)
    e = 1e-6
    th = np.array([-0.2, -0.05, 0.05, 0.3])
    for torque, energy in ((leg.hip_torque, leg.hip_energy), (leg.knee_torque, leg.knee_energy)):
        assert energy(np.zeros(1))[0] == 0.0
        fd = (energy(th + e) - energy(th - e)) / (2 * e)
        np.testing.assert_allclose(fd, torque(th), rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("variant", [n for n in P.LEG_NAMES if n != "decoupled"])
def test_leg_power_balance(variant):
    """Virtual work: F * delta_dot = dE/dt + dissipated power, with the foot moving at its own rate."""
    g = geometry_for("50M", variant)
    d = np.linspace(-0.03, 0.25, 56) + 0.0013   # no sample at the kink delta = 0
    vdot = np.linspace(-2.0, 3.0, d.size)
    x = np.full_like(d, g.horiz_m[0]) * (1.0 + 0.03 * np.sin(np.arange(d.size)))
    if not is_sliding(variant):
        x = None
    r = leg.response(g, d, vdot, x)
    xx = np.broadcast_to(g.horiz_m, d.shape) if x is None else x
    e = 1e-7
    de_dd = (leg.response(g, d + e, vdot, x).energy_J - leg.response(g, d - e, vdot, x).energy_J) / (2 * e)
    if is_sliding(variant):
        de_dx = (leg.response(g, d, vdot, xx + e).energy_J - leg.response(g, d, vdot, xx - e).energy_J) / (2 * e)
    else:
        de_dx = np.zeros_like(d)
        np.testing.assert_array_equal(r.foot_rate_mps, 0.0)
    lhs = r.force_N * vdot
    rhs = de_dd * vdot + de_dx * r.foot_rate_mps + r.dissipation_W
    np.testing.assert_allclose(lhs, rhs, rtol=1e-5, atol=1e-4)
    assert np.all(r.dissipation_W >= 0)


@pytest.mark.parametrize("occ", P.PRESET_NAMES)
def test_leg_force_stays_finite_far_outside_the_stroke(occ):
    """Regression (found by the property tests): a crash far past the end-stop drove the held-foot chain to
    full extension, where the Jacobians diverged.  The knee angle is held within KNEE_ANGLE_LIMITS."""
    g = geometry_for(occ, "coupled")
    d = np.linspace(-0.5, 1.5, 401)
    f = leg.leg_force(g, d, np.full_like(d, 10.0))
    assert np.all(np.isfinite(f))
    kin = leg.kinematics(g, d)
    phi = g.phi0 - kin.theta_knee
    lo, hi = leg.KNEE_ANGLE_LIMITS
    assert np.all(phi >= lo - 1e-9) and np.all(phi <= hi + 1e-9)
    assert np.all(np.abs(kin.j_knee) < 1e3)
